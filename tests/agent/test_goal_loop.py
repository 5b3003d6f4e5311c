"""The loop's goal rules with queued fake models (this is about the loop's logic, not a model):
several goals in order, no completion before this instruction's own drive, relation goals planned
to the geometry's point, and calls the grammar did not offer refused at run time too."""
import math
from pathlib import Path

import pytest
from conftest import fake_session

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent import goals as goals_mod
from llmnav_local.agent.goal_text import cued_relations, names_several_goals
from llmnav_local.agent.goal.terms import interpret_grammar
from llmnav_local.agent.goals import FIRST_GOAL, NEXT_GOAL
from llmnav_local.agent.language import load_language
from llmnav_local.agent.grammar import FINISHED, GOAL_PREFIX, GOAL_SUFFIX
from llmnav_local.agent.loop import Agent
from llmnav_local.llm.base import Completion
from llmnav_local.llm.fakes import QueuedModel
from llmnav_local.robotics.relations import relation_point

GRID = "<create_grid_map>\n</create_grid_map>"
DRIVE1 = "<motion_control>\n<path_id>path1</path_id>\n</motion_control>"
DRIVE2 = "<motion_control>\n<path_id>path2</path_id>\n</motion_control>"
DONE = "<attempt_completion>\n</attempt_completion>"


def plan(goal: str) -> str:
    return f"<plan_global_path>\n<map_id>map1</map_id>\n<goal>{goal}</goal>\n</plan_global_path>"


class Interprets(QueuedModel):
    """A queued model whose meaning-step interpretation (the one generation under the
    interpretation grammar) is a fixed phrase, not taken from the queue of tool calls."""

    interpretation = "something"

    def complete(self, prompt, grammar=None, **kw):
        if grammar == interpret_grammar("a-z"):
            self.interpreted = getattr(self, "interpreted", []) + [prompt]
            return Completion(text=" " + self.interpretation + ".")
        return super().complete(prompt, grammar, **kw)


class ScriptedRanker(Interprets):
    """A queued model that also ranks: each best_option call picks the next scripted option."""

    supports_scoring = True

    def __init__(self, picks: list[str]):
        super().__init__()
        self.picks, self.option_lists = list(picks), []

    def best_option(self, prompt, options):
        self.option_lists.append(list(options))
        return options.index(self.picks.pop(0)), [None] * len(options)

    def score_options(self, prompt, options):  # the meaning step's calibrated ranking: the pick wins
        en = load_language("en")
        if en.lead("null_instruction") in prompt or prompt.endswith(("The need: ", en.lead("aside_answer"))):
            return [0.0] * len(options)  # the calibration, the need lead and the aside question: no preference
        k = self.best_option(prompt, options)[0]
        return [0.0 if i == k else -9.0 for i in range(len(options))]


class NoRanking(ScriptedRanker):
    """A ranker that fails the test if it is asked to rank."""

    def best_option(self, prompt, options):
        raise AssertionError(f"ranked {options} although the instruction decides the goal")


def goal_agent(model, scene="kitchen") -> Agent:
    return Agent(model, fake_session(scene), AgentConfig(reasoning="goal", guard=True))


def test_two_goals_are_driven_in_order_and_completion_waits_for_the_last():
    model = NoRanking([])  # "then" with both named: the order as said, and another goal without asking
    model.enqueue(GRID, plan("fridge"), DRIVE1, plan("sink"), DRIVE2, DONE)
    agent = goal_agent(model)
    res = agent.run("Go to the fridge, then the sink.")
    assert [s.call["tool"] for s in res.steps] == ["create_grid_map", "plan_global_path", "motion_control",
                                                   "plan_global_path", "motion_control", "attempt_completion"]
    assert [d["goal"] for d in res.drives] == ["fridge", "sink"] and res.arrived
    assert res.result.startswith("Arrived at the fridge (") and "Arrived at the sink (" in res.result
    assert res.steps[0].raw.startswith(FIRST_GOAL + "fridge" + GOAL_SUFFIX)  # the order is said where it is chosen
    assert res.steps[3].raw.startswith(NEXT_GOAL + "sink" + GOAL_SUFFIX)
    assert res.steps[5].raw.startswith(f"<thinking>{FINISHED}</thinking>\n")
    assert "fridge" not in agent.chooser.considered[1]  # a goal just reached is not a candidate again
    assert model.option_lists == []  # the order is the instruction's; then finished, no question
    assert "<attempt_completion>" not in model.grammars[3]  # the second goal is not driven yet


