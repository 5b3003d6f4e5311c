"""Helpers of the fault-injection tests: the CLI in a subprocess, a small tmpfs (root only), a
disk filled to the last byte, and one lone bench run to compare every faulted run against.
(A module of its own, not a conftest.py: tests/conftest.py is imported by that name elsewhere.)"""
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

from llmnav_local.bench.records import TIMING_FIELDS

CLI = [sys.executable, "-m", "llmnav_local.cli"]
TRIALS = 6  # bedroom conventional trials of a faulted bench: about 0.5 s each
BENCH = ["bench", "--scene", "bedroom", "--method", "conventional", "--trials", str(TRIALS), "--no-progress"]
BUG = "a bug in llmnav-local"


def cli(*args, cwd=None, env=None, timeout=120, base=CLI) -> subprocess.CompletedProcess:
    return subprocess.run([*base, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env={**os.environ, **(env or {})})


def start(*args, cwd=None, env=None) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=cwd, env={**os.environ, **(env or {})})


def lines_of(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def wait_for_records(proc: subprocess.Popen, path: Path, n: int, wait_s: float = 120) -> None:
    deadline = time.time() + wait_s
    while lines_of(path) < n:
        assert proc.poll() is None, f"the bench ended before {n} records: {proc.communicate()}"
        assert time.time() < deadline, f"no {n} records in {wait_s} s"
        time.sleep(0.05)


def records(path: Path) -> list[dict]:
    """The records in file order without their timings; every line must be whole JSON."""
    data = path.read_bytes()
    assert data.endswith(b"\n"), "the records file ends in a torn line"
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING_FIELDS} for line in data.splitlines()]


def one_line(text: str, prefix: str) -> str:
    found = [ln for ln in text.splitlines() if ln.startswith(prefix)]
    assert len(found) == 1, text[-3000:]
    assert BUG not in text and "Traceback" not in text, text[-3000:]
    return found[0]


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"/")
            for p in sorted(folder.rglob("*"))}


@contextlib.contextmanager
def mounted_tmpfs(path: Path, size: str = "1m", read_only: bool = False):
    """A tmpfs at `path` (made if missing) for the test's lifetime; skips the test without root or mount."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs (a full or read-only disk)")
    opts = f"size={size}" + (",ro" if read_only else "")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill(folder: Path) -> Path:
    """Write a file into `folder` until its disk takes no byte more; the file."""
    filler = folder / f"filler-{uuid.uuid4().hex[:6]}"
    with open(filler, "wb", buffering=0) as f:
        for block in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    f.write(b"\0" * block)
            except OSError:
                pass
    return filler


@pytest.fixture(scope="session")
def lone():
    """The records of a lone, uninterrupted run of BENCH (file order, timings left out)."""
    folder = Path(tempfile.mkdtemp(prefix="llmnav-lone-"))
    r = cli(*BENCH, "--out", folder / "b")
    assert r.returncode == 0, r.stdout + r.stderr
    recs = records(folder / "b" / "records.jsonl")
    assert len(recs) == TRIALS
    return recs
