"""Are two bench runs' records the same, trial by trial, timings aside?

Every key of the first file must be in the second, and each record must equal the other's in
every field but the timings (`records.TIMING_FIELDS`), floats included, exactly by default (the
records are rounded when written, so equal runs give equal text). The second file may hold more
trials (the committed records hold all three scenes).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from llmnav_local.bench.records import TIMING_FIELDS, read_records
from llmnav_local.errors import UserError


@dataclass
class RecordsDiff:
    compared: int  # records of the first file
    changed: int  # of them, those missing from the reference or different in a field
    lines: list[str]  # one per missing key or differing field


def diff_records(new: Path, reference: Path, tol: float = 0.0) -> RecordsDiff:
    """The records of `new` against those of `reference` (files are read, never repaired)."""
    recs = []
    for path in (new, reference):
        if not path.is_file():
            raise UserError(f"{path}: no records file there")
        recs.append(read_records(path, repair=False))
    lines = differences(recs[0], recs[1], tol)
    return RecordsDiff(len(recs[0]), len({line.split(":")[0] for line in lines}), lines)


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
