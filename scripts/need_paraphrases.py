"""How well a model picks the goal of an implicit need: the agent's first goal decision only (no
simulator, no drive) on paraphrases written by hand, not drawn from the scenes' `uses` data, and
on the benchmark's own implicit tasks (which are built from those uses).

    .venv/bin/python scripts/need_paraphrases.py --model qwen2.5-coder-1.5b [--bench 10] [--calibrate]

Prints one line per instruction (scene, source, right or wrong, the instruction, the truth, the
goal and the thinking the agent wrote) and the totals per source.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.session import Session
from llmnav_local.bench.instructions import TaskBuilder, load_families
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.bench.trials import load_or_generate
from llmnav_local.llm.config import resolve_model
from llmnav_local.llm.load import load_model
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
from llmnav_local.robotics.scene import load_scene

# (instruction, the object that serves it): everyday phrasings that name no object of the scene
PARAPHRASES = {
    "kitchen": [("My hands are sticky, I need to rinse them.", "sink"), ("I want to heat up some soup.", "stove"),
                ("Where can I keep this ice cream frozen?", "fridge"),
                ("I need to get rid of this banana peel.", "trash bin"),
                ("I'd like to sit down and have lunch.", "dining table"),
                ("Where do we keep the canned goods?", "pantry"),
                ("The dirty plates need washing in the machine.", "dishwasher")],
    "living_room": [("I'm exhausted, I want to stretch out.", "sofa"), ("I want to practise my scales.", "piano"),
                    ("I need more light in this corner.", "floor lamp"), ("These leaves look dry.", "plant"),
                    ("I'd like to find a good novel.", "bookshelf"), ("Let's get out a board game.", "cabinet")],
    "bedroom": [("I'm exhausted, I need to lie down.", "bed"), ("I need to pick out a shirt to wear.", "wardrobe"),
                ("I have an essay to finish.", "desk"), ("These socks are dirty.", "laundry basket"),
                ("Where can I put my phone to charge overnight?", "nightstand"),
                ("I need a clean pair of socks.", "dresser")],
}


def bench_items(scene_name: str, n: int, folder: Path) -> list[tuple[str, str]]:
    """The first n implicit tasks of the benchmark for a scene (seed 0), as (instruction, object)."""
    scene = load_scene(scene_name)
    grid = build_occupancy(scene)
    ref = ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M)
    trials = load_or_generate(scene, 0, folder, grid=grid, ref=ref)
    tasks = TaskBuilder(scene, trials, grid, ref).build(load_families()["implicit"], n)
    return list(dict.fromkeys((t.instruction, t.goals[0]["object"]) for t in tasks))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", "-m", default="smollm2-135m")
    ap.add_argument("--bench", type=int, default=0, help="also the first N benchmark implicit tasks per scene")
    ap.add_argument("--calibrate", action="store_true", help="AgentConfig.calibrate_needs (PMI)")
    a = ap.parse_args()
    model = load_model(resolve_model(a.model))
    totals: dict[str, list[int]] = {}
    with TemporaryDirectory() as tmp:
        for scene_name, written in PARAPHRASES.items():
            scene = load_scene(scene_name)
            agent = Agent(model, Session(scene, None), AgentConfig(calibrate_needs=a.calibrate))
            model.prime(agent.messages[:1])
            items = [(i, o, "paraphrase") for i, o in written]
            if a.bench:
                items += [(i, o, "bench") for i, o in bench_items(scene_name, a.bench, Path(tmp))]
            for instruction, truth, source in items:
                t0 = time.perf_counter()
                said: list[str] = []
                prompt = model.format_chat(agent.messages[:1] + [{"role": "user", "content": instruction}])
                decision = agent.chooser.first(prompt, instruction, [], {"on_text": said.append})
                ok = scene.find(decision.stated).name == truth
                cell = totals.setdefault(source, [0, 0])
                cell[0] += ok
                cell[1] += 1
                thinking = "".join(said).replace("\n", " ")
                print(f"{scene_name} {source} {'right' if ok else 'WRONG'} {json.dumps(instruction)} truth={truth} "
                      f"goal={decision.stated} | {thinking} ({time.perf_counter() - t0:.1f} s)", flush=True)
    for source, (ok, n) in totals.items():
        print(f"{source}: {ok}/{n}")


if __name__ == "__main__":
    sys.exit(main())
