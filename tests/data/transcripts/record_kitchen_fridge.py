"""Record kitchen_fridge.jsonl: the embedded SmolLM2-135M agent, "go to the fridge", real simulator.

    .venv/bin/python tests/data/transcripts/record_kitchen_fridge.py

Config as models.toml's smollm2-135m entry (reasoning "goal", guard on, max_tokens 160),
temperature 0, max_steps 8. tests/test_agent.py replays the raw outputs offline
(ReplayModel) and checks the same tool sequence and final pose.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from llmnav_local.agent import Agent, AgentConfig, save_transcript
from llmnav_local.config import load_models
from llmnav_local.model import LlamaModel
from llmnav_local.scene import load_scene
from llmnav_local.sim import World
from llmnav_local.tools import Session

OUT = Path(__file__).resolve().parent / "kitchen_fridge.jsonl"
INSTRUCTION = "go to the fridge"


def main() -> None:
    _, entries = load_models()
    spec = entries["smollm2-135m"]
    config = AgentConfig(reasoning=spec.reasoning, guard=spec.guard, max_tokens=spec.max_tokens,
                         max_steps=8, temperature=0.0, seed=0)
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
