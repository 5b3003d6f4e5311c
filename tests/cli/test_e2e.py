"""End to end: the REAL embedded SmolLM2-135M drives the REAL PyBullet Husky to the fridge.

Real model and real simulator on purpose: this is the one test where every arrow of the data
flow is the production one (system prompt -> llama.cpp with the live grammar -> parse -> tools ->
PyBullet -> observation). The config is models.toml's smollm2-135m entry (reasoning "goal",
guard on, max_tokens 160) with an 8-step limit; temperature 0. About 1-2 minutes on two slow
cores, mostly evaluating the 1.3k-token system prompt and the scene-info result once each.
"""
import pytest

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.transcript import load_transcript, save_transcript
from llmnav_local.llm.config import load_models
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.world import World
from llmnav_local.agent.navtools import registry
from llmnav_local.agent.session import Session

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def spec():
    _, entries = load_models()
    return entries["smollm2-135m"]


@pytest.fixture(scope="module")
def fridge_run(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e")
    config = agent_config(spec, max_steps=8, temperature=0.0)
    # one thread: llama.cpp's spinning worker threads stall when other processes share the cores
    model = LlamaModel.load(spec.require_path(), n_ctx=spec.n_ctx, n_threads=1)
    scene = load_scene("kitchen")
    try:
        with World(scene) as world:
            agent = Agent(model, Session(scene, world, out_dir=out / "maps"), config)
            res = agent.run("go to the fridge")
        system_tokens = model.count_tokens(model.format_chat(agent.messages[:1], add_generation_prompt=False))
        path = save_transcript(out / "kitchen_fridge.jsonl", res, scene="kitchen", model=model.name, config=config)
    finally:
        model.close()
    return res, config, out, path, system_tokens


def test_the_entry_is_the_tiny_model_setup(spec):
    assert (spec.reasoning, spec.guard, spec.max_tokens, spec.n_ctx) == ("goal", True, 160, 4096)


def test_every_step_is_a_registered_tool_call(fridge_run):
    res, config, *_ = fridge_run
    assert 1 <= len(res.steps) <= config.max_steps
    for step in res.steps:
        assert step.call is not None, step.raw  # the grammar never lets it write a non-call
        assert step.call["tool"] in registry
        assert step.raw.startswith(("<thinking>Goal: the ", "<thinking>All goals reached.</thinking>"))
        assert step.completion_tokens > 0
    assert res.stop in ("completed", "step_limit")


def test_it_maps_and_plans_to_the_fridge(fridge_run):
    res, _, out, _, _ = fridge_run
    ran = {s.call["tool"]: s for s in reversed(res.steps) if s.call and s.error is None}
    assert {"create_grid_map", "plan_global_path"} <= set(ran)
    tools = [s.call["tool"] for s in res.steps]
    assert tools.index("create_grid_map") < tools.index("plan_global_path")  # the feedforward rule
    assert ran["plan_global_path"].observation.startswith('Result of plan_global_path: {"path_id": "path1", '
                                                          '"goal": "fridge"')
    assert res.goals[0] == {"object": "fridge", "xy": None, "label": "fridge"}
    assert res.arrived and res.result.startswith("Arrived at the fridge (")  # the report, from the tool results
    assert (out / "maps" / "map1.json").is_file()


def test_the_system_prompt_is_evaluated_once(fridge_run):
    res, _, _, _, system_tokens = fridge_run
    assert system_tokens > 1000
    for step in res.steps[1:]:  # every later turn reuses at least the system prompt from the KV cache
        assert step.cached_tokens >= system_tokens - 1, step.index


def test_the_transcript_loads_back(fridge_run):
    res, config, _, path, _ = fridge_run
    header, steps, result = load_transcript(path)
    assert header["instruction"] == "go to the fridge" and header["scene"] == "kitchen"
    assert header["model"] == "SmolLM2-135M-Instruct.Q4_1" and header["config"]["reasoning"] == "goal"
    assert [s["raw"] for s in steps] == [s.raw for s in res.steps]
    assert [s["call"] for s in steps] == [s.call for s in res.steps]
    assert result["stop"] == res.stop and result["goals"] == res.goals
