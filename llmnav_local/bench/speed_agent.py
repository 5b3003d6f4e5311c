"""Agent speed on a loaded model, printed, not asserted.

    latency(spec, llm)   cold vs warm turns of one instruction, and the gain from KV prefix reuse
    decoder(spec, llm)   our greedy decoder (forced text skipped) vs llama.cpp's grammar sampler

`latency` runs one instruction twice in the kitchen: the first run's first turn is cold (the
system prompt is evaluated), later turns and the second run reuse the KV cache of the unchanged
prefix. As a same-run reference, the last prompt is then evaluated with the cache holding another
prompt and again with its prefix cached; the ratio is the gain from prefix reuse.
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.session import Session
from llmnav_local.robotics.scene import load_scene

Echo = Callable[[str], None]


def _agent(llm, spec, world, scene):
    return Agent(llm, Session(scene, world), agent_config(spec))


def latency(spec, llm, echo: Echo = print) -> None:
    """One instruction run twice in the kitchen, turn by turn, then the prompt with and without its cached prefix."""
    from llmnav_local.sim.world import World

    scene = load_scene("kitchen")
    with World(scene) as world:
        rows = []
        for run in range(2):
            world.reset_pose(*scene.robot_start[:2], 1.5708)
            res = _agent(llm, spec, world, scene).run("I'm thirsty, take me to the fridge")
            for st in res.steps:
                rows.append((run, st.index, st.prompt_tokens, st.cached_tokens, st.completion_tokens, st.model_s))
                echo(f"run {run} turn {st.index}: prompt {st.prompt_tokens:5d} tok, reused {st.cached_tokens:5d}, "
                      f"out {st.completion_tokens:3d}, {st.model_s:6.2f} s  {st.call['tool'] if st.call else 'ERROR'}")
        cold = rows[0][5]
        warm = [r[5] for r in rows[1:]]
        echo(f"cold first turn {cold:.2f} s; warm turns median {statistics.median(warm):.2f} s "
              f"(n={len(warm)}); second run's first turn {next(r[5] for r in rows if r[0] == 1):.2f} s")
        # same-run reference: the last prompt, evaluated with and without the cached prefix
        agent = _agent(llm, spec, world, scene)
        agent.messages.append({"role": "user", "content": "go to the sink"})
        prompt = llm.format_chat(agent.messages)
        llm.complete("An unrelated prompt.", None, max_tokens=1)  # replace the cached prefix
        t = time.perf_counter()
        llm.complete(prompt, None, max_tokens=1)
        first = time.perf_counter() - t
        t = time.perf_counter()
        llm.complete(prompt + " ", None, max_tokens=1)
        reuse = time.perf_counter() - t
        echo(f"system prompt + instruction ({llm.count_tokens(prompt)} tok): evaluated {first:.2f} s, "
              f"re-used from the KV cache {reuse:.3f} s, ratio {first / max(reuse, 1e-6):.0f}x")


def decoder(spec, llm, echo: Echo = print) -> None:
    """The same tasks with our greedy decoder (forced text skipped) and with llama.cpp's grammar
    sampler on every token, alternating, warm cache; the ratio is the decoder's gain."""
    from llmnav_local.sim.world import World

    scene = load_scene("kitchen")
    tasks = ["I'm thirsty, take me to the fridge", "go to the sink", "take me to the stove"]
    times = {True: [], False: []}
    with World(scene) as world:
        _agent(llm, spec, world, scene).run("go to the counter")  # warm the system prompt
        for task in tasks:
            for skip in (False, True):
                llm.skip_forced = skip
                world.reset_pose(*scene.robot_start[:2], 1.5708)
                t = time.perf_counter()
                res = _agent(llm, spec, world, scene).run(task)
                times[skip].append(time.perf_counter() - t)
                calls = [st.call["tool"] if st.call else "ERROR" for st in res.steps]
                echo(f"{'skip forced' if skip else 'llama.cpp  '} {task!r:40} {times[skip][-1]:6.1f} s "
                      f"{len(res.steps)} steps, {sum(st.completion_tokens for st in res.steps)} out tokens: {' '.join(calls)}")
    llm.skip_forced = True
    a, b = sum(times[False]), sum(times[True])
    echo(f"llama.cpp sampler {a:.1f} s, skipping forced text {b:.1f} s: {a / b:.2f}x faster")
