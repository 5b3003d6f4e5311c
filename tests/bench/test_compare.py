"""The measurement scripts as `bench` subcommands (`compare`, `diff`, `same-targets`, `drive-both`).

`bench compare` reproduces, byte for byte, what `scripts/planner_tables.py` printed for the
committed records (its output saved in tests/data/bench/ before the script was removed), and
`bench compare --clustered` what `scripts/clustered_intervals.py` printed (saved the same way);
`bench diff` says whether two records files hold the same trials, timings aside;
`bench same-targets` reproduces the committed conventional records of the agent's targets.
"""
import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "bench"
CLI = [sys.executable, "-m", "llmnav_local.cli"]


def cli(*args, cwd=ROOT, timeout=120):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=os.environ)


@pytest.mark.parametrize("expected,records", [
    ("planner_tables_paper_robust.md", ["results/bench-conventional/paper/records.jsonl.gz",
                                        "results/bench-conventional/robust/records.jsonl.gz"]),
])
def test_bench_compare_prints_the_planner_tables_byte_for_byte(expected, records):
    r = cli("bench", "compare", *records)
    assert r.returncode == 0 and not r.stderr, r.stderr
    assert r.stdout.encode() == (DATA / expected).read_bytes()


def test_bench_compare_of_one_file_has_no_paired_table():
    r = cli("bench", "compare", "results/bench-conventional/robust/records.jsonl.gz")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert len(lines) == 2 + 3 + 1 + 2 + 3 and "paired" not in r.stdout
    assert lines[2].startswith("| robust | living_room | 600 | 490 | 100.0 (99.2–100.0) | 0.012 |")


def test_bench_compare_of_a_missing_file_is_one_error(tmp_path):
    r = cli("bench", "compare", tmp_path / "none.jsonl")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("error:")] == \
        [f"error: {tmp_path / 'none.jsonl'}: cannot read the records (No such file or directory)"]


def test_bench_same_targets_reproduces_the_committed_conventional_records(tmp_path):
    agent = ROOT / "results" / "bench-agent" / "qwen" / "records.jsonl.gz"
    committed = ROOT / "results" / "bench-agent" / "conventional_same_targets.jsonl"
    three = tmp_path / "agent.jsonl"
    three.write_text("".join(gzip.decompress(agent.read_bytes()).decode().splitlines(keepends=True)[:3]))
    out = tmp_path / "conv.jsonl"
    r = cli("bench", "same-targets", three, "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    got = [json.loads(ln) for ln in out.read_text().splitlines()]
    want = [json.loads(ln) for ln in committed.read_text().splitlines()[:3]]
    for g, w in zip(got, want):
        g.pop("wall_s"), w.pop("wall_s")
    assert len(got) == 3 and got == want
    assert "| qwen2.5-coder-1.5b | **all** | 3 | 100.0 % | 100.0 % | 0.0 |" in r.stdout.splitlines()


PAPER = "results/bench-conventional/paper/records.jsonl.gz"
ROBUST = "results/bench-conventional/robust/records.jsonl.gz"


def test_bench_compare_clustered_prints_the_clustered_intervals_byte_for_byte():
    r = cli("bench", "compare", "--clustered", PAPER, ROBUST)
    assert r.returncode == 0 and not r.stderr, r.stderr
    assert r.stdout.encode() == (DATA / "clustered_paper_robust.md").read_bytes()


def test_bench_compare_clustered_needs_two_files():
    r = cli("bench", "compare", "--clustered", ROBUST)
    assert r.returncode == 1
    assert "error: --clustered compares two records files (paper, then robust), got 1" in r.stderr


def test_bench_diff_of_a_subset_of_the_same_run_is_identical(tmp_path):
    five = tmp_path / "five.jsonl"
    lines = gzip.decompress((ROOT / ROBUST).read_bytes()).decode().splitlines(keepends=True)
    rec = json.loads(lines[0])
    rec["wall_s"] += 1.0  # a timing: never compared
    five.write_text(json.dumps(rec) + "\n" + "".join(lines[1:5]))
    r = cli("bench", "diff", five, ROBUST)
    assert r.returncode == 0, r.stderr
    assert r.stdout == f"5 records compared with {ROBUST}: 5 identical, 0 differ (timings aside)\n"


def test_bench_diff_names_each_differing_field_and_exits_1(tmp_path):
    two = tmp_path / "two.jsonl"
    lines = gzip.decompress((ROOT / ROBUST).read_bytes()).decode().splitlines(keepends=True)
    first, second = json.loads(lines[0]), json.loads(lines[1])
    first["collisions"] += 1
    second["key"] = "conventional/-/nowhere-000"
    two.write_text(json.dumps(first) + "\n" + json.dumps(second) + "\n")
    r = cli("bench", "diff", two, ROBUST)
    assert r.returncode == 1
    want = json.loads(lines[0])
    assert r.stdout.splitlines() == [
        f"{want['key']}: collisions {want['collisions'] + 1} != {want['collisions']}",
        "conventional/-/nowhere-000: not in the reference",
        f"2 records compared with {ROBUST}: 0 identical, 2 differ"]
    loose = cli("bench", "diff", two, ROBUST, "--tol", "5")
    assert loose.returncode == 1 and "collisions" in loose.stdout  # --tol is for floats: counts stay exact


def test_bench_diff_tol_allows_a_float_difference_within_it(tmp_path):
    one = tmp_path / "one.jsonl"
    rec = json.loads(gzip.decompress((ROOT / ROBUST).read_bytes()).decode().splitlines()[0])
    rec["final_dist_m"] += 0.004
    one.write_text(json.dumps(rec) + "\n")
    exact = cli("bench", "diff", one, ROBUST)
    assert exact.returncode == 1 and f"{rec['key']}: final_dist_m " in exact.stdout
    assert cli("bench", "diff", one, ROBUST, "--tol", "0.005").returncode == 0


def test_bench_diff_of_a_missing_file_is_one_error(tmp_path):
    r = cli("bench", "diff", tmp_path / "none.jsonl", ROBUST)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"error: {tmp_path / 'none.jsonl'}: no records file there" in r.stderr


@pytest.mark.parametrize("command,needle", [("compare", "paired"), ("same-targets", "same start"),
                                            ("drive-both", "both planners"), ("diff", "timings aside")])
def test_each_bench_subcommand_has_help(command, needle):
    r = cli("bench", command, "--help")
    assert r.returncode == 0 and needle in " ".join(r.stdout.split())


def test_bench_drive_both_draws_both_trajectories(tmp_path):
    """The kitchen trial of the planner pictures; negative numbers are numbers, not options."""
    png = tmp_path / "kitchen.png"
    r = cli("bench", "drive-both", "kitchen", -3.375, -2.625, -3.109, -2.18, 0.11, "--out", png)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [ln.split()[0] for ln in lines[:2]] == ["paper", "robust"]
    robust = json.loads(lines[1].split(" ", 1)[1].rsplit(" [", 1)[0])
    assert robust["success"] and robust["collisions"] == 0
    assert lines[2] == str(png) and png.stat().st_size > 10_000
