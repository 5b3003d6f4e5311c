"""The measurement scripts as `bench` subcommands (`compare`, `same-targets`, `drive-both`).

`bench compare` reproduces, byte for byte, what `scripts/planner_tables.py` printed for the
committed records (its output saved in tests/data/bench/ before the script was removed);
`bench same-targets` reproduces the committed conventional records of the agent's targets.
"""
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
    agent = ROOT / "results" / "bench-agent-v8" / "qwen" / "records.jsonl"
    committed = ROOT / "results" / "bench-agent-v8" / "conventional_same_targets.jsonl"
    three = tmp_path / "agent.jsonl"
    three.write_text("".join(agent.read_text().splitlines(keepends=True)[:3]))
    out = tmp_path / "conv.jsonl"
    r = cli("bench", "same-targets", three, "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    got = [json.loads(ln) for ln in out.read_text().splitlines()]
    want = [json.loads(ln) for ln in committed.read_text().splitlines()[:3]]
    for g, w in zip(got, want):
        g.pop("wall_s"), w.pop("wall_s")
    assert len(got) == 3 and got == want
    assert "| qwen2.5-coder-1.5b | **all** | 3 | 100.0 % | 100.0 % | 0.0 |" in r.stdout.splitlines()


@pytest.mark.parametrize("command,needle", [("compare", "paired"), ("same-targets", "same start"),
                                            ("drive-both", "both planners")])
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
