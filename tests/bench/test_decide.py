"""`bench decide`: the judging rules (pure logic), and one real run on the embedded model."""
import json
import subprocess
import sys

import pytest

from llmnav_local.agent.lexicon import load_lexicon
from llmnav_local.bench.decide import DecisionCase, in_vocab_cases, judge, oov_cases, summary
from llmnav_local.robotics.scene import load_scene


def case(target, kind="synonym", vocab="out"):
    return DecisionCase("dev", "kitchen", vocab, kind, "words", target)


def test_judge_objects_refusals_and_points():
    k = load_scene("kitchen")
    assert judge(case("fridge"), "refrigerator", False, k)  # an alias states the object
    assert not judge(case("fridge"), "sink", False, k)
    assert not judge(case("fridge"), None, True, k)  # a refusal of a present object is wrong
    assert judge(case("none", "absent"), None, True, k)
    assert not judge(case("none", "absent"), "fridge", False, k)  # driving somewhere is wrong
    assert judge(case("point 1.2, -0.5", "coordinates", "in"), "point 1.2, -0.5", False, k)
    assert not judge(case("point 1.2, -0.5", "coordinates", "in"), "point 1.5, -0.5", False, k)
    sink, stove = k.object("sink"), k.object("stove")
    mid = ((sink.centre[0] + stove.centre[0]) / 2, (sink.centre[1] + stove.centre[1]) / 2)
    spatial = case(f"point {mid[0]:g}, {mid[1]:g}", "spatial", "in")
    assert judge(spatial, "point between the stove and the sink", False, k)
    assert not judge(spatial, "point between the stove and the fridge", False, k)


def test_in_vocabulary_splits_are_the_benchmarks_own_tasks_and_do_not_overlap(tmp_path):
    dev = in_vocab_cases("dev", ["kitchen"], ("object", "implicit"), trials_dir=tmp_path)
    test = in_vocab_cases("test", ["kitchen"], ("object", "implicit"), trials_dir=tmp_path)
    assert len(dev) == len(test) == 20
    assert [c.key for c in dev] != [c.key for c in test]
    assert all(c.vocab == "in" for c in dev + test)
    assert {c.kind for c in oov_cases("dev")} == {"paraphrase", "synonym", "absent", "negation", "typo"}


def test_summary_counts_false_refusals_on_present_objects():
    rows = [dict(model="m", split="dev", vocab="in", kind="implicit", target="sink", right=False, absent=True,
                 unsure=None, seconds=1.0),
            dict(model="m", split="dev", vocab="in", kind="implicit", target="stove", right=True, absent=False,
                 unsure=["stove", "sink"], seconds=2.0)]
    text = summary(rows)
    assert "| m | dev | in | implicit | 2 | 1/2 = 0.50" in text
    assert "false refusals 1/2" in text


@pytest.mark.slow
def test_a_real_decide_run_on_the_embedded_model(tmp_path):
    """The embedded model, the kitchen's dev cases, the real chooser: a need said in the scene's
    words is grounded by its use, a synonym the lexicon knows by its kind (no candidates scored),
    the others are rows with every candidate's score."""
    out = tmp_path / "d"
    cmd = [sys.executable, "-m", "llmnav_local.cli", "bench", "decide", "--model", "smollm2-135m", "--scene", "kitchen",
           "--vocab", "in,out", "--families", "implicit", "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in (out / "decisions.jsonl").read_text().splitlines()]
    assert all(r["model"] == "smollm2-135m" for r in rows)
    inside = [r for r in rows if r["vocab"] == "in"]
    assert len(inside) == 10 and len(rows) > 10
    kitchen = load_scene("kitchen")
    by_use = [r for r in rows if r.get("use")]
    assert by_use and all(r["vocab"] == "in" and r["candidates"] is None and r["use"] in kitchen.find(r["object"]).uses
                          for r in by_use)
    # a synonym the lexicon knows ("The spigot, please.": a tap, one of the sink's words) is grounded by kind
    by_kind = [r for r in rows if r.get("kind_of")]
    if load_lexicon() is not None:
        assert by_kind and all(r["vocab"] == "out" and r["candidates"] is None and r["kind_of"]["phrase"] in r["text"].lower()
                               and r["right"] for r in by_kind)
    ranked = [r for r in rows if r["candidates"]]
    assert ranked and all(len(r["candidates"]) == len(kitchen.objects) + 1 for r in ranked)
    assert len(by_use) + len(by_kind) + len(ranked) == len(rows)  # every row is one of them
    assert "| smollm2-135m | dev | in | implicit | 10 |" in (out / "summary.md").read_text()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)  # resumes: nothing left to decide
    assert again.returncode == 0 and len((out / "decisions.jsonl").read_text().splitlines()) == len(rows)
