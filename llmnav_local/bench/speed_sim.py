"""Simulator speed and behaviour, faithful vs fast, measured in one run (numbers printed, not asserted).

    llmnav-local bench speed sim                                  # kitchen, 60 paper trials
    llmnav-local bench speed sim --scenes all --trials 60 --planners paper,robust --out runs/sim
    llmnav-local bench speed sim --modes "faithful;faithful,ground=plane;fast" --trials 20

Every mode (an `LLMNAV_SIM` value, see sim.settings.SimSettings) runs the same seeded conventional
trials (the benchmark's first N per scene, `bench.runner.run_bench`, one worker) in its own
process, with `pybullet.stepSimulation` wrapped to count steps and the CPU and wall time spent in
them. Modes run interleaved, `--repeats` times, so a busy machine slows each about equally;
ratios are taken against the first mode within each repeat, then the median over repeats.

Printed per mode: physics steps, simulated seconds (steps / physics Hz, the robust drive's motion
model included), CPU us per step, simulated seconds per CPU second in the physics (and per wall
second of the whole trial), and the ratio to the first mode. Then, per planner, behaviour
against the first mode on the same trials: SR@0.5m with Wilson 95 % intervals, TL and
collisions per trial with 95 % intervals, outcomes that flipped, and the per-trial distance
between trajectories (symmetric Hausdorff over the recorded polylines) and between final poses.

Measured on the shared 2-core machine (load 6-10), all scenes, first 60 trials each, paper planner
(`--scenes all --trials 60 --planners paper`): faithful 290 us a step, 14 simulated s per CPU s
in the physics; fast 231 us, 144: 10.0x (trial wall 18.8x, planning caches included). SR@0.5m
0.794 -> 0.789 (3 of 180 outcomes flipped, all drives pressed against furniture), TL 3.78 ->
3.73 m, collisions 1.53 -> 1.29 per trial; trajectories median 0.024 m apart, 92 % within 0.1 m,
97 % within 0.25 m.
"""
from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from llmnav_local.errors import LlmnavError
from llmnav_local.robotics.polyline import hausdorff

Echo = Callable[[str], None]


# --- child: run the trials under one LLMNAV_SIM, count the physics ---------------------------

def child(out: str, scenes: str, trials: int, planner: str) -> None:
    from llmnav_local.sim.quiet import quiet_fds

    with quiet_fds():
        import pybullet as pb
    from llmnav_local.sim import settings as world

    counts = {"steps": 0, "sim_s": 0.0, "cpu_s": 0.0, "wall_s": 0.0}
    raw = pb.stepSimulation
    dt = 1.0 / world.PHYSICS_HZ

    def timed(*a, **k):
        c0, w0 = time.process_time(), time.perf_counter()
        r = raw(*a, **k)
        counts["cpu_s"] += time.process_time() - c0
        counts["wall_s"] += time.perf_counter() - w0
        counts["steps"] += 1
        counts["sim_s"] += dt
        return r

    pb.stepSimulation = timed
    from llmnav_local.bench.runner import run_bench

    c0, w0 = time.process_time(), time.perf_counter()
    run = run_bench(out, scenes=scenes, methods="conventional", trials=trials, workers=1, progress=False,
                    planner=planner)
    trial_wall = sum(r["wall_s"] for r in run.records)
    import hashlib

    code = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(Path(__file__).resolve().parents[1].rglob("*.py")))).hexdigest()
    print(json.dumps({**counts, "sim": world.SIM.spec(), "hz": world.PHYSICS_HZ, "records": len(run.records),
                      "code_sha": code[:12],
                      "trial_wall_s": trial_wall, "process_cpu_s": time.process_time() - c0,
                      "process_wall_s": time.perf_counter() - w0}))


def run_child(mode: str, out: Path, scenes: str, trials: int, planner: str) -> dict:
    env = dict(os.environ, LLMNAV_SIM=mode)
    cmd = [sys.executable, "-m", "llmnav_local.bench.speed_sim", "_child", str(out), scenes, str(trials), planner]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode:
        raise LlmnavError(f"mode {mode!r} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["records_path"] = str(out / "records.jsonl")
    return res


# --- comparison -------------------------------------------------------------------------------

def read(path) -> dict:
    out = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.strip():
                r = json.loads(line)
                out[r["key"]] = r
    return out


def _pct(values, q) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q * (len(v) - 1))))]


