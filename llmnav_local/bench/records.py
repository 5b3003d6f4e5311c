"""The records file: one JSON line per finished trial, read back on resume; the run's manifest; a progress line.

`bench.json` next to `records.jsonl` (written by the driver when a command starts, the same for
every rerun of that command) holds the command's job order (record keys), the share of unreachable
point targets per scene over all generated trials, and the planner: with it, a report rebuilt from
the records alone equals the one the run wrote (the tables and pictures depend on the order).
After a Ray run that lost workers with their nodes, it also says what that cost (`recovery`).
"""
from __future__ import annotations

import gzip
import json
import math
import sys
import time
from pathlib import Path
from typing import Self

from llmnav_local.bench.metrics import REQUIRED_KEYS
from llmnav_local.errors import UserError
from llmnav_local.fileio import append_whole, disk_error, warn, write_atomic

RECORDS_FILE = "records.jsonl"
RECORDS_GZ = RECORDS_FILE + ".gz"  # a finished run, compressed to be kept (results/): read, never appended to
MANIFEST_FILE = "bench.json"
MANIFEST_FORMAT = 1
RECORD_STR_KEYS = ("key", "scene", "method")  # with metrics.REQUIRED_KEYS, what every trial record holds
TIMING_FIELDS = ("wall_s", "model_s", "prime", "decide_s")  # the only fields that differ between identical runs
# (prime: whether the system prompt was kept, loaded or evaluated depends on what ran before in the worker)


IN_FILE_ONLY = ("trajectory",)  # fields a record keeps on disk but a running bench need not hold


def slim_record(rec: dict) -> dict:
    """The record as a bench holds it in memory while it runs: without its trajectory (the
    records file keeps it; no metric or table reads it), so memory stays flat over a long run."""
    return {k: v for k, v in rec.items() if k not in IN_FILE_ONLY}


def read_some(path: Path, keys: set[str]) -> dict[str, dict]:
    """The whole records of `keys` from a records file, one line in memory at a time (the report's
    sample trajectories, after a run that held its records slim); unreadable lines are skipped."""
    out: dict[str, dict] = {}
    try:
        with (gzip.open if path.name.endswith(".gz") else open)(path, "rb") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                except (ValueError, RecursionError):
                    continue
                if isinstance(rec, dict) and rec.get("key") in keys:
                    out[rec["key"]] = rec
    except OSError:
        return out
    return out


def read_records(path: Path, repair: bool = True) -> dict[str, dict]:
    """Records by key, in file order; a trailing partial line (a kill mid-write) is cut off the file,
    with a warning (`repair=False`: only left out, the file is not touched; for a reader while a run
    may be writing)."""
    try:
        if not path.exists():
            return {}
        data = path.read_bytes()
        if path.name.endswith(".gz"):
            data, repair = gzip.decompress(data), False
    except (OSError, EOFError) as exc:  # a folder in its place, no permission, a cut-off .gz
        raise UserError(f"{path}: cannot read the records file ({getattr(exc, 'strerror', None) or exc})") from None
    out, good_end, pos = {}, 0, 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        if nl < 0:
            break  # no newline: the last write did not finish
        line = data[pos:nl]
        try:
            rec = json.loads(line) if line.strip() else None
        except (ValueError, RecursionError):
            rec = ...
        if rec is ...:
            if data.find(b"\n", nl + 1) >= 0:
                line_no = data.count(b"\n", 0, pos) + 1
                raise UserError(f"{path}: line {line_no} is not JSON; fix or remove it")
            break  # a garbled last line
        if rec is not None:
            problem = _record_problem(rec)
            if problem:
                line_no = data.count(b"\n", 0, pos) + 1
                raise UserError(f"{path}: line {line_no} is not a trial record ({problem}); fix or remove it")
            out[rec["key"]] = rec
        pos = good_end = nl + 1
    if repair and good_end < len(data):
        warn(f"{path}: its last line was cut short ({len(data) - good_end} bytes, a run killed while "
             f"writing it?); removed it, so that trial runs again")
        try:
            with path.open("r+b") as f:
                f.truncate(good_end)
        except OSError as exc:
            raise disk_error(exc, path, kept="no record was changed") or exc
    return out


def records_in(folder: Path) -> Path:
    """The records file of a bench --out folder: `records.jsonl`, else a kept `records.jsonl.gz`."""
    plain = folder / RECORDS_FILE
    return plain if plain.exists() or not (folder / RECORDS_GZ).is_file() else folder / RECORDS_GZ


