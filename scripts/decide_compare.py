"""Two `bench decide` runs of the same cases, side by side: per kind the right decisions and the
median seconds of each, and every case whose decision changed (the goal object, the point, or a
refusal), with both answers and the truth.

    python scripts/decide_compare.py runs/decide-old/decisions.jsonl runs/decide-new/decisions.jsonl

Only the cases both runs hold (same key, same model) are compared. Seconds are the decision's
wall time (the prefix warm-up is not in it); compare them only between runs on the same machine
under the same load.
"""
from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict


def rows(path: str) -> dict[tuple[str, str], dict]:
    out = {}
    for line in open(path, encoding="utf-8"):
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if "done" not in r:  # decisions only, not --drive rows
            out[(r["model"], r["key"])] = r
    return out


def answer(r: dict) -> str:
    return "(refused)" if r["absent"] else str(r["object"] or r["stated"])


def main(a_path: str, b_path: str) -> None:
    a, b = rows(a_path), rows(b_path)
    both = sorted(set(a) & set(b))
    if not both:
        sys.exit("no case is in both runs")
    kinds: dict[tuple, list] = defaultdict(list)
    for k in both:
        kinds[(a[k]["model"], a[k]["vocab"], a[k]["kind"])].append(k)
    print(f"{len(both)} cases in both runs\n")
    print("| model | vocabulary | kind | n | right A | right B | changed | median s A | median s B | B / A |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    changed = []
    for (model, vocab, kind), ks in sorted(kinds.items()):
        ra, rb = sum(a[k]["right"] for k in ks), sum(b[k]["right"] for k in ks)
        ch = [k for k in ks if answer(a[k]) != answer(b[k])]
        changed += ch
        sa, sb = statistics.median(a[k]["seconds"] for k in ks), statistics.median(b[k]["seconds"] for k in ks)
        print(f"| {model} | {vocab} | {kind} | {len(ks)} | {ra} | {rb} | {len(ch)} | {sa:.2f} | {sb:.2f} | "
              f"{sb / sa if sa else float('nan'):.2f} |")
    for vocab in sorted({a[k]["vocab"] for k in both}):
        ks = [k for k in both if a[k]["vocab"] == vocab]
        sa, sb = statistics.median(a[k]["seconds"] for k in ks), statistics.median(b[k]["seconds"] for k in ks)
        print(f"\nall {vocab}-vocabulary cases: median {sa:.2f} s (A) against {sb:.2f} s (B), "
              f"{sum(a[k]['right'] for k in ks)} against {sum(b[k]['right'] for k in ks)} right of {len(ks)}")
    print(f"\n{len(changed)} decisions changed:")
    for k in changed:
        r = a[k]
        print(f"- {r['scene']} {r['vocab']}/{r['kind']}: {r['text']!r}: {answer(r)} -> {answer(b[k])} "
              f"(truth {r['target']}; right {r['right']} -> {b[k]['right']})")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