def test_without_a_sequence_word_the_model_decides_whether_another_goal_follows():
    model = ScriptedRanker(["fridge.", "Next goal: the ", "stove."])
    model.enqueue(GRID, plan("fridge"), DRIVE1, plan("stove"), DRIVE2, DONE)
    res = goal_agent(model).run("Take me to the fridge and the stove.")
    assert model.option_lists[1] == [FINISHED, "Next goal: the "]  # asked, and it said another goal
    assert [d["goal"] for d in res.drives] == ["fridge", "stove"] and res.arrived
    model = ScriptedRanker(["fridge.", FINISHED])
    model.enqueue(GRID, plan("fridge"), DRIVE1, DONE)
    res = goal_agent(model).run("Take me to the fridge and the stove.")
    assert [d["goal"] for d in res.drives] == ["fridge"]  # the model's answer stands


def test_a_single_goal_instruction_finishes_without_asking_the_model():
    model = ScriptedRanker(["fridge."])
    model.enqueue(GRID, plan("fridge"), DRIVE1, DONE)
    res = goal_agent(model).run("Take me to the fridge.")
    assert res.stop == "completed" and res.arrived and model.option_lists == []  # one object named: no ranking


def test_a_second_chat_instruction_cannot_complete_before_its_own_drive():
    model = ScriptedRanker(["fridge.", "sink."])
    model.enqueue(GRID, plan("fridge"), DRIVE1, DONE,  # the first instruction
                  DONE, plan("sink"), DRIVE2, DONE)  # the second tries to complete at once
    agent = goal_agent(model)
    first = agent.run("Take me to the fridge.")
    assert first.arrived
    second = agent.run("Now go to the sink.")
    assert "<attempt_completion>" not in model.grammars[4]  # the grammar did not offer it ...
    assert second.steps[0].error.startswith("attempt_completion cannot make progress now")  # ... nor did the loop
    assert second.stop == "completed" and second.arrived
    assert [d["goal"] for d in second.drives] == ["sink"]
    assert second.result.startswith("Arrived at the sink (") and "fridge" not in second.result


def test_the_object_the_robot_stands_at_is_not_a_candidate_of_the_next_instruction():
    # a small model re-stated the previous goal and completed without a drive (seen in CI)
    model = ScriptedRanker([meaning("fridge")])
    model.enqueue(GRID, plan("fridge"), DRIVE1, DONE, plan("sink"), DRIVE2, DONE,
                  plan("fridge"), "<motion_control>\n<path_id>path3</path_id>\n</motion_control>", DONE)
    agent = goal_agent(model)
    assert agent.run("Take me to the fridge.").arrived
    second = agent.run("Now the sink.")
    assert "fridge" in agent.chooser.considered[0] and "fridge" not in agent.chooser.considered[1]
    assert second.arrived and [d["goal"] for d in second.drives] == ["sink"]
    third = agent.run("Now the other one.")  # names nothing: every object but the sink, here
    assert meaning("fridge") in model.option_lists[0] and meaning("sink") not in model.option_lists[0]
    assert third.arrived and [d["goal"] for d in third.drives] == ["fridge"]


