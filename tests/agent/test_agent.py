"""The agent loop's logic: stop reasons, error observations, prompt history, grammars, trimming, transcripts.

A queued fake model (replay.QueuedModel) plays the model: these tests are about the loop, not
about what a model would write, so every output is fixed and every prompt and grammar the loop
hands over is recorded. Most tests use a fake world (fixed pose; a drive arrives at its goal);
the replay test uses the real PyBullet World and a transcript recorded with the real SmolLM2-135M
(tests/data/transcripts/kitchen_fridge.jsonl, made by `llmnav-local run "go to the fridge" --scene kitchen
--model smollm2-135m --max-steps 8 --temperature 0 --threads 1 --transcript PATH`), so a
real run is re-executed offline and must reach the same final pose.
"""
import json
import math
from dataclasses import asdict
from pathlib import Path

import pytest
from conftest import FakeWorld, fake_session

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.loop import DROPPED, Agent, RunResult
from llmnav_local.agent.transcript import load_transcript, replay_model, save_transcript
from llmnav_local.errors import ToolError, UserError
from llmnav_local.agent.grammar import GOAL_PREFIX, GOAL_SUFFIX, TurnState, build_grammar, goal_grammar
from llmnav_local.agent.prompt import system_prompt
from llmnav_local.llm.fakes import QueuedModel
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.settings import SIM
from llmnav_local.sim.world import World
from llmnav_local.agent.navtools import registry
from llmnav_local.agent.session import Session

TRANSCRIPT = Path(__file__).resolve().parents[1] / "data" / "transcripts" / "kitchen_fridge.jsonl"
KITCHEN_OBJECTS = "fridge, counter, sink, dishwasher, stove, pantry, kitchen island, dining table, trash bin, shelf"

SCENE_INFO = "<get_scene_info>\n</get_scene_info>"
GRID = "<create_grid_map>\n</create_grid_map>"
PLAN_FRIDGE = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>fridge</goal>\n</plan_global_path>"
DRIVE = "<motion_control>\n<path_id>path1</path_id>\n</motion_control>"
POSITION = "<get_husky_position>\n</get_husky_position>"
DONE = "<attempt_completion>\n<result>You are at the fridge.</result>\n</attempt_completion>"


@pytest.fixture
def kitchen():
    return load_scene("kitchen")


def run(outputs, scene, config=None, instruction="go to the fridge", model=None):
    model = model or QueuedModel()
    model.enqueue(*outputs)
    agent = Agent(model, fake_session(scene), config or AgentConfig(reasoning="off"))
    events = []
    res = agent.run(instruction, on_event=lambda kind, data: events.append((kind, data)))
    return res, model, agent, events


def tools_of(res: RunResult) -> list:
    return [s.call["tool"] if s.call else None for s in res.steps]


# --- stop reasons ------------------------------------------------------------------------

def test_completion_stops_the_loop_with_the_result(kitchen):
    res, model, _, _ = run([SCENE_INFO, GRID, PLAN_FRIDGE, DRIVE, DONE, POSITION], kitchen)
    assert res.stop == "completed" and res.completed
    # the report is written from the tool results, not taken from the model's text
    assert res.result == "Arrived at the fridge (0.00 m from the goal point)." and res.arrived
    assert tools_of(res) == ["get_scene_info", "create_grid_map", "plan_global_path", "motion_control",
                             "attempt_completion"]
    assert list(model.outputs) == [POSITION]  # the model was not asked again
    assert res.steps[-1].observation == ('Result of attempt_completion: {"done": true, "report": '
                                         '"Arrived at the fridge (0.00 m from the goal point)."}')
    assert res.goals == [{"object": "fridge", "xy": None, "label": "fridge"}]
    assert [d["arrived"] for d in res.drives] == [True] and "trajectory" not in res.drives[0]


def test_step_limit(kitchen):
    res, model, _, _ = run([SCENE_INFO, GRID, POSITION, POSITION], kitchen,
                           AgentConfig(reasoning="off", max_steps=3))
    assert res.stop == "step_limit" and not res.completed
    assert tools_of(res) == ["get_scene_info", "create_grid_map", "get_husky_position"]
    assert res.result == "Stopped (step limit) before completing. Nothing was planned or driven."
    assert not res.arrived and len(model.outputs) == 1


