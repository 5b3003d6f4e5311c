"""`bench compare`: the conventional bench per planner and scene, from records files alone.

    planner_tables([paper_records, robust_records]) -> markdown text

Per scene: trials, reachable trials, SR on reachable targets (Wilson 95 %), mean collisions per
trial (all trials), share of trials touching anything, collisions per trial without the starts
whose footprint overlaps furniture (trial format 1 drew such starts), SPL on reachable targets
(mean of S·ℓ/max(p, ℓ) over them), SR on all targets, TL, NE; then, for robust records, the share
of trials in which each recovery or drive event ran; with two files, the paired SPL difference
(second minus first, 95 % paired bootstrap, 2,000 resamples, seed 0).

    clustered_tables(paper_records, robust_records) -> markdown text

The planner claims on intervals clustered by start pose and by (start, target): trials that
share a start pose (10 per scene) are not independent draws, so resampling whole clusters gives
the honest interval. The paired SPL difference robust - paper per scene, then the robust
planner's collisions per trial.
"""
from __future__ import annotations

import gzip
import json
from collections import Counter
from pathlib import Path

from llmnav_local.bench.metrics import cluster_bootstrap_ci, record_success, spl_term, wilson_ci
from llmnav_local.bench.trialset import START_MARGIN_M
from llmnav_local.errors import UserError
from llmnav_local.robotics import footprint
from llmnav_local.robotics.scene import load_scene

SCENES = ("living_room", "kitchen", "bedroom")


def load_records(path: str | Path) -> list[dict]:
    """Every record of a records.jsonl, or of a gzipped one (`.jsonl.gz`), in file order."""
    path = Path(path)
    try:
        with (gzip.open if path.name.endswith(".gz") else open)(path, "rt", encoding="utf-8") as f:
            recs = [json.loads(line) for line in f if line.strip()]
    except (OSError, ValueError, EOFError) as exc:
        raise UserError(f"{path}: cannot read the records ({getattr(exc, 'strerror', None) or exc})") from None
    if not recs:
        raise UserError(f"{path}: no records in it")
    return recs


class _Trapped:
    """A start whose footprint overlaps furniture or a wall (closer than the trial generator's
    margin): trial format 1 drew 9 of 30 such starts; format 2 draws none."""

    def __init__(self):
        self.scenes: dict = {}

    def __call__(self, r: dict) -> bool:
        sc = self.scenes.get(r["scene"]) or self.scenes.setdefault(r["scene"], load_scene(r["scene"]))
        return footprint.clearance(sc, *r["start"]) < START_MARGIN_M


def event_kind(e: dict) -> str:
    """A robust drive's event, as the events table names it."""
    if e["kind"] == "escape":
        return "escape" if e.get("ok") else "escape (none found)"
    if e["kind"] != "replan":
        return e["kind"]
    why = e["why"]
    if why.startswith("recovery"):
        return "replan (recovery round)"
    if "blocked" in why:
        return "replan (path ahead blocked)"
    if "off the path" in why:
        return "replan (off the path)"
    if "made room" in why:
        return "replan (after making room)"
    return f"replan ({why})"


def planner_tables(paths) -> str:
    """The tables for one or more records files (one per planner); with two, the paired SPL too."""
    runs = [load_records(p) for p in paths]
    lines = scene_table(runs)
    if len(runs) == 2:
        lines += paired_spl(*runs)
    return "\n".join(lines) + "\n"


