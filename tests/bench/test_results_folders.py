"""Every committed results folder with a records file is a current result: `bench report` rebuilds its
report from the records alone, and the rebuilt report is the committed one.

Each folder takes about 3-5 s on 2 cores (1,800 records at most, no simulation, no model). The
SmolLM2 agent folder is compared file by file, pictures included; the others
on their stable tables (table1.csv, families.csv, table2.csv where there is one, summary.md). The
reports have no timing of the report itself: their s/trial columns are the records' own wall_s.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results"
CLI = [sys.executable, "-m", "llmnav_local.cli"]
STABLE = ("table1.csv", "table2.csv", "families.csv", "summary.md")


def _folders() -> list[Path]:
    """The folders under results/ that hold a records file (a bench --out folder; kept gzipped or not)."""
    return sorted({p.parent for pattern in ("records.jsonl", "records.jsonl.gz") for p in RESULTS.rglob(pattern)})


def test_the_committed_results_folders_are_the_ones_the_docs_cite():
    names = [str(p.relative_to(RESULTS)) for p in _folders()]
    assert names == ["bench-agent/qwen", "bench-agent/smollm2", "bench-agent-homes", "bench-conventional/paper",
                     "bench-conventional/robust"]


@pytest.mark.parametrize("folder", _folders(), ids=lambda p: str(p.relative_to(RESULTS)))
def test_bench_report_regenerates_the_committed_report(folder, tmp_path):
    out = tmp_path / "report"
    r = subprocess.run([*CLI, "bench", "report", "--out", str(folder), "--report", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=180, env=os.environ)
    assert r.returncode == 0 and not r.stderr, r.stderr
    committed = folder / "report"
    assert committed.is_dir()
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in committed.iterdir())
    names = [p.name for p in out.iterdir()] if folder.name == "smollm2" else [n for n in STABLE if (out / n).exists()]
    for name in names:
        assert (out / name).read_bytes() == (committed / name).read_bytes(), f"{folder.name}/report/{name} differs"