def test_a_malformed_call_is_fed_back_and_the_corrected_call_runs(kitchen):
    bad = "<plan_global_path>\n<map_id>map1</map_id>\n</plan_global_path>"
    res, model, _, events = run([GRID, bad, PLAN_FRIDGE, DRIVE, DONE], kitchen)
    step = res.steps[1]
    assert step.call is None and step.raw == bad
    goal_text = ("an object name from the scene, 'x, y' in metres, or a place such as 'between the A and the B' "
                 "or 'left of the A'")
    assert step.error == f"<plan_global_path> needs <goal> ({goal_text})"
    assert step.observation == f"Error: <plan_global_path> needs <goal> ({goal_text}). Write one valid tool call."
    assert model.prompts[2].endswith(f"<|user|>\n{step.observation}\n<|assistant|>\n")  # the model reads it
    assert res.steps[2].error is None and res.steps[2].observation.startswith('Result of plan_global_path: {"path_id": "path1"')
    assert ("error", step.observation) in events
    assert res.stop == "completed"


def test_text_without_a_call_is_an_error_observation(kitchen):
    res, _, _, _ = run(["I will go to the fridge.", GRID], kitchen, AgentConfig(reasoning="off", max_steps=2))
    assert res.steps[0].observation.startswith("Error: no tool call found; answer with exactly one XML tool call")


def test_an_unknown_object_without_grammar_is_a_tool_error(kitchen):
    toaster = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>the toaster</goal>\n</plan_global_path>"
    res, model, _, _ = run([GRID, toaster, PLAN_FRIDGE, DONE], kitchen, AgentConfig(reasoning="off", grammar=False))
    step = res.steps[1]
    assert step.call == {"tool": "plan_global_path", "args": {"map_id": "map1", "goal": "the toaster"}, "thinking": ""}
    assert step.observation == (f"Error from plan_global_path: 'toaster' is not an object of this scene. "
                                f"Objects: {KITCHEN_OBJECTS}. Fix the parameter and call again.")
    assert model.grammars == [None] * 4  # no grammar at all in this configuration
    assert tools_of(res)[2:] == ["plan_global_path", "attempt_completion"] and res.steps[2].error is None


def test_a_plan_off_the_map_is_a_tool_error(kitchen):
    off_map = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>9.0, 1.0</goal>\n</plan_global_path>"
    res, _, agent, _ = run([GRID, off_map, DONE], kitchen)
    assert res.steps[1].error == ("goal (9.0, 1.0) is off the map: the kitchen spans x in [-4.0, 4.0], "
                                  "y in [-3.25, 3.25] m")
    assert res.steps[1].observation == f"Error from plan_global_path: {res.steps[1].error}. Fix the parameter and call again."
    assert agent.session.paths == {}


def test_a_plan_from_outside_the_map_is_a_tool_error(kitchen):
    model = QueuedModel().enqueue(GRID, PLAN_FRIDGE)
    session = Session(kitchen, FakeWorld(6.0, 0.0))
    res = Agent(model, session, AgentConfig(reasoning="off", max_steps=2)).run("go to the fridge")
    assert res.steps[1].observation == ("Error from plan_global_path: no path to fridge: start (6.00, 0.00) is "
                                        "outside the map. Fix the parameter and call again.")


def test_consecutive_errors_stop_the_loop(kitchen):
    res, model, _, _ = run(["nothing"] * 4 + [DONE], kitchen, AgentConfig(reasoning="off", max_consecutive_errors=4))
    assert res.stop == "errors" and len(res.steps) == 4 and list(model.outputs) == [DONE]


def test_a_good_call_resets_the_error_count(kitchen):
    res, _, _, _ = run(["x", "x", "x", GRID, "x", "x", "x", PLAN_FRIDGE, DRIVE, DONE], kitchen,
                       AgentConfig(reasoning="off", max_consecutive_errors=4))
    assert res.stop == "completed" and len(res.steps) == 10


# --- the prompt history and the grammar of each step ---------------------------------------

def test_history_is_append_only_and_the_system_prompt_never_changes(kitchen):
    outputs = [SCENE_INFO, GRID, "<plan_global_path>\n<goal>fridge</goal>\n</plan_global_path>", PLAN_FRIDGE, DRIVE,
               POSITION, DONE]
    res, model, agent, _ = run(outputs, kitchen)
    assert agent.system == system_prompt(kitchen, "off")
    head = f"<|system|>\n{agent.system}\n<|user|>\ngo to the fridge\n<|assistant|>\n"
    assert model.prompts[0] == head
    for k in range(len(model.prompts) - 1):
        assert model.prompts[k + 1].startswith(model.prompts[k] + res.steps[k].raw), k
        assert model.prompts[k + 1].startswith(head)


