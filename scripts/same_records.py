"""Are two bench runs' records the same, trial by trial, timings aside?

    python scripts/same_records.py NEW/records.jsonl results/bench-conventional/robust/records.jsonl

Every key of the first file must be in the second, and each record must equal the other's in
every field but the timings (bench.records.TIMING_FIELDS: wall_s, model_s), floats included,
exactly (the records are rounded when written, so equal runs give equal text). The second file
may hold more trials (the committed records hold all three scenes). Prints the first few
differences; exits 1 when there is any.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from llmnav_local.bench.records import TIMING_FIELDS, read_records


def differences(new: dict, ref: dict, tol: float = 0.0) -> list[str]:
    """One line per key missing from `ref` or per field that differs (floats by more than `tol`)."""
    out = []
    for key, rec in new.items():
        other = ref.get(key)
        if other is None:
            out.append(f"{key}: not in the reference")
            continue
        for f in sorted((set(rec) | set(other)) - set(TIMING_FIELDS)):
            a, b = rec.get(f, "<absent>"), other.get(f, "<absent>")
            if not _equal(a, b, tol):
                out.append(f"{key}: {f} {_short(a)} != {_short(b)}")
    return out


def _equal(a, b, tol: float) -> bool:
    if isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        return abs(a - b) <= tol
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_equal(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k], tol) for k in a)
    return a == b


def _short(v) -> str:
    s = repr(v)
    return s if len(s) < 80 else s[:77] + "..."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("new", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("--tol", type=float, default=0.0, help="allowed float difference (default 0: exact)")
    args = ap.parse_args(argv)
    new, ref = read_records(args.new, repair=False), read_records(args.reference, repair=False)
    diff = differences(new, ref, args.tol)
    for line in diff[:20]:
        print(line)
    changed = len({line.split(":")[0] for line in diff})
    print(f"{len(new)} records compared with {args.reference}: {len(new) - changed} identical, {changed} differ"
          + (" (timings aside)" if not changed else ""))
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