def _record_problem(rec) -> str:
    """What makes a parsed line not a trial record, or "" when it is one."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    for k in RECORD_STR_KEYS:
        if not isinstance(rec.get(k), str) or not rec[k]:
            return f"no {k!r}" if k not in rec else f"{k!r} must be a non-empty string"
    missing = [k for k in REQUIRED_KEYS if k not in rec]
    if missing:
        return "no " + ", ".join(repr(k) for k in missing)
    for k in ("final_dist_m", "min_dist_m", "path_length_m"):
        v = rec[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            return f"{k!r} must be a finite number >= 0, got {v!r}"
    v = rec["shortest_m"]
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
        return f"'shortest_m' must be a number or null, got {v!r}"
    if not isinstance(rec["reachable"], bool):
        return f"'reachable' must be true or false, got {rec['reachable']!r}"
    return ""


def write_manifest(out: Path, keys: list[str], unreachable: dict[str, float], planner: str,
                   settings: dict | None = None, profile: dict | None = None, recovery: dict | None = None) -> Path:
    """`out/bench.json`: the job order of this command, the unreachable shares (0..1) and the
    drives' and planner's settings (sim.drive_settings.DriveSettings.as_dict), atomically; after
    the run, also its profile (sim.profile.bench_profile: wall, physics, the sections) and, when
    Ray workers were lost with their nodes, what that cost (ray_backend.Recovery.as_dict)."""
    path = Path(out) / MANIFEST_FILE
    data = {"format": MANIFEST_FORMAT, "planner": planner, "unreachable_share": unreachable, "keys": keys}
    if settings is not None:
        data["settings"] = settings
    if profile is not None:
        data["profile"] = profile
    if recovery is not None:
        data["recovery"] = recovery
    return write_atomic(path, json.dumps(data, indent=0) + "\n")


def read_manifest(folder: Path) -> dict | None:
    """The manifest next to the records, or None when there is none; a broken one is a UserError."""
    path = Path(folder) / MANIFEST_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot read the run's manifest ({exc}); remove it to report the records "
                        "in file order") from None
    ok = (isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT and isinstance(data.get("keys"), list)
          and all(isinstance(k, str) for k in data["keys"]) and isinstance(data.get("unreachable_share"), dict))
    if not ok:
        raise UserError(f"{path}: not a bench manifest of format {MANIFEST_FORMAT}; remove it to report the "
                        "records in file order")
    return data


class RecordsFile:
    """The records file of a run, open to append whole lines; `done` (key -> slim record) and the
    progress bar follow each record written. A full or read-only disk is a DiskError that says
    what the file holds (`kept`). `first()` runs before the file is opened (the manifest)."""

    def __init__(self, path: Path, jobs: list, done: dict, progress: bool = True, first=None):
        self.path, self.jobs, self.done = path, jobs, done
        if first is not None:
            self.on_disk(first)
        self.f = self.on_disk(lambda: path.open("ab", buffering=0))
        self.bar = Progress(len(jobs), sum(1 for j in jobs if j.key in done), progress)

    def write(self, rec: dict) -> None:
        try:
            append_whole(self.f, (json.dumps(rec, ensure_ascii=False) + "\n").encode("utf-8"))
        except OSError as exc:
            raise disk_error(exc, self.path, kept=self.kept()) or exc
        self.done[rec["key"]] = slim_record(rec)
        self.bar.step(rec)

    def on_disk(self, fn):
        """`fn()`, an OSError of the disk's made a DiskError that says what the records file holds."""
        try:
            return fn()
        except OSError as exc:
            raise disk_error(exc, kept=self.kept()) or exc

    def kept(self, fix: str = "free some space and ") -> str:
        """What a stopped run leaves: how many whole records, and how to go on (`fix` first)."""
        jobs, done = self.jobs, self.done
        n = sum(1 for j in jobs if j.key in done)
        if n == 0:
            return f"no trial record was written to {self.path}; {fix}rerun the same command"
        upto = all(j.key in done for j in jobs[:n])
        what = f"records up to trial {n} of {len(jobs)}" if upto else f"records of {n} of {len(jobs)} trials"
        return f"{what} are complete in {self.path}; {fix}rerun the same command to resume"

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()
        self.f.close()


class Progress:
    """A one-line progress report on stderr: done/total, rate, ETA."""

    def __init__(self, total: int, resumed: int, enabled: bool = True, label: str = "bench"):
        self.total, self.resumed, self.enabled, self.label = total, resumed, enabled, label
        self.done = resumed
        self.t0 = time.perf_counter()
        self._last = 0.0

    def step(self, rec: dict | None = None) -> None:
        self.done += 1
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.5 or self.done == self.total):
            self._last = now
            new = self.done - self.resumed
            rate = new / max(now - self.t0, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            what = f" last {rec['scene']}/{rec['method']}" if rec else ""
            sys.stderr.write(f"\r[{self.label}] {self.done}/{self.total} trials"
                             f"{f' ({self.resumed} resumed)' if self.resumed else ''}, {rate:.2f}/s, "
                             f"ETA {_fmt_s(eta)}{what}   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