def test_each_step_gets_the_grammar_of_its_state(kitchen):
    outputs = [SCENE_INFO, GRID, "<plan_global_path>\n<map_id>map1</map_id>\n<goal>toaster</goal>\n</plan_global_path>",
               PLAN_FRIDGE, DRIVE, POSITION, DONE]
    for guard in (True, False):
        res, model, _, _ = run(outputs, kitchen, AgentConfig(reasoning="off", guard=guard))
        assert res.stop == "completed"
        assert "<motion_control>" not in model.grammars[0] and "<plan_global_path>" not in model.grammars[0]
        assert '"<plan_global_path>\\n"' in model.grammars[2] and '"<motion_control>\\n"' not in model.grammars[2]
        assert 'path-id ::= "path1"' in model.grammars[4]
        # rebuild every step's state independently and compare the whole grammar
        fresh, state = fake_session(kitchen), TurnState()
        for k, step in enumerate(res.steps):
            snapshot = TurnState(list(state.called), list(state.failed))
            assert model.grammars[k] == build_grammar(fresh, snapshot, reasoning="off", guard=guard)
            try:
                registry.call(fresh, step.call["tool"], step.call["args"])
                state.record(step.call["tool"])
            except ToolError:
                state.record(step.call["tool"], ok=False)


def test_reasoning_free_passes_the_free_grammar(kitchen):
    think = "<thinking>The fridge is in the north-east.</thinking>\n" + GRID
    res, model, _, _ = run([think], kitchen, AgentConfig(reasoning="free", max_steps=1))
    assert res.steps[0].call["thinking"] == "The fridge is in the north-east."
    assert model.grammars[0] == build_grammar(fake_session(kitchen), reasoning="free", guard=True)


def test_goal_mode_states_the_goal_then_calls(kitchen):
    outputs = ["fridge" + GOAL_SUFFIX, GRID, PLAN_FRIDGE, DRIVE, DONE]
    res, model, agent, events = run(outputs, kitchen, AgentConfig(reasoning="goal"))
    thinking = GOAL_PREFIX + "fridge" + GOAL_SUFFIX
    finished = "<thinking>All goals reached.</thinking>\n"
    assert res.stop == "completed" and res.arrived
    assert [s.raw for s in res.steps] == [thinking + GRID, thinking + PLAN_FRIDGE, thinking + DRIVE, finished + DONE]
    assert [s.call["thinking"] for s in res.steps] == ["Goal: the fridge."] * 3 + ["All goals reached."]
    # two model calls on the first turn (goal, then call), one per turn after; after arriving at the
    # one goal the instruction names, "all goals reached" needs no model call
    assert len(model.prompts) == 5
    assert model.prompts[0].endswith("<|assistant|>\n" + GOAL_PREFIX)
    assert model.prompts[1] == model.prompts[0] + "fridge" + GOAL_SUFFIX
    assert model.prompts[4].endswith(finished)
    session = fake_session(kitchen)
    assert model.grammars[0] == goal_grammar(session)
    assert model.grammars[1] == build_grammar(session, TurnState(), reasoning="off", guard=True, stated_goal="fridge")
    assert offered_names(model.grammars[4]) == ["attempt_completion"]  # nothing left to do but report
    for k in range(len(model.prompts) - 1):  # each prompt extends the last one by what the model wrote
        assert model.prompts[k + 1].startswith(model.prompts[k] + outputs[k])
    texts, k = "", 0  # the streamed text of each step is exactly its raw output
    for kind, data in events:
        if kind == "text":
            texts += data
        elif kind in ("observation", "error"):
            assert texts == res.steps[k].raw
            texts, k = "", k + 1
    assert k == 4


def offered_names(grammar: str) -> list[str]:
    """Tool names the grammar's `call` rule offers: 'call ::= call-attempt-completion' -> ['attempt_completion']."""
    line = next(ln for ln in grammar.splitlines() if ln.startswith("call ::= "))
    return [ref[len("call-"):].replace("-", "_") for ref in line[len("call ::= "):].split(" | ")]


