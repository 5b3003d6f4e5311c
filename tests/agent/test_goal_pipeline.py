"""The calibrated goal decision with queued fake models (this is about the pipeline's logic, not a
model): the reading, the grounders as evidence, the registered terms and their weights, the
probabilities and the conformal set, asking and listening, stopping when unsure, and structure
(sequences, "between", corrections) grounded part by part by the same decision."""
import json
import math

import pytest
from conftest import fake_session

from llmnav_local.agent.answers import read_answer
from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.goal import calibrate as cal_mod
from llmnav_local.agent.goal.calibrate import (Calibration, conformal_qhat, logits, prediction_set, probabilities,
                                               read_calibration)
from llmnav_local.agent.goal.reading import read
from llmnav_local.agent.goal.terms import _NULL_CACHE, interpret_grammar
from llmnav_local.agent.grammar import GOAL_SUFFIX
from llmnav_local.agent.language import load_language
from llmnav_local.agent.loop import Agent
from llmnav_local.errors import UserError
from llmnav_local.llm.base import Completion
from llmnav_local.llm.fakes import QueuedModel

LANG = load_language("en")
NULL = LANG.lead("null_instruction")
NONE = LANG.lead("meaning_none")
GRID = "<create_grid_map>\n</create_grid_map>"
DRIVE1 = "<motion_control>\n<path_id>path1</path_id>\n</motion_control>"
DONE = "<attempt_completion>\n</attempt_completion>"
# one term, no evidence bonus, the set: every candidate with p >= 0.1
ONE_TERM = Calibration(weights={"means": 1.0}, evidence={"use": 0.0, "kind": 0.0}, qhat=0.9, model="test")


def plan(goal: str) -> str:
    return f"<plan_global_path>\n<map_id>map1</map_id>\n<goal>{goal}</goal>\n</plan_global_path>"


def meaning(name: str) -> str:
    return LANG.lead("meaning_option", object=name)


class Scorer(QueuedModel):
    """Scores options from a table (`scores[option]`; after the content-free instruction `null`),
    -10 for any other option; `by_said` scores per text said (a part of an instruction)."""

    supports_scoring = True

    def __init__(self, scores: dict, null: dict | None = None, by_said: dict | None = None):
        super().__init__()
        self.scores, self.null, self.by_said, self.calls, self.interpreted = scores, null or {}, by_said or {}, [], []

    def complete(self, prompt, grammar=None, **kw):
        if grammar == interpret_grammar("a-z"):
            self.interpreted.append(prompt)
            return Completion(text=" something.")
        return super().complete(prompt, grammar, **kw)

    def score_options(self, prompt, options):
        self.calls.append((prompt, list(options)))
        table = self.null if NULL in prompt else self.scores
        for said, t in self.by_said.items():
            if f'"{said}"' in prompt:
                table = t
        return [table.get(o, -10.0) for o in options]

    def best_option(self, prompt, options):
        s = self.score_options(prompt, options)
        return max(range(len(s)), key=s.__getitem__), s


def agent(model, scene="kitchen", cal=ONE_TERM, **kw) -> Agent:
    _NULL_CACHE.clear()
    return Agent(model, fake_session(scene), AgentConfig(reasoning="goal", guard=True, **kw), calibration=cal)


# --- the reading ---------------------------------------------------------------------------------

def test_an_instruction_is_read_once_into_its_spans():
    scene = fake_session("living_room").scene
    r = read("Take me to the sofa, no wait, I meant the comfy chair.", scene, LANG)
    assert r.corrected and r.said == "the comfy chair." and r.named == frozenset()
    r = read("Get me something cold, then take me to the couch.", scene, LANG)
    assert r.in_order and r.parts == ("Get me something cold", "take me to the couch.") and r.named == {"sofa"}
    r = read("Stop halfway between the telly and the couch.", scene, LANG)
    assert r.relations == ("between",) and r.pair == ("the telly", "the couch")
    r = read("Go to the sofa.", scene, LANG)
    assert not r.corrected and r.parts == ("Go to the sofa.",) and r.pair is None and r.named == {"sofa"}
    assert "said" not in r.as_dict() and r.as_dict()["named"] == ["sofa"]


# --- probabilities and the conformal set --------------------------------------------------------

def test_the_conformal_threshold_is_the_finite_sample_quantile():
    scores = [i / 10 for i in range(10)]  # 0.0 ... 0.9
    assert conformal_qhat(scores, 0.8) == pytest.approx(0.8)  # ceil(11 * 0.8) = 9th smallest
    assert conformal_qhat(scores, 0.5) == pytest.approx(0.5)  # ceil(5.5) = 6th
    assert conformal_qhat(scores, 0.95) == 1.0  # past the last: every candidate is in the set
    with pytest.raises(UserError):
        conformal_qhat(scores, 1.0)
    with pytest.raises(UserError):
        conformal_qhat([], 0.9)


