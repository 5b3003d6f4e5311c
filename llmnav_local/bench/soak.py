"""Soak: does a long session hold its memory and its pace? Prints the resident memory (RSS) at the
start, the middle and the end, and the time per item over the first and the last tenth.

    llmnav-local bench soak chat --n 200      # 200 instructions, one `chat` process
    llmnav-local bench soak bench --n 10000   # 10,000 conventional trials, one `bench`

`chat`: one agent (the embedded SmolLM2-135M by default, the kitchen), as `llmnav-local chat` holds it, given
`--n` instructions in a row after one warm-up instruction that is not counted (it evaluates the
system prompt and calibrates): "take me to the <object>", cycling over the scene's objects, so the
first and the last tenth hold the same instructions when n/10 is a multiple of their number.
Per item: wall seconds per instruction, and per model turn (instructions differ in turns).

`bench`: `llmnav-local bench --method conventional` in a subprocess, its RSS sampled from /proc
as the records come in; per item: each record's own `wall_s`, over the first and the last tenth of
each scene's block (scenes differ in trial length; the order is scene-major).
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from llmnav_local.errors import LlmnavError

Echo = Callable[[str], None]


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size [MB] of a process, from /proc/<pid>/status."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def tenths(values: list[float]) -> tuple[float, float]:
    """The mean of the first and of the last tenth (at least one value each)."""
    k = max(1, len(values) // 10)
    return statistics.mean(values[:k]), statistics.mean(values[-k:])


def growth(a: float, b: float) -> str:
    """b against a, as a signed percentage."""
    return f"{100 * (b - a) / a:+.1f}%" if a else "?"


def soak_chat(agent, spec, world, n: int, echo: Echo = print, progress: Echo | None = None) -> None:
    """`n` instructions to one agent (after one warm-up instruction), as `chat` holds it; closes the world."""
    scene = agent.session.scene.name
    objects = [o.name for o in agent.session.scene.objects]
    per_item, per_turn, rss, grammars, arrived, turns = [], [], {}, {}, 0, 0
    rss["loaded"] = rss_mb()
    t0 = time.perf_counter()
    agent.run(f"take me to the {objects[-1]}")  # warm-up: evaluates the system prompt, calibrates; not counted
    warm_s = time.perf_counter() - t0
    rss["start"] = rss_mb()
    try:
        for i in range(n):
            t0 = time.perf_counter()
            res = agent.run(f"take me to the {objects[i % len(objects)]}")
            dt = time.perf_counter() - t0
            per_item.append(dt)
            per_turn.append(dt / max(1, len(res.steps)))
            arrived += bool(res.arrived)
            turns += len(res.steps)
            if i + 1 == max(1, n // 10):
                rss["tenth"] = rss_mb()
            if i + 1 == n // 2:
                rss["middle"], grammars["middle"] = rss_mb(), len(getattr(agent.model, "_grammars", ()))
            if i + 1 == n:
                rss["end"], grammars["end"] = rss_mb(), len(getattr(agent.model, "_grammars", ()))
            if progress is not None:
                progress(f"  {i + 1}/{n} {dt:6.2f} s {len(res.steps)} turns {'arrived' if res.arrived else res.stop} "
                         f"rss {rss_mb():.0f} MB")
    finally:
        world.close()
    a, b = tenths(per_item)
    ta, tb = tenths(per_turn)
    echo(f"chat soak: {n} instructions in one process, {spec.name}, {scene} ({len(objects)} objects cycled), "
          f"{arrived} arrived, {turns} model turns, {sum(per_item):.0f} s (after one warm-up instruction: "
          f"{warm_s:.0f} s, RSS {rss['loaded']:.0f} MB loaded -> {rss['start']:.0f} MB)")
    echo(f"  RSS [MB]           start {rss['start']:.0f}  middle {rss.get('middle', float('nan')):.0f}  "
          f"end {rss['end']:.0f}  ({growth(rss['start'], rss['end'])} start to end, "
          f"{growth(rss.get('middle', rss['start']), rss['end'])} middle to end)")
    echo(f"  RSS after the first tenth {rss.get('tenth', float('nan')):.0f} MB -> end {rss['end']:.0f} MB "
          f"({growth(rss.get('tenth', rss['start']), rss['end'])}); each drive picture's figure is freed as it "
          "is written (viz.plot.free_closed_figures; docs/design.md)")
    echo(f"  compiled grammars kept by the model: middle {grammars.get('middle', '?')}, end "
          f"{grammars.get('end', '?')} (llm.llama.model.GRAMMAR_CACHE bounds them)")
    echo(f"  s per instruction  first tenth {a:.2f}  last tenth {b:.2f}  ({growth(a, b)})")
    echo(f"  s per model turn   first tenth {ta:.2f}  last tenth {tb:.2f}  ({growth(ta, tb)})")


def soak_bench(n: int, scenes: str, out: Path, echo: Echo = print) -> None:
    """`n` conventional trials in one `bench` process, its RSS sampled as the records come in."""
    names = scenes.split(",")
    per_scene = -(-n // len(names))
    # above 600 a scene, the bench draws more targets from the same seed (its first 600 are the paper's)
    cmd = [sys.executable, "-m", "llmnav_local.cli", "bench", "--method", "conventional", "--scene", scenes,
           "--trials", str(per_scene), "--out", str(out), "--no-progress"]
    records = out / "records.jsonl"
    total = per_scene * len(names)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples = []  # (records done, RSS MB)
    while proc.poll() is None:
        done = records.read_bytes().count(b"\n") if records.exists() else 0
        try:
            samples.append((done, rss_mb(proc.pid)))
        except (OSError, ValueError):
            pass
        time.sleep(0.25)
    _, err = proc.communicate()
    if proc.returncode != 0:
        raise LlmnavError(f"bench failed ({proc.returncode}): {err[-2000:]}")
    wall = time.perf_counter() - t0
    recs = [json.loads(line) for line in records.read_text().splitlines()]

    def at(k: int) -> float:  # RSS when k records were done (the last sample at or before)
        return max((s for s in samples if s[0] <= k), key=lambda s: s[0], default=samples[0])[1]

    last = [s for s in samples if s[0] >= total]  # the first sample after the last record: before the report
    start, middle, end = at(1), at(total // 2), (last[0] if last else samples[-1])[1]
    echo(f"bench soak: {len(recs)} conventional trials ({per_scene} per scene: {scenes}) in one process, "
          f"{wall:.0f} s wall")
    echo(f"  RSS [MB]           start {start:.0f} (1st record)  middle {middle:.0f}  end {end:.0f} (last record)  "
          f"({growth(start, end)} start to end, {growth(middle, end)} middle to end); then the report "
          f"(matplotlib) peaks at {max(s[1] for s in samples):.0f}")
    all_a, all_b = tenths([r["wall_s"] for r in recs])
    echo(f"  s per trial        first tenth {all_a:.3f}  last tenth {all_b:.3f}  ({growth(all_a, all_b)}; "
          "the tenths are different scenes)")
    first = 0
    for name in names:
        a, b = tenths([r["wall_s"] for r in recs if r["scene"] == name])
        k = sum(1 for r in recs if r["scene"] == name)
        # RSS over the scene's own block: a new scene adds its worlds and caches once
        r0, r1 = at(first + max(1, k // 10)), at(first + k)
        first += k
        echo(f"    {name:<12}     first tenth {a:.3f}  last tenth {b:.3f}  ({growth(a, b)});  RSS {r0:.0f} MB "
              f"after its first tenth -> {r1:.0f} MB at its end ({growth(r0, r1)})")