def test_goal_mode_point_goal(kitchen):
    plan = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>1.2, -0.5</goal>\n</plan_global_path>"
    res, model, _, _ = run(["point 1.2, -0.5" + GOAL_SUFFIX, GRID, plan], kitchen,
                           AgentConfig(reasoning="goal", max_steps=2))
    assert res.steps[1].raw == GOAL_PREFIX + "point 1.2, -0.5" + GOAL_SUFFIX + plan
    assert 'stated-goal ::= "1.2, -0.5"' in model.grammars[2]
    assert res.goals == [{"object": None, "xy": [1.2, -0.5], "label": "1.20, -0.50"}]


@pytest.mark.parametrize("keep_history", [False, True])
def test_the_world_carries_over_across_instructions(kitchen, keep_history):
    plan_sink = PLAN_FRIDGE.replace("fridge", "sink")
    model = QueuedModel().enqueue(GRID, PLAN_FRIDGE, DRIVE, DONE, plan_sink, DRIVE.replace("path1", "path2"), DONE)
    agent = Agent(model, fake_session(kitchen), AgentConfig(reasoning="off", keep_history=keep_history))
    first = agent.run("go to the fridge")
    second = agent.run("now the sink")
    assert first.stop == second.stop == "completed" and first.arrived and second.arrived
    if keep_history:  # the previous turns stay in the context
        assert model.prompts[4].startswith(model.prompts[3] + DONE)
    else:  # a new instruction starts from the system prompt; map1 still exists (no second map)
        assert model.prompts[4] == model.format_chat(agent.messages[:1] + [{"role": "user", "content": "now the sink"}])
    assert model.prompts[4].endswith("<|user|>\nnow the sink\n<|assistant|>\n")
    assert [s.call["tool"] for s in second.steps] == ["plan_global_path", "motion_control", "attempt_completion"]
    assert second.result.startswith("Arrived at the sink") and "fridge" not in second.result


# --- trimming the context ---------------------------------------------------------------

def prompt_tokens(outputs, scene) -> list[int]:
    """Token counts of each step's prompt with room to spare (the baseline for a tight context)."""
    _, model, _, _ = run(outputs, scene, AgentConfig(reasoning="off", max_steps=len(outputs)))
    return [model.count_tokens(p) for p in model.prompts]


def test_old_observations_are_dropped_when_the_context_fills(kitchen):
    outputs = [SCENE_INFO, GRID, PLAN_FRIDGE, DRIVE, DONE]
    full = prompt_tokens(outputs, kitchen)
    assert full == sorted(full)
    model = QueuedModel(n_ctx=full[2] + 200)  # step 2's prompt just fits; step 3's does not
    res, model, agent, _ = run(outputs, kitchen, AgentConfig(reasoning="off", max_tokens=200), model=model)
    assert res.stop == "completed" and len(res.steps) == 5
    scene_result = res.steps[0].observation
    assert all(scene_result in p for p in model.prompts[1:3])
    assert all(scene_result not in p and DROPPED in p for p in model.prompts[3:])
    assert [m["content"] for m in agent.messages if m["content"] == DROPPED] == [DROPPED]  # only the oldest
    assert agent.messages[3] == {"role": "user", "content": DROPPED}
    assert res.steps[1].observation in model.prompts[3]  # newer results stay
    assert all(p.startswith(model.prompts[0]) for p in model.prompts)  # system prompt and instruction stay
    assert all(model.count_tokens(p) <= model.n_ctx - 200 for p in model.prompts)


def test_a_context_that_cannot_fit_stops_the_loop(kitchen):
    full = prompt_tokens([SCENE_INFO, GRID], kitchen)
    model = QueuedModel(n_ctx=full[0] + 200 + 2)  # the first prompt fits, no second one can
    res, model, agent, _ = run([SCENE_INFO, GRID], kitchen, AgentConfig(reasoning="off", max_tokens=200), model=model)
    assert res.stop == "context" and len(res.steps) == 1 and list(model.outputs) == [GRID]
    assert agent.messages[3] == {"role": "user", "content": DROPPED}


# --- transcripts ------------------------------------------------------------------------

