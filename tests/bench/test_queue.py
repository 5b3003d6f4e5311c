"""`--workers`: one shared job queue (no worker idles while a trial is left), the same records as
one worker; and `bench report`: the report rebuilt from the records alone equals the run's."""
from __future__ import annotations

import multiprocessing as mp
import tempfile
from pathlib import Path
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from llmnav_local.bench.records import MANIFEST_FILE, RECORDS_FILE, TIMING_FIELDS, read_manifest, read_records
from llmnav_local.bench.report import rebuild_report
from llmnav_local.bench.runner import run_bench
from llmnav_local.bench.workers import JobQueue
from llmnav_local.errors import UserError

CLI = [sys.executable, "-m", "llmnav_local.cli"]


def strip_timing(records):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records]


def _take(queue, w, results, seconds):
    """A worker of the queue test: take jobs until none is left, 'run' each for its seconds."""
    mine = []
    while (job := queue.take(w)) is not None:
        time.sleep(seconds[job])
        mine.append(job)
    results.put((w, mine))


def own(job):
    return job  # each job its own start pose: the lists are the old round-robin split


def test_workers_take_jobs_from_one_queue_so_none_idles():
    """Job 0 is slow: with the old round-robin split its worker also had 2, 4, 6, 8 waiting;
    with the queue the other worker takes them meanwhile (the last first), each job exactly once."""
    n = 9
    seconds = [2.0] + [0.05] * (n - 1)
    ctx = mp.get_context("spawn")
    queue, results = JobQueue(ctx, list(range(n)), 2, key=own), ctx.Queue()
    assert queue.homes == [[0, 2, 4, 6, 8], [1, 3, 5, 7]]
    procs = [ctx.Process(target=_take, args=(queue, w, results, seconds)) for w in range(2)]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    taken = dict(results.get(timeout=60) for _ in procs)
    for p in procs:
        p.join(timeout=10)
    wall = time.perf_counter() - t0
    assert taken == {0: [0], 1: [1, 3, 5, 7, 8, 6, 4, 2]}  # the slow worker took nothing else
    assert wall < 2.0 + 0.05 * (n // 2) + 3.0  # about the slow job alone (plus the spawn)


def test_a_start_pose_stays_with_one_worker_and_the_lists_are_balanced():
    from types import SimpleNamespace

    from llmnav_local.bench.workers import affinity, home_lists

    # 3 scenes x 20 point trials, round-robin over 10 starts, as the bench orders them
    jobs = [SimpleNamespace(task=SimpleNamespace(scene=sc, start=(k % 10, 0.0, 0.0)))
            for sc in ("a", "b", "c") for k in range(20)]
    for n in (1, 2, 3, 4):
        homes = home_lists(jobs, n)
        assert sorted(i for h in homes for i in h) == list(range(len(jobs)))  # every job once
        assert all(h == sorted(h) for h in homes)  # job order kept
        owners = {}
        for w, h in enumerate(homes):
            for i in h:
                assert owners.setdefault(affinity(jobs[i]), w) == w  # one worker per pose
        sizes = [len(h) for h in homes]
        assert max(sizes) - min(sizes) <= 2  # 30 poses of 2 jobs each


def test_no_job_is_taken_after_the_deadline():
    queue = JobQueue(mp.get_context("spawn"), ["a", "b"], 1, key=own)
    assert queue.take(0, deadline=time.time() - 1) is None
    assert queue.take(0, deadline=time.time() + 60) == "a"
    assert queue.take(0) == "b"
    assert queue.take(0) is None


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    return run_bench(out, scenes="bedroom", methods="conventional", trials=4, progress=False)


def test_more_workers_than_cores_give_the_same_records_each_trial_once(one_worker, tmp_path):
    shutil.copytree(one_worker.out / "trials", tmp_path / "trials")
    par = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=4, workers=3, progress=False)
    assert strip_timing(par.records) == strip_timing(one_worker.records)  # in job order
    keys = [line.split('"key": "')[1].split('"')[0] for line in (tmp_path / RECORDS_FILE).read_text().splitlines()]
    assert sorted(keys) == sorted(r["key"] for r in one_worker.records)  # each trial written once


def test_the_run_writes_its_manifest(one_worker):
    m = read_manifest(one_worker.out)
    assert m["keys"] == [r["key"] for r in one_worker.records]
    assert m["unreachable_share"] == one_worker.unreachable_share and m["planner"] == "robust"


# --- bench report ------------------------------------------------------------------------------

