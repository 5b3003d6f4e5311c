"""The benchmark report's pictures: SR and SPL per scene and method, and sample trajectories."""
from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from llmnav_local.bench.metrics import record_success, summarize
from llmnav_local.bench.records import read_some
from llmnav_local.fileio import writing


def method_label(rec: dict) -> str:
    return rec["method"] if rec["method"] != "agent" else f"agent ({rec['model']})"


def group_by(records, key) -> "OrderedDict[tuple, list[dict]]":
    out: OrderedDict[tuple, list[dict]] = OrderedDict()
    for r in records:
        out.setdefault(key(r), []).append(r)
    return out


def plot_rates(records, path: Path) -> Path:
    from llmnav_local.viz.plot import free_closed_figures, plt

    groups = group_by(records, lambda r: (r["scene"], method_label(r)))
    scenes = list(dict.fromkeys(k[0] for k in groups))
    labels = list(dict.fromkeys(k[1] for k in groups))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    width = 0.8 / max(1, len(labels))
    for ax, key, scale, name in ((axes[0], "SR", 1.0, "SR@0.5m [%]"), (axes[1], "SPL", 1.0, "SPL")):
        for m, label in enumerate(labels):
            xs, ys, err = [], [], [[], []]
            for i, sc in enumerate(scenes):
                recs = groups.get((sc, label))
                if not recs:
                    continue
                s = summarize(recs, intervals="cluster")
                v, (lo, hi) = s[key], s[f"{key}_ci"]
                if not all(math.isfinite(u) for u in (lo, hi)):
                    lo = hi = v
                xs.append(i + (m - (len(labels) - 1) / 2) * width)
                ys.append(v * scale)
                err[0].append(max(0.0, v - lo) * scale)  # yerr must be >= 0
                err[1].append(max(0.0, hi - v) * scale)
            ax.bar(xs, ys, width, yerr=err, capsize=3, label=label)
        ax.set_xticks(range(len(scenes)), scenes)
        ax.set_ylabel(name)
        ax.set_ylim(0, 100 if key == "SR" else 1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("SR and SPL per scene and method (95 % cluster-bootstrap CI over distinct trials)", fontsize=10)
    fig.tight_layout()
    with writing(path):
        fig.savefig(path)
    plt.close(fig)
    del fig, axes
    free_closed_figures()
    return path


def plot_trajectories(records, out: Path, records_path: Path | None = None, per_method: int = 8) -> list[Path]:
    from llmnav_local.robotics.grid import build_occupancy
    from llmnav_local.viz.plot import draw_scene, free_closed_figures, plt
    from llmnav_local.robotics.scene import load_scene_name

    paths = []
    for sc_name, recs in group_by(records, lambda r: r["scene"]).items():
        by_method = group_by(recs, method_label)
        scene = load_scene_name(sc_name)  # a name from the records file, never a path
        grid = build_occupancy(scene)
        n = len(by_method)
        fig, axes = plt.subplots(1, n, figsize=(7 * n, 6 * scene.depth / scene.width + 1), dpi=100, squeeze=False)
        for ax, (label, mrecs) in zip(axes[0], by_method.items()):
            draw_scene(ax, scene, grid, labels=True)
            # a fixed random sample: spread over starts and targets, the same on every report
            pick = sorted(np.random.default_rng(0).choice(len(mrecs), min(per_method, len(mrecs)), replace=False))
            picked = [mrecs[i] for i in pick]
            slim = {r["key"] for r in picked if "trajectory" not in r}
            full = read_some(records_path, slim) if slim and records_path is not None else {}
            for r in picked:
                traj = full.get(r["key"], r).get("trajectory") or []
                colour = "#2ca02c" if record_success(r) else "#d62728"
                if len(traj) > 1:
                    xs, ys = zip(*traj)
                    ax.plot(xs, ys, "-", color=colour, lw=1.4, alpha=0.85)
                ax.plot(*r["start"][:2], "o", ms=6, mfc="white", mec=colour)
                ax.plot(*r["target"], "*", ms=11, mfc=colour, mec="k")
            ok = sum(record_success(r) for r in mrecs)
            ax.set_title(f"{scene.title}, {label}: sample trajectories (green success, red failure); "
                         f"SR {100 * ok / len(mrecs):.0f}% of {len(mrecs)}", fontsize=8)
        fig.tight_layout()
        p = out / f"trajectories_{sc_name}.png"
        with writing(p):
            fig.savefig(p)
        plt.close(fig)
        del fig, axes
        paths.append(p)
    free_closed_figures()
    return paths