def compare(base: dict, other: dict, label: str) -> dict:
    from llmnav_local.bench.metrics import mean_ci, wilson_ci

    keys = [k for k in base if k in other]
    out = {"label": label, "n": len(keys)}
    for name, recs in (("base", [base[k] for k in keys]), ("other", [other[k] for k in keys])):
        s = sum(r["success"] for r in recs)
        lo, hi = wilson_ci(s, len(recs))
        tl = mean_ci([r["path_length_m"] for r in recs])
        col = mean_ci([r["collisions"] for r in recs])
        out[name] = {"sr": s / len(recs), "sr_ci": (lo, hi), "tl": tl, "col": col}
    h = [hausdorff(base[k]["trajectory"], other[k]["trajectory"]) for k in keys]
    fd = [math.dist(base[k]["final"][:2], other[k]["final"][:2]) for k in keys]
    out["flips"] = sum(base[k]["success"] != other[k]["success"] for k in keys)
    out["col_changed"] = sum(base[k]["collisions"] != other[k]["collisions"] for k in keys)
    out["hausdorff"] = h
    out["final_dist"] = fd
    return out


def print_compare(c: dict, base_label: str, echo: Echo = print) -> None:
    b, o, n = c["base"], c["other"], c["n"]

    def f3(t):
        return f"{t[0]:.3f} [{t[1]:.3f}, {t[2]:.3f}]"

    echo(f"  {c['label']} vs {base_label}, {n} trials:")
    echo(f"    SR@0.5m    {b['sr']:.3f} [{b['sr_ci'][0]:.3f}, {b['sr_ci'][1]:.3f}]  ->  "
          f"{o['sr']:.3f} [{o['sr_ci'][0]:.3f}, {o['sr_ci'][1]:.3f}]   outcomes flipped: {c['flips']}")
    echo(f"    TL [m]     {f3(b['tl'])}  ->  {f3(o['tl'])}")
    echo(f"    collisions {f3(b['col'])}  ->  {f3(o['col'])}   trials with another count: {c['col_changed']}")
    h, fd = c["hausdorff"], c["final_dist"]
    share = {t: sum(v <= t for v in h) / n for t in (0.05, 0.1, 0.25, 0.5)}
    echo(f"    trajectory Hausdorff [m]: median {statistics.median(h):.3f}, p90 {_pct(h, 0.9):.3f}, "
          f"max {max(h):.3f}; share <= 0.05/0.1/0.25/0.5 m: "
          + "/".join(f"{share[t]:.2f}" for t in share))
    echo(f"    final position [m]:       median {statistics.median(fd):.3f}, p90 {_pct(fd, 0.9):.3f}, "
          f"max {max(fd):.3f}")


def sim_speed(modes: list[str], scenes: str, trials: int, planners: list[str], repeats: int, out: Path,
              echo: Echo = print) -> None:
    """Every mode on the same trials, interleaved `repeats` times: physics speed, then behaviour against the first."""
    echo(f"scenes {scenes}, first {trials} trials each, planners {', '.join(planners)}, modes {modes}, "
          f"{repeats} repeat(s); records under {out}")
    for planner in planners:
        runs: dict[str, list[dict]] = {m: [] for m in modes}
        for rep in range(repeats):
            for i, m in enumerate(modes):
                folder = out / planner / f"mode{i}_rep{rep}"
                runs[m].append(run_child(m, folder, scenes, trials, planner))
        echo(f"\n== planner {planner}: physics speed (CPU time inside stepSimulation; median of {repeats}) ==")
        echo(f"  {'mode':52s} {'steps':>8s} {'sim s':>7s} {'us/step':>8s} {'sim-s/cpu-s':>11s} "
              f"{'x':>6s} {'trial wall s':>12s} {'x':>6s}")
        base = runs[modes[0]]
        for m in modes:
            rs = runs[m]
            us = statistics.median(r["cpu_s"] / r["steps"] * 1e6 for r in rs)
            rate = statistics.median(r["sim_s"] / r["cpu_s"] for r in rs)
            ratio = statistics.median((r["sim_s"] / r["cpu_s"]) / (b["sim_s"] / b["cpu_s"]) for r, b in zip(rs, base))
            tw = statistics.median(r["trial_wall_s"] for r in rs)
            twr = statistics.median(b["trial_wall_s"] / r["trial_wall_s"] for r, b in zip(rs, base))
            echo(f"  {rs[0]['sim']:52s} {rs[0]['steps']:8d} {rs[0]['sim_s']:7.0f} {us:8.1f} {rate:11.0f} "
                  f"{ratio:5.1f}x {tw:12.1f} {twr:5.1f}x")
        shas = {r["code_sha"] for rs in runs.values() for r in rs}
        if len(shas) > 1:
            echo(f"  WARNING: the package's code changed between the runs ({', '.join(sorted(shas))})")
        echo(f"\n== planner {planner}: behaviour against {modes[0]} ==")
        ref = read(base[0]["records_path"])
        for m in modes[1:]:
            print_compare(compare(ref, read(runs[m][0]["records_path"]), runs[m][0]["sim"]), base[0]["sim"], echo)


if __name__ == "__main__":  # the child process of one mode (run_child)
    child(sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
