"""Several processes at once: one writer per bench --out and per `models pull` target; a writer
killed with SIGKILL (its lock taken over and said, its torn last record cut and run again)."""
import os
import signal
from pathlib import Path

from faultkit import BENCH, TRIALS, cli, lines_of, lone, one_line, records, start, tree, wait_for_records  # noqa: F401 - lone: a fixture

from llmnav_local.fileio import FolderLock


def test_a_second_bench_into_the_same_out_refuses_and_touches_nothing(tmp_path, lone):
    out = tmp_path / "b"
    first = start(*BENCH, "--out", out)
    try:
        wait_for_records(first, out / "records.jsonl", 1)
        os.kill(first.pid, signal.SIGSTOP)  # holds the lock, writes nothing while the second one tries
        before = tree(out)
        second = cli(*BENCH, "--out", out)
        after = tree(out)
    finally:
        os.kill(first.pid, signal.SIGCONT)
    line = one_line(second.stderr, "error:")
    assert second.returncode == 1
    assert line.startswith(f"error: {out} is being written by another bench (pid {first.pid}, started 20")
    assert line.endswith("; wait for it or choose another --out")
    assert after == before  # touched nothing
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    got = records(out / "records.jsonl")
    assert got == lone  # the first run's records are a lone run's: all of them, once each, in order
    assert len({r["key"] for r in got}) == TRIALS
    assert not (out / ".bench.lock").exists()  # released on exit


def test_a_bench_killed_mid_write_is_taken_over_and_its_torn_record_run_again(tmp_path, lone):
    out = tmp_path / "b"
    path = out / "records.jsonl"
    first = start(*BENCH, "--out", out)
    wait_for_records(first, path, 2)
    first.kill()  # SIGKILL: no cleanup at all
    first.communicate(timeout=30)
    n = lines_of(path)
    with path.open("ab") as f:  # what a kill in the middle of a record's write leaves
        f.write(b'{"key": "conventional/-/bedroom-coordinates-00')
    assert (out / ".bench.lock").exists()  # left behind by the dead process, with its pid
    r = cli(*BENCH, "--out", out)
    assert r.returncode == 0, r.stderr
    took = one_line(r.stderr, f"warning: {out}: took over the lock")
    assert f"of a bench that ended without releasing it (pid {first.pid}, started 20" in took
    cut = one_line(r.stderr, f"warning: {path}: its last line was cut short")
    assert "removed it, so that trial runs again" in cut
    assert f"{TRIALS} trials ({TRIALS - n} run now, {n} resumed)" in r.stdout
    assert records(path) == lone
    assert not (out / ".bench.lock").exists()


def test_a_second_pull_of_the_same_file_refuses_and_touches_nothing(tmp_path):
    models = tmp_path / "m.toml"
    models.write_text('[models.fake]\nfile = "fake-model.gguf"\nsha256 = "' + "0" * 64 + '"\n'
                      'parts = ["llmnav-fake-part1"]\n')
    dest = tmp_path / "models"
    dest.mkdir()
    target = dest / "fake-model.gguf"
    with FolderLock(dest, what="models pull", name=".fake-model.gguf.lock", subject=str(target)):
        before = tree(dest)
        r = cli("models", "pull", "fake", "--dir", dest, "--no-index", "--find-links", tmp_path,
                env={"LLMNAV_MODELS": str(models)})
        assert tree(dest) == before
    assert r.returncode == 1
    line = one_line(r.stderr, "error:")
    assert line == (f"error: {target} is being written by another models pull (pid {os.getpid()}, started "
                    f"{line.split('started ')[1].split(')')[0]}); wait for it, then run the same command again "
                    "(it finds the file and stops)")
    assert "fetching" not in r.stderr  # refused before pip ran
    assert list(dest.iterdir()) == []  # the holder's lock file went with it


def test_a_worker_killed_from_outside_is_said_as_such_and_the_records_are_kept(tmp_path, lone):
    out = tmp_path / "b"
    path = out / "records.jsonl"
    run = start(*BENCH, "--workers", "2", "--out", out)
    wait_for_records(run, path, 1)
    kids = [int(p) for p in (Path(f"/proc/{run.pid}/task/{run.pid}/children").read_text().split())]
    workers = [k for k in kids if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert workers, kids
    os.kill(workers[0], signal.SIGKILL)  # what the out-of-memory killer does
    _, err = run.communicate(timeout=120)
    n = lines_of(path)
    if run.returncode == 0:  # the worker had finished its share already: nothing to say
        assert n == TRIALS
        return
    assert run.returncode == 1
    line = one_line(err, "error:")
    assert line.startswith(f"error: a bench worker (pid {workers[0]}) was killed from outside (SIGKILL: the "
                           "out-of-memory killer, or someone); ")
    assert line.endswith(f" of {TRIALS} trials are complete in {path}; rerun the same command to resume") \
        or line.endswith(f"of {TRIALS} are complete in {path}; rerun the same command to resume"), line
    recs = records(path)  # whole lines only
    assert len({r["key"] for r in recs}) == n
    again = cli(*BENCH, "--out", out)
    assert again.returncode == 0, again.stderr
    assert sorted(records(path), key=lambda r: r["key"]) == sorted(lone, key=lambda r: r["key"])