def test_the_set_holds_every_candidate_likely_enough_and_never_nothing():
    assert prediction_set([0.6, 0.3, 0.1], ["sofa", "armchair", "none"], 0.75) == ["sofa", "armchair"]
    assert prediction_set([0.6, 0.3, 0.1], ["sofa", "armchair", "none"], 0.3) == ["sofa"]
    assert prediction_set([0.4, 0.35, 0.25], ["a", "b", "none"], 0.1) == ["a"]  # none passes: the likeliest


def test_terms_are_weighed_as_log_shares_and_the_evidence_adds_its_bonus():
    cal = Calibration(weights={"means": 1.0, "need": 2.0}, evidence={"use": 3.0}, none_bias=-1.0)
    terms = {"means": [0.0, 0.0, 0.0], "need": [math.log(0.75), math.log(0.25), None], "aside": [9.0, 0.0, 0.0]}
    got = logits(cal, terms, {"use": {1}}, 2)
    third = math.log(1 / 3)
    # need: "none" gets an average object's share, 1/2; aside has weight 0 here: not in the sum
    assert got == pytest.approx([third + 2 * math.log(0.75), third + 2 * math.log(0.25) + 3.0,
                                 third + 2 * math.log(0.5) - 1.0])
    p = probabilities(got, 1.0)
    assert sum(p) == pytest.approx(1.0) and p[1] > p[0] > p[2]
    assert probabilities(got, 100.0)[0] == pytest.approx(1 / 3, abs=0.01)  # a high temperature flattens


