"""The resident memory of a chat-like session, for any checkout of llmnav-local (so the code
before a change can be measured by the same script as the code after it):

    PYTHONPATH=<checkout> python results/memory/session_rss.py MODEL N OUT.json

One warm model (no disk KV cache), the living room in the simulator, N instructions run one after
the other by one Agent as `chat` runs them; VmRSS and VmHWM from /proc/self/status after each.
`llmnav-local bench memory` is the same measurement as a command (bench/memory.py).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path


# a chat's mix: named goals, other words, something the room does not have
SESSION = (
    "Take me to the sofa.", "I'm tired, I want to sit down.", "Go to the tv stand.", "Take me to the spaceship.",
    "Take me to the bookshelf.", "Somewhere to put down my cup.", "Go to the piano.", "I want some fresh greenery.",
    "Take me to the armchair.", "Go to the floor lamp.",
)


def status_kb(field: str, path: str = "/proc/self/status") -> int | None:
    """A field of /proc/self/status in kB (VmRSS: resident now; VmHWM: the peak), None off Linux."""
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def rss_mb() -> dict:
    rss, hwm = status_kb("VmRSS"), status_kb("VmHWM")
    return {"rss_mb": round(rss / 1024, 1) if rss else None, "peak_mb": round(hwm / 1024, 1) if hwm else None}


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


if __name__ == "__main__":
    from llmnav_local.agent.config import agent_config
    from llmnav_local.llm.config import resolve_model
    from llmnav_local.llm.load import load_model

    name, n, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    spec = resolve_model(name)
    start = rss_mb()
    model = load_model(spec, cache=False)
    loaded = rss_mb()
    samples = session_memory(model, agent_config(spec), "living_room", n, drive=True)
    res = {"model": name, "file_mb": round(spec.require_path().stat().st_size / 2**20, 1), "start": start,
           "loaded": loaded, "samples": samples, "growth": growth(samples)}
    Path(out).write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "samples"}), "last", samples[-1])