def report_files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_bench_report_rebuilds_the_runs_report_from_the_records(tmp_path):
    """A small two-worker run (its records in the order they finished), the report folder deleted,
    `bench report`: the same Markdown, CSV and pictures, byte for byte."""
    out = tmp_path / "bench"
    r = subprocess.run([*CLI, "bench", "--method", "conventional", "--scene", "bedroom,kitchen", "--trials", "2",
                        "--workers", "2", "--out", str(out), "--no-progress"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    written = report_files(out / "report")
    assert {"summary.md", "table1.csv", "families.csv", "sr_spl.png"} <= set(written)
    shutil.rmtree(out / "report")
    shutil.rmtree(out / "trials")  # not needed: records only
    r = subprocess.run([*CLI, "bench", "report", "--out", str(out)], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 trials from" in r.stdout and "| bedroom | conventional |" in r.stdout
    assert report_files(out / "report") == written
    # a path to the records file works too, and --report puts it elsewhere
    r = subprocess.run([*CLI, "bench", "report", "--out", str(out / RECORDS_FILE), "--report", str(tmp_path / "again")],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert report_files(tmp_path / "again") == written


def test_a_report_covers_the_last_commands_trials_in_its_order(one_worker, tmp_path):
    shutil.copytree(one_worker.out / "trials", tmp_path / "trials")
    recs = one_worker.records
    # the file in another order, with a record of another command and a half-written last line
    other = dict(recs[0], key="conventional/-/bedroom-coordinates-999", id="bedroom-coordinates-999")
    lines = [recs[k] for k in (3, 1, 0, 2)] + [other]
    import json

    text = "".join(json.dumps(r) + "\n" for r in lines)
    (tmp_path / RECORDS_FILE).write_text(text + text.splitlines()[0][:40])
    shutil.copy(one_worker.out / MANIFEST_FILE, tmp_path / MANIFEST_FILE)
    before = (tmp_path / RECORDS_FILE).read_bytes()
    res = rebuild_report(tmp_path)
    assert res.manifest and res.left_out == 1
    assert [r["key"] for r in res.records] == [r["key"] for r in recs]  # the run's job order
    assert (tmp_path / RECORDS_FILE).read_bytes() == before  # only read: the partial line is not cut
    (tmp_path / MANIFEST_FILE).unlink()  # without a manifest: every record, in the job order rebuilt from the ids
    res = rebuild_report(tmp_path, tmp_path / "r2")
    assert not res.manifest and [r["key"] for r in res.records] == [r["key"] for r in recs] + [other["key"]]
    assert len(read_records(tmp_path / RECORDS_FILE, repair=False)) == 5
    share = f"| bedroom | {100 * one_worker.unreachable_share['bedroom']:.1f} |"  # from the saved trials/
    assert "share of all generated point trials" in res.report.markdown.read_text() and share in \
        res.report.markdown.read_text()
    shutil.rmtree(tmp_path / "trials")  # nor those: counted over the records
    assert "share of the point trials run here" in rebuild_report(tmp_path, tmp_path / "r3").report.markdown.read_text()


def test_without_a_manifest_the_job_order_is_rebuilt_from_the_records():
    from llmnav_local.bench.report import job_order
    from llmnav_local.bench.runner import AGENT_ROUND, plan_jobs, resolve_families

    fams = resolve_families("object,alias")
    jobs, _ = plan_jobs(Path(tempfile.mkdtemp()), ["bedroom", "kitchen"], ["conventional", "agent"], ["m1", "m2"],
                        3, AGENT_ROUND + 2, fams, 0)
    recs = [{"key": j.key, "id": j.task.id, "method": j.method, "model": j.model, "scene": j.task.scene,
             "family": j.task.family} for j in jobs]
    shuffled = [recs[i] for i in np.random.default_rng(1).permutation(len(recs))]
    # the first record of each method, model, scene and family in their order (as workers write them)
    firsts = [recs[0], next(r for r in recs if r["scene"] == "kitchen")]
    firsts += [next(r for r in recs if r["method"] == "agent" and r["model"] == m and r["family"] == f)
               for m in ("m1", "m2") for f in ("object", "alias")]
    file = firsts + [r for r in shuffled if r not in firsts]
    assert [r["key"] for r in job_order(file)] == [j.key for j in jobs]


def test_bench_report_errors_are_one_line(tmp_path):
    with pytest.raises(UserError, match="no records file"):
        rebuild_report(tmp_path)
    (tmp_path / MANIFEST_FILE).write_text("{not json")
    (tmp_path / RECORDS_FILE).write_text("")
    with pytest.raises(UserError, match="cannot read the run's manifest"):
        rebuild_report(tmp_path)
    (tmp_path / MANIFEST_FILE).unlink()
    with pytest.raises(UserError, match="no records; nothing to report"):
        rebuild_report(tmp_path)
    r = subprocess.run([*CLI, "bench", "report", "--out", str(tmp_path / "nothing")], capture_output=True,
                       text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("error:")] == [
        f"error: {tmp_path / 'nothing'}: no records file (give the bench's --out folder or its {RECORDS_FILE})"]
    assert not (tmp_path / "nothing").exists()  # no folder made for a report of nothing
