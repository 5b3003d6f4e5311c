"""The goal decision's committed records are today's: their summaries are rebuilt from the decision
rows alone, and the shipped calibrations are refitted from the calibration rows (no model: the
rows hold every term's scores).

About 4 s per fit on 2 cores (15 subsets of the terms, 320 rows of one model)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from llmnav_local.bench.decide import asking_summary, summary

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results"
CLI = [sys.executable, "-m", "llmnav_local.cli"]
FITS = {"qwen2.5-coder-1.5b": "qwen2.5-coder-1.5b-instruct-q4_k_m", "smollm2-135m": "SmolLM2-135M-Instruct.Q4_1"}


def _rows(folder: str) -> list[dict]:
    return [json.loads(line) for line in (RESULTS / folder / "decisions.jsonl").read_text().splitlines() if line]


@pytest.mark.parametrize("folder", ["decide-calibration", "decide-test-calibrated", "decide-homes"])
def test_the_committed_summary_is_rebuilt_from_the_rows(folder):
    rows = _rows(folder)
    assert {r["model"] for r in rows} == set(FITS)
    rebuilt = summary(rows) + "\n\n" + asking_summary(rows) + "\n"
    assert rebuilt == (RESULTS / folder / "summary.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("model", sorted(FITS))
def test_the_shipped_calibration_is_refitted_from_the_calibration_rows(model, tmp_path):
    written = tmp_path / "fit.json"
    r = subprocess.run([*CLI, "bench", "calibrate", str(RESULTS / "decide-calibration" / "decisions.jsonl"),
                        "--model", model, "--search-terms", "--levels", "0.7,0.8,0.85,0.9,0.95", "--write",
                        str(written)], capture_output=True, text=True, cwd=ROOT, timeout=300, env=os.environ)
    assert r.returncode == 0, r.stderr
    shipped = ROOT / "calibration" / f"{FITS[model]}.json"
    committed = (RESULTS / "decide-calibration" / f"fit-{model}.md").read_text(encoding="utf-8")
    # the last line names where the fit was written: the shipped file when it was made
    assert r.stdout.replace(f"calibration: {written}", f"calibration: {shipped.relative_to(ROOT)}") == committed
    assert json.loads(written.read_text()) == json.loads(shipped.read_text())