def test_named_objects_are_the_candidates_when_the_instruction_names_any():
    model = ScriptedRanker(["fridge.", "Next goal: the "])  # no in-order cue: the model orders them
    model.enqueue(GRID, plan("fridge"), DRIVE1, plan("sink"), DRIVE2, DONE)
    agent = goal_agent(model)
    scene = agent.session.scene
    assert agent.run("Take me to the refrigerator and the sink.").arrived
    first, second = model.option_lists[0], agent.chooser.considered[1]
    assert {scene.find(o[:-1]).name for o in first} == {"fridge", "sink"}  # named (an alias counts), in any order
    assert {scene.find(o).name for o in second} == {"sink"}  # the one named and not reached yet
    model = ScriptedRanker([meaning("fridge")])
    model.enqueue(GRID, plan("fridge"), DRIVE1, DONE)
    goal_agent(model).run("I'm thirsty.")  # names nothing: every object is a candidate, and "none of them"
    assert {meaning(o.name) for o in scene.objects} | {NONE} == set(model.option_lists[0])


def test_a_relation_goal_is_chosen_object_by_object_and_planned_to_its_point():
    # a two-object relation said in full with both objects named: the point is not ranked against
    # the objects; one relation cued: no choice of relation to rank, only its objects
    model = ScriptedRanker(["sink and the ", "stove."])
    model.enqueue(GRID, plan("between the sink and the stove"), DRIVE1, DONE)
    agent = goal_agent(model)
    res = agent.run("Stop between the sink and the stove.")
    assert res.steps[0].raw.startswith(GOAL_PREFIX + "point between the sink and the stove" + GOAL_SUFFIX)  # one goal
    assert all("point " not in options for options in model.option_lists)
    assert model.option_lists[0][0] == "sink and the "
    assert "fridge and the " not in model.option_lists[0]  # the objects the instruction names, only
    assert all(not o.startswith("sink") for o in model.option_lists[-1])  # the second object is another one
    scene = agent.session.scene
    want = relation_point("between", scene.object("sink"), scene.object("stove"), viewer_xy=(0, 0))
    assert res.goals[0]["object"] is None and math.dist(res.goals[0]["xy"], want) < 1e-9
    assert res.arrived and "the place between the sink and the stove" in res.result.lower()


def test_an_unreachable_goal_is_reported_honestly():
    model = QueuedModel().enqueue(GRID, plan("40, 40"), DONE)
    res = Agent(model, fake_session("kitchen"), AgentConfig(reasoning="off", guard=True)).run("go to 40, 40")
    assert res.steps[1].error.startswith("goal (40.0, 40.0) is off the map")
    assert res.stop == "completed" and not res.arrived
    assert res.result.startswith("No path to (40, 40): goal (40.0, 40.0) is off the map")


@pytest.mark.parametrize("instruction, reached, several", [
    ("Go to the fridge, then the sink.", ["fridge"], True),
    ("Take me to the fridge and after that to the stove.", ["fridge"], True),
    ("Take me to the fridge and the stove.", ["fridge"], True),  # the stove is not reached yet
    ("Take me to the fridge and the stove.", ["fridge", "stove"], False),
    ("Stop between the sink and the stove.", ["space between the sink and the stove"], False),
    ("Take me to the fridge.", ["fridge"], False),
    ("I'm thirsty", ["fridge"], False),
    ("Go to x = 1.2, y = -0.5.", ["point 1.2, -0.5"], False),
    ("I'd like to go to the bin, please.", ["sink"], False),  # one object named: a wrong first goal ends it
    ("Go to the fridge, then the sink, then the stove.", ["fridge", "sink"], True),
    ("Go to the fridge, then the sink, then the stove.", ["fridge", "sink", "stove"], False),
])
def test_names_several_goals(instruction, reached, several):
    assert names_several_goals(instruction, fake_session("kitchen"), reached) is several


def test_cued_relations():
    assert cued_relations("Wait midway between the bed and the desk") == ["between"]
    assert cued_relations("park left of the sofa") == ["left of"]
    assert cued_relations("take me to the fridge") == []


# --- an instruction that names nothing: what it means among the room's objects, or none ------

LANG = load_language("en")
NULL = LANG.lead("null_instruction")


