"""Record kitchen_fridge.jsonl: the embedded SmolLM2-135M agent, "go to the fridge", real simulator.

    .venv/bin/python scripts/record_transcript.py

Config as models.toml's smollm2-135m entry (reasoning "goal", guard on, max_tokens 160),
temperature 0, max_steps 8. tests/agent/test_agent.py replays the raw outputs offline
(ReplayModel) and checks the same tool sequence and final pose.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.transcript import save_transcript
from llmnav_local.llm.config import load_models
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.world import World
from llmnav_local.agent.session import Session

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "transcripts" / "kitchen_fridge.jsonl"
INSTRUCTION = "go to the fridge"


def main() -> None:
    _, entries = load_models()
    spec = entries["smollm2-135m"]
    config = agent_config(spec, max_steps=8, temperature=0.0)
    scene = load_scene("kitchen")
    model = LlamaModel.load(spec.require_path(), n_ctx=spec.n_ctx, n_threads=1)
    t0 = time.perf_counter()
    with World(scene) as world:
        agent = Agent(model, Session(scene, world), config)
        res = agent.run(INSTRUCTION, on_event=lambda k, d: print(d, end="" if k == "text" else "\n",
                                                                   flush=True) if k != "call" else None)
        pose = world.get_husky_position()
    save_transcript(OUT, res, scene="kitchen", model=model.name, config=config)
    print(f"\nstop={res.stop} steps={len(res.steps)} final pose=({pose.x:.3f}, {pose.y:.3f}) "
          f"{time.perf_counter() - t0:.0f} s -> {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
