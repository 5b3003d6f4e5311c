"""Agent numbers on a model (default: the embedded SmolLM2-135M), printed, not asserted.

    .venv/bin/python scripts/bench_agent.py latency [--model NAME]   # cold vs warm turns, KV reuse
    .venv/bin/python scripts/bench_agent.py objects [--model NAME]   # "go to the <object>" for every object
    .venv/bin/python scripts/bench_agent.py decoder [--model NAME]   # skipping forced text vs llama.cpp's sampler
    .venv/bin/python scripts/bench_agent.py goals [--model NAME]     # the first goal stated, per family, no driving

`latency` runs one instruction twice in the kitchen: the first run's first turn is cold (the
~1.3k-token system prompt is evaluated), later turns and the second run reuse the KV cache of
the unchanged prefix. As a same-run reference, the same prompts are then evaluated with the
cache cleared before each turn; the ratio is the gain from prefix reuse.
"""
from __future__ import annotations

import argparse
import statistics
import time

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.loop import Agent
from llmnav_local.llm.config import resolve_model
from llmnav_local.llm.load import load_model
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.world import World
from llmnav_local.agent.session import Session


def make_agent(llm, spec, world, scene):
    cfg = agent_config(spec)
    return Agent(llm, Session(scene, world), cfg)


def latency(spec, llm) -> None:
    scene = load_scene("kitchen")
    with World(scene) as world:
        rows = []
        for run in range(2):
            world.reset_pose(*scene.robot_start[:2], 1.5708)
            res = make_agent(llm, spec, world, scene).run("I'm thirsty, take me to the fridge")
            for st in res.steps:
                rows.append((run, st.index, st.prompt_tokens, st.cached_tokens, st.completion_tokens, st.model_s))
                print(f"run {run} turn {st.index}: prompt {st.prompt_tokens:5d} tok, reused {st.cached_tokens:5d}, "
                      f"out {st.completion_tokens:3d}, {st.model_s:6.2f} s  {st.call['tool'] if st.call else 'ERROR'}")
        cold = rows[0][5]
        warm = [r[5] for r in rows[1:]]
        print(f"cold first turn {cold:.2f} s; warm turns median {statistics.median(warm):.2f} s "
              f"(n={len(warm)}); second run's first turn {next(r[5] for r in rows if r[0] == 1):.2f} s")
        # same-run reference: the last prompt, evaluated with and without the cached prefix
        agent = make_agent(llm, spec, world, scene)
        agent.messages.append({"role": "user", "content": "go to the sink"})
        prompt = llm.format_chat(agent.messages)
        llm.complete("An unrelated prompt.", None, max_tokens=1)  # replace the cached prefix
        t = time.perf_counter()
        llm.complete(prompt, None, max_tokens=1)
        first = time.perf_counter() - t
        t = time.perf_counter()
        llm.complete(prompt + " ", None, max_tokens=1)
        reuse = time.perf_counter() - t
        print(f"system prompt + instruction ({llm.count_tokens(prompt)} tok): evaluated {first:.2f} s, "
              f"re-used from the KV cache {reuse:.3f} s, ratio {first / max(reuse, 1e-6):.0f}x")


def objects(spec, llm) -> None:
    total = arrived = right = 0
    t0 = time.perf_counter()
    for name in ("living_room", "kitchen", "bedroom"):
        scene = load_scene(name)
        with World(scene) as world:
            for obj in scene.objects:
                world.reset_pose(*scene.robot_start[:2], 0.0)
                t = time.perf_counter()
                res = make_agent(llm, spec, world, scene).run(f"go to the {obj.name}")
                goal = res.goals[-1]["object"] if res.goals else None
                ok = bool(res.drives) and res.drives[-1]["arrived"]
                # SR: the robot ended within 0.5 m of the right object's approach point
                pose = world.get_husky_position()
                d = obj.distance_to(pose.x, pose.y)
                sr = ok and goal == obj.name
                total += 1
                arrived += sr
                right += goal == obj.name
                print(f"{name:<12} {obj.name:<16} goal={goal!s:<16} arrived={ok!s:<5} dist_to_object={d:.2f} m "
                      f"steps={len(res.steps)} stop={res.stop} {time.perf_counter() - t:.0f}s", flush=True)
    print(f"SR {arrived}/{total} = {100 * arrived / total:.0f} %   SU {right}/{total} = {100 * right / total:.0f} %   "
          f"({time.perf_counter() - t0:.0f} s)")