def meaning(name: str) -> str:
    return LANG.lead("meaning_option", object=name)


NONE = LANG.lead("meaning_none")


def test_one_object_named_is_stated_without_ranking_in_the_instructions_own_word():
    model = NoRanking([])
    model.enqueue(GRID, plan("refrigerator"), DRIVE1, DONE)
    agent = goal_agent(model)
    res = agent.run("Please take me to the refrigerator.")
    assert [d["goal"] for d in res.drives] == ["fridge"] and res.arrived
    assert res.steps[0].raw.startswith(GOAL_PREFIX + "refrigerator" + GOAL_SUFFIX)
    assert res.decision_costs[0]["stated"] == "refrigerator" and {"fridge"} == {
        agent.session.scene.find(w).name for w in agent.chooser.considered[0]}


@pytest.mark.parametrize("instruction", ["Go to the stove, then the fridge.",
                                         "First visit the stove and then go to the fridge.",
                                         "Take me to the stove and after that to the fridge."])
def test_goals_said_in_order_are_driven_in_that_order_whatever_the_model_prefers(instruction):
    model = NoRanking([])  # a model asked here would fail the test
    model.enqueue(GRID, plan("stove"), DRIVE1, plan("fridge"), DRIVE2, DONE)
    agent = goal_agent(model)
    res = agent.run(instruction)
    assert [d["goal"] for d in res.drives] == ["stove", "fridge"] and res.arrived
    assert res.steps[0].raw.startswith(FIRST_GOAL + "stove" + GOAL_SUFFIX)


@pytest.mark.parametrize("instruction", ["Go to the stove, but first the fridge.",
                                         "After the fridge, go to the stove.",
                                         "Go to the stove before the fridge, then rest."])
def test_an_order_that_may_be_turned_round_is_left_to_the_model(instruction):
    class FridgeFirst(ScriptedRanker):  # the fridge while it is a candidate, then another goal
        def best_option(self, prompt, options):
            self.option_lists.append(list(options))
            return next(options.index(o) for o in ("fridge.", "Next goal: the ", "stove.") if o in options), None

    model = FridgeFirst([])  # the model's order stands
    model.enqueue(GRID, plan("fridge"), DRIVE1, plan("stove"), DRIVE2, DONE)
    res = goal_agent(model).run(instruction)
    assert len(model.option_lists[0]) >= 2 and [d["goal"] for d in res.drives] == ["fridge", "stove"]


def test_objects_in_said_order_takes_the_longer_word_and_refuses_overlaps():
    from types import SimpleNamespace as NS
    from llmnav_local.agent.goal_text import objects_in_said_order
    scene = NS(objects=[NS(name="tv", words=["tv"]), NS(name="tv stand", words=["tv stand"]),
                        NS(name="sofa", words=["sofa", "couch"])])
    assert objects_in_said_order("Go to the couch, then the tv stand.", scene) == ["sofa", "tv stand"]
    assert objects_in_said_order("The tv stand, then the tv.", scene) == ["tv stand", "tv"]
    overlapping = NS(objects=[NS(name="a", words=["kitchen table"]), NS(name="b", words=["table lamp"])])
    assert objects_in_said_order("the kitchen table lamp, then", overlapping) is None


def test_keeps_order_needs_an_in_order_cue_and_no_turning_one():
    en = load_language("en")
    assert en.keeps_order("Take me to the bed and after that to the desk.")  # "after that" is in order
    assert not en.keeps_order("After the bed, the desk.") and not en.keeps_order("The desk, but first the bed.")
    assert not en.keeps_order("Take me to the bed and the desk.")  # no cue: the model decides
    import dataclasses
    assert not dataclasses.replace(en, in_order=()).keeps_order("the bed, then the desk")  # a file without it


def test_two_objects_named_are_still_ranked():
    model = ScriptedRanker(["sink.", FINISHED])
    model.enqueue(GRID, plan("sink"), DRIVE1, DONE)
    res = goal_agent(model).run("Take me to the sink or the fridge, whichever.")
    assert len(model.option_lists[0]) >= 2 and [d["goal"] for d in res.drives] == ["sink"]


