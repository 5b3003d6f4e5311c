"""`bench --backend ray --address` on a two-node cluster that loses a node mid-run: the lost worker's
trial is redone on the live node, and the records equal a one-process run's; with every node gone,
one error line and the records so far kept, and the same command resumes once a node is back.

The clusters are `ray.cluster_utils.Cluster`s of this test's own (every Ray process carries its mark,
so the test sees that none is left). Trials are ~0.1 s, so the trial set is big enough for the
removal to land mid-run: a node lost after the last trial would test nothing.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from test_ray import needs_ray, no_ray_left, strip

from llmnav_local.bench.records import MANIFEST_FILE, RECORDS_FILE, read_records
from llmnav_local.bench.runner import run_bench

CLI = [sys.executable, "-m", "llmnav_local.cli"]
TRIALS = 60  # bedroom point trials (the tracker's case): two workers take 5-15 s for them on 2 busy cores
REMOVE_AFTER = 17  # records in when the worker node is removed
STORE_BYTES = 80 * 1024**2  # each node's object store: records are a few kB
pytestmark = [needs_ray, pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")]


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """The records of the same trials, run in this process."""
    out = tmp_path_factory.mktemp("one")
    return run_bench(out, scenes="bedroom", methods="conventional", trials=TRIALS, workers=1, progress=False)


@pytest.fixture
def cluster(monkeypatch):
    """(start, mark): `start(head_cpus, worker_cpus)` makes a cluster of a head node and one worker
    node on this machine and returns it and the worker node; every Ray process carries `mark`."""
    mark = uuid.uuid4().hex
    monkeypatch.setenv("LLMNAV_TEST_MARK", mark)
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    from ray.cluster_utils import Cluster

    made = []

    def start(head_cpus: int, worker_cpus: int):
        head = {"num_cpus": head_cpus, "object_store_memory": STORE_BYTES, "include_dashboard": False}
        c = Cluster(initialize_head=True, head_node_args=head)
        made.append(c)
        worker = c.add_node(num_cpus=worker_cpus, object_store_memory=STORE_BYTES)
        c.wait_for_nodes()
        return c, worker

    yield start, mark
    for c in made:
        c.shutdown()
    assert no_ray_left(mark) == []  # no raylet, GCS or actor of the cluster left


def bench_cmd(out: Path, address: str) -> list[str]:
    return [*CLI, "bench", "--method", "conventional", "--scene", "bedroom", "--trials", str(TRIALS), "--no-progress",
            "--backend", "ray", "--workers", "2", "--address", address, "--out", str(out)]


def run_and_remove(cmd: list[str], records: Path, c, node, wait_s: float = 180) -> subprocess.CompletedProcess:
    """Start `cmd`, remove `node` from `c` once `records` holds REMOVE_AFTER lines, wait for its end."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=records.parent)
    deadline = time.time() + wait_s
    while time.time() < deadline and proc.poll() is None and not (
            records.exists() and records.read_text().count("\n") >= REMOVE_AFTER):
        time.sleep(0.02)
    lines_then = records.read_text().count("\n") if records.exists() else 0
    c.remove_node(node)
    out, err = proc.communicate(timeout=wait_s)
    assert lines_then < len(read_records(records, repair=False)) or proc.returncode != 0, \
        f"the run ended before the node was removed; raise TRIALS\n{err[-2000:]}"
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def test_a_lost_node_has_its_trial_redone_on_the_live_node(one_process, cluster, tmp_path):
    start, _ = cluster
    c, worker = start(head_cpus=1, worker_cpus=1)  # one actor on each node
    out = tmp_path / "ray"
    out.mkdir()
    shutil.copytree(one_process.out / "trials", out / "trials")
    records = out / RECORDS_FILE
    r = run_and_remove(bench_cmd(out, c.address), records, c, worker)
    assert r.returncode == 0 and "Traceback" not in r.stderr and "a bug" not in r.stderr, r.stdout + r.stderr
    n = len(one_process.records)
    assert f"{n} trials ({n} run now, 0 resumed)" in r.stdout
    died = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: a Ray worker died")]
    assert len(died) == 1 and "is redone on another worker" in died[0], r.stderr
    lost = json.loads((out / MANIFEST_FILE).read_text())["recovery"]
    assert lost["trials_redone"] == 1 and lost["work_lost_s"] >= 0 and lost["workers_back"] == 0  # no CPU free for it
    assert (f"warning: Ray workers were lost: 1 trial redone, {lost['work_lost_s']:.1f} s of work lost"
            in r.stderr.splitlines()), r.stderr
    lines = records.read_text().splitlines()
    assert len(lines) == n == len({json.loads(ln)["key"] for ln in lines})  # none lost, none twice
    assert strip(read_records(records).values()) == strip(read_records(one_process.records_path).values())


def test_with_every_node_gone_the_run_stops_and_the_same_command_resumes(one_process, cluster, tmp_path):
    start, _ = cluster
    c, worker = start(head_cpus=0, worker_cpus=2)  # both actors on the worker node
    out = tmp_path / "ray"
    out.mkdir()
    shutil.copytree(one_process.out / "trials", out / "trials")
    records = out / RECORDS_FILE
    cmd = bench_cmd(out, c.address)
    r = run_and_remove(cmd, records, c, worker)
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert r.returncode == 1 and "Traceback" not in r.stderr and len(errors) == 1, r.stderr
    assert "every Ray worker of this run was lost and no node of the cluster has a CPU left" in errors[0]
    assert errors[0].endswith("rerun the same command to resume"), errors[0]
    kept = read_records(records, repair=False)
    assert REMOVE_AFTER <= len(kept) == len(records.read_text().splitlines()) < len(one_process.records)
    c.add_node(num_cpus=2, object_store_memory=STORE_BYTES)  # a node is back: the same command goes on
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=out, timeout=180, check=False)
    n = len(one_process.records)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{n} trials ({n - len(kept)} run now, {len(kept)} resumed)" in again.stdout
    assert len(records.read_text().splitlines()) == n
    assert strip(read_records(records).values()) == strip(read_records(one_process.records_path).values())
