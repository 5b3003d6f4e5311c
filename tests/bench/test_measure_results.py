"""The committed measurements are rebuilt from their rows: the scaling tables from each run's
rows (`bench scaling` writes both), and each memory record's growth from its samples (`bench
memory` computes it). Seconds are not re-measured here: tests never time things."""
import json
from pathlib import Path

import pytest

from llmnav_local.bench.memory import growth
from llmnav_local.bench.scaling import table

RESULTS = Path(__file__).resolve().parents[2] / "results"


@pytest.mark.parametrize("model", ["qwen2.5-coder-1.5b", "smollm2-135m"])
def test_the_scaling_table_is_rebuilt_from_its_rows(model):
    rows = [json.loads(line) for line in (RESULTS / "scaling" / f"scaling_{model}.jsonl").read_text().splitlines()]
    assert sorted({r["objects"] for r in rows}) == [10, 30, 60, 120, 250]
    assert table(rows, model) + "\n" == (RESULTS / "scaling" / f"scaling_{model}.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("path", sorted((RESULTS / "memory").glob("*.json")), ids=lambda p: p.stem)
def test_a_memory_record_s_growth_is_its_samples(path):
    rec = json.loads(path.read_text())
    assert len(rec["samples"]) == rec.get("instructions", 30) + 1  # the state after loading, then each instruction
    assert growth(rec["samples"]) == rec["growth"]