def scene_table(runs: list[list[dict]]) -> list[str]:
    trapped = _Trapped()
    lines = ["| planner | scene | n | reachable | SR reachable [%] | collisions / trial | trials touching [%] "
             "| collisions / trial, starts overlapping furniture excluded | SPL reachable | SR all [%] | TL [m] | NE [m] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    events = {}
    for recs in runs:
        planner = recs[0].get("planner", "paper")
        for sc in SCENES:
            rs = [r for r in recs if r["scene"] == sc]
            reach = [r for r in rs if r["reachable"]]
            if not reach:
                continue
            k = sum(record_success(r) for r in reach)
            lo, hi = wilson_ci(k, len(reach))
            coll = sum(r["collisions"] for r in rs) / len(rs)
            touch = 100 * sum(r["collisions"] > 0 for r in rs) / len(rs)
            free = [r for r in rs if not trapped(r)]
            coll_free = sum(r["collisions"] for r in free) / len(free) if free else float("nan")
            spl = sum(spl_term(record_success(r), r["shortest_m"], r["path_length_m"]) for r in reach) / len(reach)
            sr_all = 100 * sum(record_success(r) for r in rs) / len(rs)
            tl = sum(r["path_length_m"] for r in rs) / len(rs)
            ne = sum(r["final_dist_m"] for r in rs) / len(rs)
            lines.append(f"| {planner} | {sc} | {len(rs)} | {len(reach)} | {100 * k / len(reach):.1f} "
                         f"({100 * lo:.1f}–{100 * hi:.1f}) | {coll:.3f} | {touch:.1f} | {coll_free:.3f} (n={len(free)}) "
                         f"| {spl:.3f} | {sr_all:.1f} | {tl:.2f} | {ne:.3f} |")
            if "recoveries" in rs[0]:
                c = Counter()
                for r in rs:
                    c.update({event_kind(e) for e in r["recoveries"]})
                events[(planner, sc)] = (len(rs), c)
    if events:
        kinds = sorted({k for _, c in events.values() for k in c})
        lines += ["", "| planner | scene | " + " | ".join(kinds) + " |", "|---|---|" + "---|" * len(kinds)]
        for (planner, sc), (n, c) in events.items():
            lines.append(f"| {planner} | {sc} | " + " | ".join(f"{100 * c[k] / n:.1f} %" for k in kinds) + " |")
    return lines


def paired_spl(first: list[dict], second: list[dict]) -> list[str]:
    """The SPL difference (second minus first) over the targets reachable in both, per scene."""
    import numpy as np

    a, b = ({r["id"]: r for r in recs} for recs in (first, second))
    pa, pb = next(iter(a.values())).get("planner", "paper"), next(iter(b.values())).get("planner", "paper")
    lines = ["", f"| scene | trials | SPL {pa} | SPL {pb} | {pb} − {pa} (95 % paired bootstrap) |", "|---|---|---|---|---|"]
    rng = np.random.default_rng(0)
    for sc in SCENES:
        ids = [i for i, r in a.items() if r["scene"] == sc and r["reachable"] and i in b]
        if not ids:
            continue
        ta = np.array([spl_term(record_success(a[i]), a[i]["shortest_m"], a[i]["path_length_m"]) for i in ids])
        tb = np.array([spl_term(record_success(b[i]), b[i]["shortest_m"], b[i]["path_length_m"]) for i in ids])
        d = tb - ta
        boot = d[rng.integers(len(d), size=(2000, len(d)))].mean(axis=1)
        lo, hi = np.percentile(boot, [2.5, 97.5])
        lines.append(f"| {sc} | {len(ids)} | {ta.mean():.3f} | {tb.mean():.3f} | {d.mean():+.3f} "
                     f"({lo:+.3f} to {hi:+.3f}) |")
    return lines


def clustered_tables(paper_path, robust_path) -> str:
    """The SPL difference and the second file's collisions per trial, with 95 % intervals by
    trial, by start pose and by (start, target)."""
    a, b = ({r["id"]: r for r in load_records(p)} for p in (paper_path, robust_path))
    lines = ["| scene | trials | clusters | robust - paper SPL | 95 % by trial | 95 % by start pose "
             "| 95 % by (start, target) |", "|---|---|---|---|---|---|---|"]
    for sc in SCENES:
        ids = [i for i, r in a.items() if r["scene"] == sc and r["reachable"] and i in b]
        if not ids:
            continue
        d = [spl_term(record_success(b[i]), b[i]["shortest_m"], b[i]["path_length_m"])
             - spl_term(record_success(a[i]), a[i]["shortest_m"], a[i]["path_length_m"]) for i in ids]
        by_trial = cluster_bootstrap_ci(d, ids)
        by_start = cluster_bootstrap_ci(d, [tuple(a[i]["start"]) for i in ids])
        by_pair = cluster_bootstrap_ci(d, [(tuple(a[i]["start"]), tuple(a[i]["target"])) for i in ids])
        n_start = len({tuple(a[i]["start"]) for i in ids})
        lines.append(f"| {sc} | {len(ids)} | {n_start} starts | {sum(d) / len(d):+.3f} "
                     f"| {by_trial[0]:+.3f} to {by_trial[1]:+.3f} | {by_start[0]:+.3f} to {by_start[1]:+.3f} "
                     f"| {by_pair[0]:+.3f} to {by_pair[1]:+.3f} |")
    lines += ["", "| scene | robust collisions/trial | 95 % by trial | 95 % by start pose |", "|---|---|---|---|"]
    for sc in SCENES:
        rs = [r for r in b.values() if r["scene"] == sc]
        if not rs:
            continue
        c = [r["collisions"] for r in rs]
        t = cluster_bootstrap_ci(c, [r["id"] for r in rs], 0.0)
        s = cluster_bootstrap_ci(c, [tuple(r["start"]) for r in rs], 0.0)
        lines.append(f"| {sc} | {sum(c) / len(c):.3f} | {t[0]:.3f} to {t[1]:.3f} | {s[0]:.3f} to {s[1]:.3f} |")
    return "\n".join(lines) + "\n"