def decoder(spec, llm) -> None:
    """The same tasks with our greedy decoder (forced text skipped) and with llama.cpp's grammar
    sampler on every token, alternating, warm cache; the ratio is the decoder's gain."""
    scene = load_scene("kitchen")
    tasks = ["I'm thirsty, take me to the fridge", "go to the sink", "take me to the stove"]
    times = {True: [], False: []}
    with World(scene) as world:
        make_agent(llm, spec, world, scene).run("go to the counter")  # warm the system prompt
        for task in tasks:
            for skip in (False, True):
                llm.skip_forced = skip
                world.reset_pose(*scene.robot_start[:2], 1.5708)
                t = time.perf_counter()
                res = make_agent(llm, spec, world, scene).run(task)
                times[skip].append(time.perf_counter() - t)
                calls = [st.call["tool"] if st.call else "ERROR" for st in res.steps]
                print(f"{'skip forced' if skip else 'llama.cpp  '} {task!r:40} {times[skip][-1]:6.1f} s "
                      f"{len(res.steps)} steps, {sum(st.completion_tokens for st in res.steps)} out tokens: {' '.join(calls)}")
    llm.skip_forced = True
    a, b = sum(times[False]), sum(times[True])
    print(f"llama.cpp sampler {a:.1f} s, skipping forced text {b:.1f} s: {a / b:.2f}x faster")


def goals(spec, llm, per_family: int = 3, seed: int = 1) -> None:
    """The first goal the agent states for benchmark-style instructions, no driving: a fast probe
    of goal choice per family (seed 1 by default, so the benchmark's seed-0 tasks stay unseen)."""
    from llmnav_local.agent.grammar import POINT_WORD
    from llmnav_local.bench.instructions import TaskBuilder, load_families
    from llmnav_local.bench.reference import ReferencePlanner
    from llmnav_local.bench.trialset import load_or_generate
    from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
    from tempfile import mkdtemp

    right, total, t0 = {}, {}, time.perf_counter()
    for name in ("living_room", "kitchen", "bedroom"):
        scene = load_scene(name)
        grid = build_occupancy(scene)
        ref = ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M)
        builder = TaskBuilder(scene, load_or_generate(scene, seed, mkdtemp(), grid=grid, ref=ref), grid, ref)
        for family in load_families().values():
            for task in builder.build(family, per_family):
                agent = Agent(llm, Session(scene, None), agent_config(spec))
                agent.messages.append({"role": "user", "content": task.instruction})
                t = time.perf_counter()
                stated = agent.chooser.first(llm.format_chat(agent.messages), task.instruction, [],
                                             dict(max_tokens=64, temperature=0.0, seed=0, on_text=lambda s: None)).stated
                want = task.goals[0]
                obj = scene.find(stated)
                ok = (obj is not None and obj.name == want["object"]) if want["object"] else stated.startswith(POINT_WORD)
                right[family.name] = right.get(family.name, 0) + ok
                total[family.name] = total.get(family.name, 0) + 1
                print(f"{name:<12} {family.name:<12} {'ok ' if ok else 'BAD'} {task.instruction!r:60} -> {stated!r} "
                      f"(want {want['object'] or want['xy']}) {time.perf_counter() - t:.1f}s", flush=True)
    print("first goal right: " + ", ".join(f"{f} {right[f]}/{total[f]}" for f in total)
          + f" ({time.perf_counter() - t0:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["latency", "objects", "decoder", "goals"])
    ap.add_argument("--model", default="smollm2-135m")
    args = ap.parse_args()
    spec = resolve_model(args.model)
    llm = load_model(spec)
    {"latency": latency, "objects": objects, "decoder": decoder, "goals": goals}[args.what](spec, llm)


if __name__ == "__main__":
    main()