# --- grounding by use: the scene's own words for a need, said in full -----------------------

def test_objects_by_use_takes_whole_uses_and_the_longer_of_two_nested_ones(tmp_path):
    from llmnav_local.agent.goal_text import objects_by_use
    from llmnav_local.robotics.scene import load_scene

    living = load_scene("living_room")
    assert objects_by_use("Take me where I can relax.", living) == {"sofa": "relax"}
    assert objects_by_use("I want to sit.", living).keys() == {"sofa", "armchair"}  # both list "sit"
    assert objects_by_use("Where do I find the magazines?", living) == {"coffee table": "magazines"}
    assert objects_by_use("I feel relaxed.", living) == {}  # whole words only
    text = (Path(__file__).parents[2] / "scenes" / "kitchen.toml").read_text()
    # a second object whose use holds the fridge's "drink" inside a longer phrase
    text += '\n[[objects]]\nname = "tray"\ncategory = "surface"\nshape = "box"\ncentre_m = [-3.0, -2.5]\n' \
            'size_m = [0.4, 0.4, 0.8]\ncolour = [0.5, 0.5, 0.5]\nuses = ["put down a drink"]\n'
    path = tmp_path / "kitchen_tray.toml"
    path.write_text(text.replace('name = "kitchen"', 'name = "kitchen_tray"', 1))
    scene = load_scene(str(path))
    assert objects_by_use("Somewhere to put down a drink.", scene) == {"tray": "put down a drink"}
    assert objects_by_use("I want a drink.", scene) == {"fridge": "drink"}


# --- grounding by kind: what the instruction refers to is, in the lexicon, a kind of one object --



@pytest.fixture
def hall(tmp_path, monkeypatch):
    """A scene and a WordNet of the test's own (tests/agent/tiny_wordnet.py), the lexicon chosen
    by its environment variable as a user would."""
    from llmnav_local.agent import lexicon as lexicon_mod
    from llmnav_local.robotics.scene import load_scene
    from tiny_wordnet import FURNITURE, HALL, write_wordnet

    monkeypatch.setenv(lexicon_mod.ENV, str(write_wordnet(tmp_path / "dict", FURNITURE)))
    path = tmp_path / "test_hall.toml"
    path.write_text(HALL)
    return load_scene(str(path))


def test_objects_by_kind_reads_the_phrase_after_a_determiner_in_its_common_sense(hall):
    from llmnav_local.agent.kinds import Kind, nearest_kind, objects_by_kind
    from llmnav_local.agent.lexicon import load_lexicon

    lx = load_lexicon()
    assert objects_by_kind("Take me to the settee.", hall, lx, LANG) == {"bench": Kind("settee", "bench", 1)}
    # "settle" is most often a town (a named thing): its first kind of thing, the bench, counts
    assert objects_by_kind("Go to the settle, please.", hall, lx, LANG) == {"bench": Kind("settle", "bench", 1)}
    assert objects_by_kind("Drive to my lowboy.", hall, lx, LANG) == {"chest": Kind("lowboy", "chest", 1)}
    assert objects_by_kind("Settle me somewhere.", hall, lx, LANG) == {}  # no determiner: a verb
    assert objects_by_kind("Take me to the seat.", hall, lx, LANG) == {}  # what a bench is, not a kind of it
    assert objects_by_kind("Take me to the settee.", hall, lx, LANG, depth=0) == {}
    assert objects_by_kind("Where are the church benches?", hall, lx, LANG) == {
        "bench": Kind("church benches", "bench", 1)}  # the longest phrase it has, by its base form
    assert nearest_kind({"bench": Kind("pew", "bench", 1), "chest": Kind("pew", "chest", 1)}) is None
    assert nearest_kind({"bench": Kind("pew", "bench", 1), "chest": Kind("x", "chest", 3)})[0] == "bench"


