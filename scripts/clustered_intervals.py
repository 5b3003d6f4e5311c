"""The planner claims judged on intervals clustered by start pose and by (start, target): the
paired SPL difference robust - paper per scene, and the robust planner's collisions per trial.
Trials that share a start pose (10 per scene) are not independent draws, so resampling whole
clusters gives the honest interval. Developer measurement (issue: honest reports).

    python scripts/clustered_intervals.py results/bench-conventional/paper/records.jsonl \
        results/bench-conventional/robust/records.jsonl
"""
import json
import sys

from llmnav_local.bench.metrics import cluster_bootstrap_ci, record_success, spl_term


def load(path):
    return {r["id"]: r for r in map(json.loads, open(path, encoding="utf-8"))}


def main(paper_path, robust_path):
    a, b = load(paper_path), load(robust_path)
    print("| scene | trials | clusters | robust - paper SPL | 95 % by trial | 95 % by start pose | 95 % by (start, target) |")
    print("|---|---|---|---|---|---|---|")
    for sc in ("living_room", "kitchen", "bedroom"):
        ids = [i for i, r in a.items() if r["scene"] == sc and r["reachable"] and i in b]
        d = [spl_term(record_success(b[i]), b[i]["shortest_m"], b[i]["path_length_m"])
             - spl_term(record_success(a[i]), a[i]["shortest_m"], a[i]["path_length_m"]) for i in ids]
        by_trial = cluster_bootstrap_ci(d, ids)
        by_start = cluster_bootstrap_ci(d, [tuple(a[i]["start"]) for i in ids])
        by_pair = cluster_bootstrap_ci(d, [(tuple(a[i]["start"]), tuple(a[i]["target"])) for i in ids])
        n_start = len({tuple(a[i]["start"]) for i in ids})
        print(f"| {sc} | {len(ids)} | {n_start} starts | {sum(d) / len(d):+.3f} | {by_trial[0]:+.3f} to {by_trial[1]:+.3f} "
              f"| {by_start[0]:+.3f} to {by_start[1]:+.3f} | {by_pair[0]:+.3f} to {by_pair[1]:+.3f} |")
    print()
    print("| scene | robust collisions/trial | 95 % by trial | 95 % by start pose |")
    print("|---|---|---|---|")
    for sc in ("living_room", "kitchen", "bedroom"):
        rs = [r for r in b.values() if r["scene"] == sc]
        c = [r["collisions"] for r in rs]
        t = cluster_bootstrap_ci(c, [r["id"] for r in rs], 0.0)
        s = cluster_bootstrap_ci(c, [tuple(r["start"]) for r in rs], 0.0)
        print(f"| {sc} | {sum(c) / len(c):.3f} | {t[0]:.3f} to {t[1]:.3f} | {s[0]:.3f} to {s[1]:.3f} |")


if __name__ == "__main__":
    main(*sys.argv[1:3])