def test_transcript_round_trip(kitchen, tmp_path):
    config = AgentConfig(reasoning="off", max_steps=9)
    res, _, _, _ = run([SCENE_INFO, "oops", GRID, PLAN_FRIDGE, DRIVE, DONE], kitchen, config)
    path = save_transcript(tmp_path / "sub" / "t.jsonl", res, scene="kitchen", model="queued", config=config)
    assert path == tmp_path / "sub" / "t.jsonl"
    header, steps, result = load_transcript(path)
    assert header == {"type": "header", "instruction": "go to the fridge", "scene": "kitchen", "model": "queued",
                      "config": asdict(config)}
    assert steps == [{"type": "step", **asdict(s)} for s in res.steps]
    assert result == {"type": "result", "stop": "completed", "result": "Arrived at the fridge (0.00 m from the goal point).",
                      "goals": res.goals, "drives": json.loads(json.dumps(res.drives)), "decisions": []}
    assert len(path.read_text().splitlines()) == 1 + 6 + 1


FINAL_TOL_M = 0.05  # the fast simulator's final poses against the faithful one (tests/sim/test_sim_equivalence.py)


def test_replay_of_a_real_transcript_reaches_the_same_pose(kitchen):
    header, steps, result = load_transcript(TRANSCRIPT)
    assert header["instruction"] == "go to the fridge" and header["scene"] == "kitchen"
    model, _ = replay_model(TRANSCRIPT)
    assert model.name == "replay:SmolLM2-135M-Instruct.Q4_1" and len(model.outputs) == len(steps)
    config = AgentConfig(**{**header["config"], "reasoning": "off", "grammar": False, "max_steps": len(steps)})
    with World(kitchen, planner="paper") as world:  # recorded with the paper's pipeline
        res = Agent(model, Session(kitchen, world), config).run(header["instruction"])
        pose = world.get_husky_position()
    assert tools_of(res) == [s["call"]["tool"] for s in steps] == [
        "create_grid_map", "plan_global_path", "get_scene_info", "get_husky_position", "motion_control",
        "get_husky_position", "attempt_completion"]
    assert res.stop == result["stop"] == "completed"
    assert [s.error for s in res.steps] == [None] * len(steps)
    # planning is deterministic: the same plan as when it was recorded (compared on the result
    # fields both versions of the tool report). The drive was recorded in the faithful simulator
    # (240 Hz); the default fast one ends within the equivalence tolerance of tests/sim
    for now, then in zip(res.steps, steps):
        a, b = result_of(now.observation), result_of(then["observation"])
        if now.call["tool"] == "plan_global_path":
            assert shared(a, b) == shared(b, a) and len(shared(a, b)) >= 4
        if now.call["tool"] == "motion_control":
            assert (a["arrived"], a["reason"], a["collisions"]) == (b["arrived"], b["reason"], b["collisions"])
    recorded = result["drives"][-1]["final_pose"]
    tol = 1e-3 if SIM.name == "faithful" else FINAL_TOL_M
    assert math.dist((pose.x, pose.y), (recorded["x"], recorded["y"])) <= tol
    assert res.drives[-1]["arrived"] and res.drives[-1]["distance_to_goal_m"] <= 0.5


def result_of(observation: str) -> dict:
    head, _, body = observation.partition(": ")
    assert head.startswith("Result of ")
    return json.loads(body)


def shared(a: dict, b: dict) -> dict:
    """`a` restricted to the keys `b` also has, recursively."""
    return {k: shared(v, b[k]) if isinstance(v, dict) and isinstance(b[k], dict) else v
            for k, v in a.items() if k in b}


CORRUPT = [
    ("truncated line", '{"type": "header", "instruction": "go"}\n{"type": "step", "raw": "<get', "Unterminated string"),
    ("unknown record", '{"type": "header"}\n{"type": "banana"}\n', "line 2: unknown record type 'banana'"),
    ("no header", '{"type": "step", "raw": "x"}\n', "no header line"),
    ("empty file", "", "no header line"),
    ("not text", b"\xff\xfe\x00garbage", "codec can't decode"),
]


@pytest.mark.parametrize("content, detail", [(c, d) for _, c, d in CORRUPT], ids=[n for n, _, _ in CORRUPT])
def test_a_corrupt_transcript_is_a_user_error(tmp_path, content, detail):
    path = tmp_path / "bad.jsonl"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(UserError) as err:
        load_transcript(path)
    assert str(err.value).startswith(f"{path}: not a transcript: ")
    assert detail in str(err.value)


def test_a_missing_transcript_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match=r"^.*nope\.jsonl: not a transcript: \[Errno 2\] No such file"):
        load_transcript(tmp_path / "nope.jsonl")