def test_a_calibration_file_is_checked_and_a_bad_one_is_a_clear_error(tmp_path):
    good = tmp_path / "m.json"
    cal_mod.write_calibration(good, Calibration(model="m", qhat=0.7))
    assert read_calibration(good).qhat == 0.7 and read_calibration(good).source == str(good)
    for text, message in (("{", "cannot be read"), (json.dumps({"weights": {}}), "bad or missing field"),
                          (good.read_text().replace('"qhat": 0.7', '"qhat": 2'), "qhat in")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(UserError, match=message):
            read_calibration(bad)


def test_a_model_without_a_calibration_uses_the_default_and_its_own_file_wins(tmp_path, monkeypatch):
    monkeypatch.setattr(cal_mod, "USER_DIR", tmp_path)
    assert cal_mod.load_calibration("never-heard-of-it").model.startswith("default")
    cal_mod.write_calibration(tmp_path / "mine.json", Calibration(model="mine", qhat=0.42))
    assert cal_mod.load_calibration("mine").qhat == 0.42


# --- the decision in the loop -------------------------------------------------------------------

def test_an_instruction_naming_nothing_is_decided_with_probabilities_and_a_traced_set():
    model = Scorer({meaning("sink"): -1.0, meaning("fridge"): -3.5, NONE: -9.0},
                   null={meaning("sink"): -4.0, meaning("fridge"): -1.0, NONE: -4.0})
    model.enqueue(GRID, plan("sink"), DRIVE1, DONE)
    res = agent(model).run("My fingers are covered in ink.")
    assert [d["goal"] for d in res.drives] == ["sink"] and res.arrived and res.offered is None
    d = res.decisions[0]
    assert d["offered"] is None and d["candidates"][0][0] == "sink"
    trace = d["trace"]
    assert trace["set"] == ["sink"] and set(trace["terms"]) == {"means"} and trace["calibration"]["model"] == "test"
    probs = dict(zip(trace["candidates"], trace["probs"]))
    assert probs["sink"] == max(probs.values()) > 0.5 and sum(probs.values()) == pytest.approx(1.0, abs=1e-3)
    assert model.interpreted == []  # the interpretation term has weight 0: never generated


def test_an_object_that_is_not_here_is_refused_without_driving():
    model = Scorer({NONE: -0.5, meaning("fridge"): -6.0}, null={NONE: -3.0, meaning("fridge"): -3.0})
    res = agent(model).run("Take me to the swimming pool.")
    assert res.stop == "absent" and res.drives == [] and all(s.call is None for s in res.steps)
    assert res.result.startswith('Nothing in this room matches "Take me to the swimming pool."')
    assert res.decisions[0]["trace"]["set"] == ["none"] and res.offered is None


CLOSE = {meaning("sofa"): -1.0, meaning("armchair"): -1.3, NONE: -9.0}


@pytest.mark.parametrize("answer, goal", [("2", "armchair"), ("the armchair please", "armchair"),
                                          ("1", "sofa"), ("take me to the tv stand", "tv stand")])
def test_a_chat_asks_about_the_set_and_the_answer_is_the_goal(answer, goal):
    asked = []
    model = Scorer(dict(CLOSE))
    model.enqueue(GRID, plan(goal), DRIVE1, DONE)
    a = agent(model, "living_room")
    a.ask = lambda question, options: asked.append((question, options)) or answer
    res = a.run("Somewhere comfy to sit.")
    assert asked == [("The sofa or the armchair?", ["sofa", "armchair"])]
    assert [d["goal"] for d in res.drives] == [goal]
    assert res.steps[0].raw.endswith(goal + GOAL_SUFFIX + plan(goal)) or goal in res.steps[0].raw


def test_neither_is_heard_and_nothing_is_driven():
    model = Scorer(dict(CLOSE))
    a = agent(model, "living_room")
    a.ask = lambda question, options: "neither"
    res = a.run("Somewhere comfy to sit.")
    assert res.stop == "absent" and res.drives == []


def test_other_words_in_the_answer_are_decided_among_the_offered_objects():
    model = Scorer(dict(CLOSE), by_said={"the one with arms": {meaning("armchair"): -0.1, meaning("sofa"): -5.0,
                                                              NONE: -9.0}})
    model.enqueue(GRID, plan("armchair"), DRIVE1, DONE)
    a = agent(model, "living_room")
    a.ask = lambda question, options: "the one with arms"
    res = a.run("Somewhere comfy to sit.")
    assert [d["goal"] for d in res.drives] == ["armchair"]


def test_without_anyone_to_ask_a_run_stops_unsure_or_drives_its_best_guess():
    model = Scorer(dict(CLOSE))
    res = agent(model, "living_room", unsure="stop").run("Somewhere comfy to sit.")
    assert res.stop == "unsure" and res.drives == [] and res.offered == ["sofa", "armchair"]
    assert res.result == "unsure: the sofa or the armchair"
    model = Scorer(dict(CLOSE))
    model.enqueue(GRID, plan("sofa"), DRIVE1, DONE)
    res = agent(model, "living_room").run("Somewhere comfy to sit.")  # the default: "guess"
    assert [d["goal"] for d in res.drives] == ["sofa"] and res.offered == ["sofa", "armchair"]


def test_none_in_the_set_is_offered_as_not_here():
    model = Scorer({meaning("sofa"): -1.0, NONE: -1.2})
    res = agent(model, "living_room", unsure="stop").run("Where is the hammock?")
    assert res.offered == ["sofa", "none"] and res.result == "unsure: the sofa or is it not here"


def test_a_term_at_weight_zero_is_never_asked():
    side_calls = []

    class WithAside(Scorer):
        def aside(self):
            outer = self

            class Side(Scorer):
                def score_options(self, prompt, options):
                    side_calls.append(prompt)
                    return outer.score_options(prompt, options)
            return Side({})

    model = WithAside({meaning("sink"): -1.0})
    agent(model).chooser.first("P My hands are dirty.", "My hands are dirty.", [], {"on_text": lambda t: None})
    assert side_calls == [] and model.interpreted == []
    both = Calibration(weights={"aside": 1.0, "interpret": 1.0}, evidence={}, qhat=0.9)
    model = WithAside({meaning("sink"): -1.0})
    d = agent(model, cal=both).chooser.first("P My hands are dirty.", "My hands are dirty.", [], {"on_text": lambda t: None})
    assert side_calls and len(model.interpreted) == 1 and set(d.trace["terms"]) == {"aside", "interpret"}


def test_a_use_said_in_full_is_evidence_the_model_can_overrule():
    with_use = Calibration(weights={"means": 1.0}, evidence={"use": 2.0}, qhat=0.5)
    flat = {meaning("sofa"): -2.0, meaning("armchair"): -2.0, NONE: -9.0}
    d = agent(Scorer(dict(flat)), "living_room", cal=with_use).chooser.first(
        "P Take me where I can relax.", "Take me where I can relax.", [], {"on_text": lambda t: None})
    assert d.stated == "sofa" and d.use == "relax" and d.trace["grounders"]["use"] == {"sofa": "relax"}
    against = {meaning("sofa"): -9.0, meaning("armchair"): -1.0, NONE: -12.0}
    d = agent(Scorer(against), "living_room", cal=with_use).chooser.first(
        "P Take me where I can relax.", "Take me where I can relax.", [], {"on_text": lambda t: None})
    assert d.stated == "armchair"  # the model's scores outweigh the bonus


# --- structure grounded part by part ------------------------------------------------------------

def test_a_sequence_with_a_part_in_other_words_is_decided_part_by_part_and_driven_in_order():
    said = "Get me something cold to drink"
    model = Scorer({}, by_said={said: {meaning("fridge"): -0.1, meaning("sink"): -6.0, NONE: -9.0}})
    model.enqueue(GRID, plan("fridge"), DRIVE1, plan("sink"),
                  "<motion_control>\n<path_id>path2</path_id>\n</motion_control>", DONE)
    res = agent(model).run(f"{said}, then take me to the sink.")
    assert [d["goal"] for d in res.drives] == ["fridge", "sink"] and res.arrived
    assert res.decisions[0]["plan"] == ["sink"] and len(res.decisions[0]["trace"]["parts"]) == 2


def test_between_with_a_side_in_other_words_grounds_that_side():
    model = Scorer({}, by_said={"the telly": {meaning("tv stand"): -0.1, NONE: -9.0}})
    a = agent(model, "living_room")
    d = a.chooser.first("P Stop halfway between the telly and the couch.",
                        "Stop halfway between the telly and the couch.", [], {"on_text": lambda t: None})
    assert d.stated == "point between the tv stand and the sofa"


def test_a_correction_decides_what_follows_it():
    model = Scorer({})
    model.enqueue(GRID, plan("sink"), DRIVE1, DONE)
    res = agent(model).run("Take me to the fridge, no wait, I meant the sink.")
    assert [d["goal"] for d in res.drives] == ["sink"]


# --- answers ------------------------------------------------------------------------------------

def test_an_answer_is_a_number_a_name_or_neither():
    a = agent(Scorer({}), "living_room")
    scene, ch = a.session.scene, a.chooser
    assert read_answer("2", ["sofa", "armchair"], scene, ch) == "armchair"
    assert read_answer("3", ["sofa", "armchair", "none"], scene, ch) == "none"
    assert read_answer("7", ["sofa", "armchair"], scene, ch) is None
    assert read_answer("Neither of them.", ["sofa", "armchair"], scene, ch) == "none"
    assert read_answer("the couch", ["sofa", "armchair"], scene, ch) == "sofa"
    assert read_answer("", ["sofa", "armchair"], scene, ch) is None
    assert read_answer("quit", ["sofa", "armchair"], scene, ch) == "none"  # stop: nothing is driven
    # other words that leave it as unsure as before (a flat scorer): better not to drive
    assert read_answer("hmm, whatever", ["sofa", "armchair"], scene, ch) == "none"


# --- the command line ---------------------------------------------------------------------------

def test_run_exits_3_unsure_and_its_transcript_says_what_was_offered(tmp_path, monkeypatch):
    """`run` on a fake scorer (the command's logic): a set of two drives nowhere, prints the
    choices, exits 3, and the transcript's result line has stop "unsure" and what was offered;
    --best-guess drives the likeliest."""
    from typer.testing import CliRunner

    import importlib

    from llmnav_local.llm.config import ModelSpec

    app_mod = importlib.import_module("llmnav_local.cli.app")
    run_mod = importlib.import_module("llmnav_local.cli.run")

    def setup(model, scene, *args, **kw):
        m = Scorer(dict(CLOSE))
        m.enqueue(GRID, plan("sofa"), DRIVE1, DONE)
        a = agent(m, "living_room")
        a.session.world.close = lambda: None
        return a, ModelSpec(name="fake"), a.session.world

    monkeypatch.setattr(run_mod, "agent_setup", setup)
    monkeypatch.setattr(run_mod.bags, "recorder", lambda *a, **k: None)
    runner = CliRunner()
    res = runner.invoke(app_mod.app, ["run", "Somewhere comfy to sit.", "--scene", "living_room",
                                      "--out", str(tmp_path), "--transcript", str(tmp_path / "t.jsonl")])
    assert res.exit_code == 3, res.output
    assert "unsure: the sofa or the armchair" in res.output and "--best-guess" in res.output
    last = json.loads((tmp_path / "t.jsonl").read_text().splitlines()[-1])
    assert last["stop"] == "unsure" and last["offered"] == ["sofa", "armchair"] and last["drives"] == []
    res = runner.invoke(app_mod.app, ["run", "Somewhere comfy to sit.", "--scene", "living_room", "--best-guess",
                                      "--out", str(tmp_path), "--transcript", str(tmp_path / "t2.jsonl")])
    assert res.exit_code == 0, res.output
    assert "unsure: the sofa or the armchair; it went with the goal above" in res.output


def test_a_sequence_asks_about_the_part_it_is_unsure_of_and_the_answer_sets_that_goal():
    said = "somewhere comfy to sit."
    model = Scorer({}, by_said={said: dict(CLOSE)})
    model.enqueue(GRID, plan("tv stand"), DRIVE1, plan("armchair"),
                  "<motion_control>\n<path_id>path2</path_id>\n</motion_control>", DONE)
    a = agent(model, "living_room")
    asked = []
    a.ask = lambda question, options: asked.append(options) or "the armchair"
    res = a.run(f"Go to the tv stand, then {said}")
    assert asked == [["sofa", "armchair"]]
    assert [d["goal"] for d in res.drives] == ["tv stand", "armchair"] and res.arrived
