"""The disk: a full one (a small tmpfs, filled while the bench runs) and a read-only one. One
`error:` line naming the path and the cause, exit 1, whole records only, and a rerun that resumes
to a lone run's records. Never "a bug in llmnav-local"."""
import os
import signal
import sys
import textwrap

import pytest

from faultkit import (BENCH, BUG, TRIALS, cli, fill, lines_of, lone, mounted_tmpfs, one_line, records,  # noqa: F401
                      start, tree, wait_for_records)


def test_a_full_disk_during_bench_keeps_whole_records_and_the_rerun_resumes(tmp_path, lone):
    with mounted_tmpfs(tmp_path / "disk", size="512k") as disk:
        out = disk / "b"
        path = out / "records.jsonl"
        run = start(*BENCH, "--out", out)
        wait_for_records(run, path, 1)
        os.kill(run.pid, signal.SIGSTOP)
        filler = fill(disk)  # the disk is full from here on
        os.kill(run.pid, signal.SIGCONT)
        _, err = run.communicate(timeout=120)
        assert run.returncode == 1
        line = one_line(err, "error:")
        n = lines_of(path)
        assert 1 <= n < TRIALS
        assert line == (f"error: cannot write {path}: the disk holding {out} is full; records up to trial {n} of "
                        f"{TRIALS} are complete in {path}; free some space and rerun the same command to resume")
        assert records(path) == lone[:n]  # whole lines only, the first n trials
        filler.unlink()
        again = cli(*BENCH, "--out", out)
        assert again.returncode == 0, again.stderr
        assert f"{TRIALS} trials ({TRIALS - n} run now, {n} resumed)" in again.stdout
        assert records(path) == lone  # as if never interrupted


def fake_model_cli(*outputs: str) -> list[str]:
    """The CLI with llama.cpp replaced by a model that answers with `outputs`, in order."""
    return [sys.executable, "-c", textwrap.dedent(f"""
        import sys
        from llmnav_local.llm import load
        from llmnav_local.llm.fakes import QueuedModel
        load.load_model = lambda spec, **kw: QueuedModel().enqueue(*{list(outputs)!r})
        from llmnav_local.cli.app import main
        sys.argv[0] = "llmnav-local"
        main()
    """)]


@pytest.mark.parametrize("call, written", [("<get_husky_position>\n</get_husky_position>", "transcript"),
                                           ("<create_grid_map>\n</create_grid_map>", "map")])
def test_a_full_disk_under_run_says_so_and_keeps_no_half_file(tmp_path, call, written):
    with mounted_tmpfs(tmp_path / "disk", size="256k") as disk:
        out = disk / "o"
        (out / "maps").mkdir(parents=True)
        filler = fill(disk)
        r = cli("run", "go to the bed", "--scene", "bedroom", "--reasoning", "off", "--max-steps", "1", "--out", out,
                base=fake_model_cli(call))
        assert r.returncode == 1, r.stdout + r.stderr
        line = one_line(r.stdout + r.stderr, "error:")
        if written == "transcript":
            assert line.startswith(f"error: cannot write {out}/transcript_bedroom_go_to_the_bed_")
            assert line.endswith(f".jsonl: the disk holding {out} is full; the run itself ended (step_limit, "
                                 "arrived: False); its transcript was not kept"), line
        else:
            assert line.startswith(f"error: cannot write {out}/maps/bedroom_"), line
            assert line.endswith(" is full; the run stopped there; no transcript was written"), line
        assert not list(out.glob("transcript_*"))  # no half transcript
        filler.unlink()


def test_a_read_only_out_is_refused_before_any_work(tmp_path):
    with mounted_tmpfs(tmp_path / "ro", read_only=True) as ro:
        r = cli(*BENCH, "--out", ro)
        assert r.returncode == 1
        assert one_line(r.stderr, "error:") == f"error: --out {ro}: the folder is not writable (a read-only file system)"
        r = cli(*BENCH, "--out", ro / "b")
        assert r.returncode == 1
        assert one_line(r.stderr, "error:") == f"error: --out {ro / 'b'}: cannot make the folder ({ro} is on a read-only file system)"
        assert list(ro.iterdir()) == []