def test_a_transcript_line_that_is_not_an_object_is_a_user_error(tmp_path):
    # BUG (agent.load_transcript): `rec.get("type")` on a JSON line that is valid but not an object
    # ([1, 2], 42, "x") raises AttributeError instead of the UserError every other corrupt file gives.
    path = tmp_path / "list.jsonl"
    path.write_text('{"type": "header"}\n[1, 2]\n')
    with pytest.raises(UserError, match=r"not a transcript: line 2"):
        load_transcript(path)


def test_a_replay_of_a_step_without_raw_output_is_a_user_error(tmp_path):
    # BUG (replay.ReplayModel.from_transcript, now transcript.replay_model): `s["raw"]` raises KeyError on a step record that
    # lacks its raw output, instead of a UserError naming the file.
    path = tmp_path / "noraw.jsonl"
    path.write_text('{"type": "header", "model": "m"}\n{"type": "step", "index": 0}\n')
    with pytest.raises(UserError, match="not a transcript"):
        replay_model(path)


# --- goal ranking (a queued model that also "scores": it picks a fixed option) ----------------

class RankingModel(QueuedModel):
    """QueuedModel plus best_option: picks the option equal to `pick`, records every option list."""

    supports_scoring = True

    def __init__(self, pick: str):
        super().__init__()
        self.pick, self.option_lists = pick, []

    def best_option(self, prompt, options):
        self.option_lists.append(list(options))
        return options.index(self.pick), [None] * len(options)


@pytest.mark.parametrize("instruction, point", [
    ("Navigate to coordinates x=-0.4 y=2.73.", "-0.4, 2.73"),
    ("Please move to position 1.25, −2.0.", "1.25, -2.0"),
    ("Drive to the point (2.0, -0.9).", "2.0, -0.9"),
    ("go to x = 5, y = 1 and then the fridge", "5, 1"),
])
def test_guarded_point_goals_copy_the_instructions_numbers(kitchen, instruction, point):
    from llmnav_local.agent.goal_text import instruction_point
    from llmnav_local.agent.goals import FIRST_GOAL

    assert instruction_point(instruction) == point
    plan = f"<plan_global_path>\n<map_id>map1</map_id>\n<goal>{point}</goal>\n</plan_global_path>"
    model = RankingModel("point ")
    res, model, _, _ = run([GRID, plan], kitchen, AgentConfig(reasoning="goal", guard=True, max_steps=2),
                           instruction=instruction, model=model)
    if "fridge" in instruction:  # an object named too: the point is ranked against it
        assert model.option_lists[0][-1] == "point " and "fridge." in model.option_lists[0]
    else:  # no object named: the point is the goal the instruction states, nothing is ranked
        assert model.option_lists == []
    lead = FIRST_GOAL if " then " in instruction else GOAL_PREFIX  # a second goal follows: the order is said
    assert res.steps[0].raw.startswith(lead + "point " + point + GOAL_SUFFIX)
    assert f'stated-goal ::= "{point}"' in model.grammars[1]  # the call may only repeat the copied point
    assert len(model.prompts) == 2  # no model call wrote the coordinates


@pytest.mark.parametrize("instruction", ["go to the fridge", "go 3 metres toward the fridge", "x=1234 y=1 by the fridge"])
def test_guarded_ranking_offers_no_point_without_two_usable_numbers(kitchen, instruction):
    model = RankingModel("fridge.")
    res, model, _, _ = run([GRID], kitchen, AgentConfig(reasoning="goal", guard=True, max_steps=1),
                           instruction=instruction, model=model)
    assert all("point " not in options for options in model.option_lists)  # none ranked: the fridge alone
    assert res.steps[0].raw.startswith(GOAL_PREFIX + "fridge" + GOAL_SUFFIX)


def test_unguarded_ranking_writes_the_point_under_the_grammar(kitchen):
    model = RankingModel("point ")
    plan = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>1.2, -0.5</goal>\n</plan_global_path>"
    res, model, _, _ = run(["1.2, -0.5" + GOAL_SUFFIX, GRID, plan], kitchen,
                           AgentConfig(reasoning="goal", guard=False, max_steps=2), model=model)
    assert model.option_lists[0][-1] == "point " and len(model.option_lists) == 1  # no relation words: write x, y
    assert model.prompts[0].endswith(GOAL_PREFIX + "point ")
    assert res.steps[1].raw == GOAL_PREFIX + "point 1.2, -0.5" + GOAL_SUFFIX + plan
