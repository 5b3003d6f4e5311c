"""Where a process's time goes: wall seconds per section, each second counted once.

One `Profile` per process (`PROFILE`). Code marks what it does by switching the current section
(`prev = PROFILE.switch("scan")` ... `PROFILE.switch(prev)`, or `with PROFILE.section("scan")`):
the seconds since the last switch go to the section that was current. So the sections are
exclusive (a motion-model rollout inside a turn check counts in the model's sections, not twice)
and their sum is the process's whole time since `reset`; what no section claims is "other"
(the per-tick Python of the drive loop, records, bookkeeping). A switch costs two
`time.perf_counter` reads and a dict update (well under a microsecond); a physics step costs
about 200 us.

The bench (bench.runner, `--profile`) sums every worker's sections; `physics` (the real world's
`stepSimulation`, sim.world.World) is the yardstick: see `physics_floor`.
"""
from __future__ import annotations

import functools
import time
from contextlib import contextmanager

_now = time.perf_counter

# the sections, in the order a report lists them, and what each holds
SECTIONS = {
    "physics": "PyBullet stepSimulation of the world the robot drives in (settle, drive ticks, brake)",
    "world_io": "the world's pose, speed, wheel and contact calls around each step",
    "world_reset": "restoring the world's snapshot before each trial (its settle steps are physics)",
    "scan": "the simulated range scan and marking its hits on the cost grid",
    "controller": "the path follower's control law (the real drive's ticks)",
    "checks": "the drive's per-tick checks: progress, off-path distance, path ahead blocked",
    "planning": "grid search (Dijkstra trees, A*), shortening, replans",
    "model_physics": "PyBullet stepSimulation of the motion model's world",
    "model_clearance": "the motion model's clearance and contact queries (swept-clearance checks)",
    "model_sync": "copying the world's state into the motion model (.bullet save/restore)",
    "model_other": "the rest of a motion-model rollout (its follower, pose reads, bookkeeping)",
    "setup": "building worlds, grids and cost grids (once per scene and process)",
    "queue": "a bench worker waiting for its next trial and sending records back",
    "other": "everything else: the drive loop's per-tick Python, records, start-up",
}


class Profile:
    """Exclusive wall seconds and entry counts per section since `reset` (see the module doc)."""

    __slots__ = ("seconds", "calls", "current", "_t")

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.current = "other"
        self._t = _now()

    def switch(self, name: str) -> str:
        """Make `name` the current section; returns the one it replaces (switch back to it after)."""
        now = _now()
        cur = self.current
        self.seconds[cur] = self.seconds.get(cur, 0.0) + (now - self._t)
        self._t = now
        self.current = name
        self.calls[name] = self.calls.get(name, 0) + 1
        return cur

    @contextmanager
    def section(self, name: str):
        prev = self.switch(name)
        try:
            yield
        finally:
            self.switch(prev)

    def snapshot(self) -> dict:
        """{"seconds": {section: s}, "calls": {section: n}, "total_s": the sum}, up to now."""
        now = _now()
        sec = dict(self.seconds)
        sec[self.current] = sec.get(self.current, 0.0) + (now - self._t)
        return {"seconds": sec, "calls": dict(self.calls), "total_s": sum(sec.values())}


PROFILE = Profile()


def in_section(name: str):
    """Decorator: the function's time (less what its callees switch elsewhere) goes to `name`."""
    def wrap(fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            prev = PROFILE.switch(name)
            try:
                return fn(*args, **kwargs)
            finally:
                PROFILE.switch(prev)
        return inner
    return wrap


def merge(profiles: list[dict]) -> dict:
    """Sum several processes' snapshots."""
    sec: dict[str, float] = {}
    calls: dict[str, int] = {}
    for p in profiles:
        for k, v in p["seconds"].items():
            sec[k] = sec.get(k, 0.0) + v
        for k, v in p["calls"].items():
            calls[k] = calls.get(k, 0) + v
    return {"seconds": sec, "calls": calls, "total_s": sum(sec.values()), "processes": len(profiles)}


def physics_floor(physics_s: float, workers: int) -> float:
    """The physics floor of a run [s]: the seconds its workers spent in the world's
    stepSimulation, divided by the workers. A run cannot take less wall time than this with
    that many workers and this physics (if the physics were perfectly shared out and nothing
    else cost anything), so wall / floor >= 1 measures everything that is not the physics."""
    return physics_s / max(1, workers)


def bench_profile(profiles: list[dict], wall_s: float, workers: int, trials: int) -> dict:
    """The bench's profile: every worker's sections summed, the run's wall, the physics floor
    and the ratio wall / floor (bench.runner writes it into bench.json and prints it)."""
    m = merge(profiles)
    physics = m["seconds"].get("physics", 0.0)
    floor = physics_floor(physics, workers)
    order = [k for k in SECTIONS if k in m["seconds"]] + sorted(set(m["seconds"]) - set(SECTIONS))
    return {
        "wall_s": round(wall_s, 3), "workers": workers, "trials": trials,
        "physics_s": round(physics, 3), "physics_floor_s": round(floor, 3),
        "wall_over_physics": round(wall_s / floor, 3) if floor > 0 else None,
        "worker_s": round(m["total_s"], 3),  # the workers' summed time, start-up to their last record
        "physics_share": round(physics / m["total_s"], 4) if m["total_s"] > 0 else None,
        "sections_s": {k: round(m["seconds"][k], 3) for k in order},
        "calls": {k: m["calls"].get(k, 0) for k in order},
    }


def format_profile(p: dict) -> str:
    """The profile as the lines `bench --profile` prints."""
    lines = [f"profile: wall {p['wall_s']:.1f} s, {p['workers']} worker(s), {p['trials']} trials run now",
             f"  physics (world stepSimulation, all workers) {p['physics_s']:.1f} s; "
             f"floor = physics / workers = {p['physics_floor_s']:.1f} s",
             f"  wall / physics floor = {p['wall_over_physics']:.2f}x" if p["wall_over_physics"] else
             "  wall / physics floor = n/a (no physics)",
             f"  workers' time {p['worker_s']:.1f} s (summed; physics {100 * (p['physics_share'] or 0):.0f} %):"]
    total = p["worker_s"] or 1.0
    for k, v in p["sections_s"].items():
        lines.append(f"    {k:<16}{v:9.2f} s {100 * v / total:5.1f} %  {p['calls'].get(k, 0):>9} entries")
    return "\n".join(lines)
