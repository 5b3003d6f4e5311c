"""The resident memory of a chat session: one warm model, one world, instruction after instruction
(as `chat` runs them), with the process's resident size (VmRSS) and its peak (VmHWM) read from
/proc/self/status after each. A session's memory is "flat" when the last tenth of the samples is
within a few percent of the first tenth.
"""
from __future__ import annotations

import sys
import time
from llmnav_local.llm.memory import rss_mb

# a chat's mix: named goals, other words, something the room does not have
SESSION = (
    "Take me to the sofa.", "I'm tired, I want to sit down.", "Go to the tv stand.", "Take me to the spaceship.",
    "Take me to the bookshelf.", "Somewhere to put down my cup.", "Go to the piano.", "I want some fresh greenery.",
    "Take me to the armchair.", "Go to the floor lamp.",
)


def session_memory(model, config, scene_name: str, n: int, drive: bool = True, progress: bool = True) -> list[dict]:
    """Run `n` instructions (SESSION in turn) in one session, as `chat` does; a sample after each."""
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.robotics.scene import load_scene

    scene = load_scene(scene_name)
    world = None
    if drive:
        from llmnav_local.sim.world import World

        world = World(scene)
    samples = [dict(rss_mb(), k=0, instruction=None, seconds=0.0)]
    try:
        agent = Agent(model, Session(scene, world), config)
        for k in range(1, n + 1):
            text = SESSION[(k - 1) % len(SESSION)]
            t0 = time.perf_counter()
            if drive:
                res = agent.run(text)
                stop = res.stop
            else:
                d, _ = agent.decide_goal(text)
                stop = "absent" if d.absent else d.stated
            samples.append(dict(rss_mb(), k=k, instruction=text, stop=stop,
                                seconds=round(time.perf_counter() - t0, 2)))
            if progress:
                s = samples[-1]
                print(f"[{k}/{n}] {text!r}: {stop}, {s['seconds']} s, RSS {s['rss_mb']} MB (peak {s['peak_mb']})",
                      file=sys.stderr, flush=True)
    finally:
        if world is not None:
            world.close()
    return samples


def growth(samples: list[dict]) -> float | None:
    """The mean RSS of the last tenth of the instructions over that of the first tenth, less 1."""
    got = [s["rss_mb"] for s in samples[1:] if s["rss_mb"]]
    if len(got) < 2:
        return None
    tenth = max(1, len(got) // 10)
    first, last = sum(got[:tenth]) / tenth, sum(got[-tenth:]) / tenth
    return round(last / first - 1, 4)


def summary(model_name: str, file_mb: float, loaded: dict, samples: list[dict]) -> dict:
    """The session's numbers: the model file, RSS after loading, after the first and the last
    instruction, the peak, the growth from the first tenth to the last, and the target (file + 1.5 GB)."""
    last = samples[-1]
    return {"model": model_name, "file_mb": round(file_mb, 1), "loaded_rss_mb": loaded["rss_mb"],
            "first_rss_mb": samples[1]["rss_mb"] if len(samples) > 1 else None, "last_rss_mb": last["rss_mb"],
            "peak_mb": last["peak_mb"], "growth": growth(samples), "instructions": len(samples) - 1,
            "target_mb": round(file_mb + 1536, 1),
            "within_target": bool(last["peak_mb"] and last["peak_mb"] <= file_mb + 1536)}
