"""`bench --backend ray`: the same records as `--workers 2`, resumable after a kill, and without Ray
installed one error line that says how to install it. A local Ray start costs several seconds on
2 cores, so the Ray runs are few and small."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from conftest import terminate_after_records

from llmnav_local.bench.records import RECORDS_FILE, TIMING_FIELDS, read_records
from llmnav_local.bench.runner import run_bench

CLI = [sys.executable, "-m", "llmnav_local.cli"]
SCENES = "bedroom,kitchen"
TRIALS = 2  # per scene
BENCH = ["bench", "--method", "conventional", "--scene", SCENES, "--trials", str(TRIALS), "--no-progress"]
needs_ray = pytest.mark.skipif(
    subprocess.run([sys.executable, "-c", "import ray"], capture_output=True).returncode != 0,
    reason="Ray is not installed (scripts/setup.sh installs it: .[dev,ray])")


def strip(records):
    return sorted(({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records), key=lambda r: r["key"])


def no_ray_left(mark: str, wait_s: float = 15.0) -> list[str]:
    """The processes (Ray's raylet, GCS, workers included: they inherit the environment) still
    carrying `mark` after up to `wait_s`."""
    def marked(pid: str) -> bool:
        try:
            return mark.encode() in Path(f"/proc/{pid}/environ").read_bytes()
        except OSError:
            return False

    deadline = time.time() + wait_s
    while True:
        left = [p for p in os.listdir("/proc") if p.isdigit() and int(p) != os.getpid() and marked(p)]
        if not left or time.time() > deadline:
            return [f"{p}: {Path(f'/proc/{p}/cmdline').read_bytes()[:120]!r}" for p in left if marked(p)]
        time.sleep(0.2)


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    out = tmp_path_factory.mktemp("workers")
    return run_bench(out, scenes=SCENES, methods="conventional", trials=TRIALS, workers=2, progress=False)


@needs_ray
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
def test_ray_on_one_machine_gives_the_records_of_two_workers_and_leaves_no_process(two_workers, tmp_path):
    mark = uuid.uuid4().hex
    out = tmp_path / "ray"
    r = subprocess.run([*CLI, *BENCH, "--backend", "ray", "--workers", "2", "--out", str(out)], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300, env=dict(os.environ, LLMNAV_TEST_MARK=mark))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert f"{2 * TRIALS} trials ({2 * TRIALS} run now, 0 resumed)" in r.stdout
    got = read_records(out / RECORDS_FILE)
    assert strip(got.values()) == strip(read_records(two_workers.records_path).values())  # whole, as written
    assert len((out / RECORDS_FILE).read_text().splitlines()) == 2 * TRIALS
    assert no_ray_left(mark) == []  # ray.shutdown() took the local Ray down
    # the report: the same Table 1 as the workers' run (records in job order), but for the wall time
    from llmnav_local.bench.report import rebuild_report

    def table1(folder):
        text = rebuild_report(folder, tmp_path / folder.name / "rep").report.table1
        assert text.splitlines()[0].endswith("| wall [s/trial] |")
        return [line.rsplit("|", 2)[0] for line in text.splitlines()]

    assert table1(out) == table1(two_workers.out)


@needs_ray
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
def test_a_killed_ray_run_resumes_to_the_same_records(two_workers, tmp_path, monkeypatch):
    mark = uuid.uuid4().hex
    env = dict(os.environ, LLMNAV_TEST_MARK=mark)
    cmd = [*CLI, "bench", "--method", "conventional", "--scene", SCENES, "--trials", "6", "--no-progress",
           "--backend", "ray", "--workers", "2", "--out", str(tmp_path)]
    shutil.copytree(two_workers.out / "trials", tmp_path / "trials")
    records = tmp_path / RECORDS_FILE
    terminate_after_records(cmd, env, records, cwd=tmp_path)
    assert no_ray_left(mark) == []  # no orphaned raylet, GCS or actor
    done = read_records(records)
    assert 2 <= len(done) < 12 and len(done) == len(records.read_text().splitlines())
    # the same command again: only the rest runs, in-process this time (its Ray inherits the mark)
    monkeypatch.setenv("LLMNAV_TEST_MARK", mark)
    again = run_bench(tmp_path, scenes=SCENES, methods="conventional", trials=6, workers=2, backend="ray",
                      progress=False)
    assert (again.new, again.resumed) == (12 - len(done), len(done))
    assert len(records.read_text().splitlines()) == 12
    first = {r["key"] for r in two_workers.records}  # the trials both runs share: the same records
    assert strip(r for r in again.records if r["key"] in first) == strip(two_workers.records)
    assert no_ray_left(mark) == []


def test_without_ray_the_backend_says_how_to_install_it(tmp_path):
    code = ("import sys\n"
            "sys.modules['ray'] = None  # import ray now raises ImportError\n"
            "from llmnav_local.cli.app import main\n"
            "sys.argv = ['llmnav-local', *sys.argv[1:]]\n"
            "main()\n")
    r = subprocess.run([sys.executable, "-c", code, *BENCH, "--backend", "ray", "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stdout + r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "pip install 'llmnav-local[ray]'" in errors[0], r.stderr
    assert not (tmp_path / "b").exists()  # before any work


def test_backend_options_are_checked_first(tmp_path):
    for args, needle in ((["--backend", "spark"], "unknown --backend 'spark'"),
                         (["--address", "auto"], "--address needs --backend ray")):
        r = subprocess.run([*CLI, *BENCH, *args, "--out", str(tmp_path / "b")], capture_output=True, text=True,
                           cwd=tmp_path, timeout=120)
        errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
        assert r.returncode == 1 and "Traceback" not in r.stderr and len(errors) == 1, r.stderr
        assert needle in errors[0]
        assert not (tmp_path / "b").exists()


def test_an_address_nobody_answers_is_refused_at_once():
    """Ray retries a dead cluster address for minutes; the bench says so before any work."""
    import socket

    from llmnav_local.bench.ray_backend import check_address
    from llmnav_local.errors import UserError

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(UserError, match=f"--address {address}: no Ray cluster answers there"):
            check_address(address)
    assert time.perf_counter() - t0 < 10
    for bad in ("nohost", "host:port", "host:0", ":6379"):
        with pytest.raises(UserError, match="give auto, HOST:PORT or ray://HOST:PORT"):
            check_address(bad)
    check_address(None)  # a local Ray: nothing to check
