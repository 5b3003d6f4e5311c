"""`bench decide`: the judging rules (pure logic), and one real run on the embedded model."""
import json
import subprocess
import sys

import pytest

from llmnav_local.agent.lexicon import load_lexicon
from llmnav_local.bench.decide import (DecisionCase, asking_summary, in_vocab_cases, judge, oov_cases,
                                       simulated_user, summary)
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
    assert judge(case("between: sink | stove", "between"), "point between the stove and the sink", False, k)
    assert not judge(case("between: sink | stove", "between"), "point between the fridge and the sink", False, k)
    seq = case("seq: fridge | sink", "sequence")
    assert judge(seq, "refrigerator", False, k, ["sink"]) and not judge(seq, "fridge", False, k, [])
    assert not judge(seq, "sink", False, k, ["fridge"])  # the order counts


def row(target, stated="sofa", absent=False, offered=None, right=None, chosen=None, plan=None):
    r = dict(target=target, stated=stated, absent=absent, offered=offered, plan=plan,
             right=(target == stated) if right is None else right, trace={"set": chosen} if chosen else None)
    return r | simulated_user(r)


def test_the_simulated_person_answers_from_the_truth():
    asked_right = row("armchair", offered=["sofa", "armchair"], chosen=["sofa", "armchair"])
    assert asked_right["asked"] and asked_right["success"] and not asked_right["silent_wrong"]
    assert asked_right["covered"] and asked_right["set_size"] == 2
    not_offered = row("tv stand", offered=["sofa", "armchair"], chosen=["sofa", "armchair"])
    assert not_offered["asked"] and not not_offered["success"] and not not_offered["covered"]  # "neither"
    absent_asked = row("none", offered=["sofa", "armchair"])
    assert absent_asked["success"]  # "neither": nothing is driven to, as it should be
    silent = row("armchair", chosen=["sofa"])
    assert not silent["asked"] and silent["silent_wrong"] and not silent["success"] and silent["covered"] is False
    refused = row("sofa", stated=None, absent=True, right=False, chosen=["none"])
    assert refused["wrong_refusal"] and not refused["silent_wrong"]
    drove_absent = row("none", stated="sofa", right=False)
    assert drove_absent["silent_wrong"]
    seq = row("seq: sofa | tv stand", offered=["sofa", "armchair"], plan=["tv stand"], right=False)
    assert seq["success"]
    rows = [dict(r, model="m", split="dev", vocab="out", kind="two", seconds=1.0)
            for r in (asked_right, not_offered, silent)]
    text = asking_summary(rows)
    assert "| m | dev | out of | two | 3 | 1/3 = 0.33" in text and "| 0.67 | 0.33 |" in text


def test_in_vocabulary_splits_are_the_benchmarks_own_tasks_and_do_not_overlap(tmp_path):
    dev = in_vocab_cases("dev", ["kitchen"], ("object", "implicit"), trials_dir=tmp_path)
    test = in_vocab_cases("test", ["kitchen"], ("object", "implicit"), trials_dir=tmp_path)
    assert len(dev) == len(test) == 20
    assert [c.key for c in dev] != [c.key for c in test]
    assert all(c.vocab == "in" for c in dev + test)
    assert {c.kind for c in oov_cases("dev")} == {"paraphrase", "synonym", "absent", "negation", "typo"}
    cal = oov_cases("calibration")
    assert {c.vocab for c in cal if c.kind in ("object", "alias", "use")} == {"in"}
    assert {c.vocab for c in cal if c.kind not in ("object", "alias", "use")} == {"out"}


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
    """The embedded model, the kitchen's dev cases, the real pipeline: a named object is decided
    by name (no trace); every other row holds its trace (each grounder's proposals, each term's
    scores, probabilities summing to 1, the set), and the asking table is written."""
    out = tmp_path / "d"
    cmd = [sys.executable, "-m", "llmnav_local.cli", "bench", "decide", "--model", "smollm2-135m", "--scene", "kitchen",
           "--vocab", "in,out", "--families", "implicit,object", "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in (out / "decisions.jsonl").read_text().splitlines()]
    assert all(r["model"] == "smollm2-135m" for r in rows)
    inside = [r for r in rows if r["vocab"] == "in"]
    assert len(inside) == 20 and len(rows) > 20
    kitchen = load_scene("kitchen")
    named = [r for r in rows if r["kind"] == "object"]
    assert named and all(r.get("trace") is None for r in named) and all(r["right"] for r in named)
    traced = [r for r in rows if r.get("trace")]
    assert traced and all(set(r["trace"]["terms"]) and len(r["trace"]["candidates"]) == len(kitchen.objects) + 1
                          and abs(sum(r["trace"]["probs"]) - 1.0) < 1e-2 and r["trace"]["set"] for r in traced)
    # a need said in the scene's words is the use grounder's evidence, with the model's scores beside it
    used = [r for r in traced if r["trace"]["grounders"]["use"]]
    assert used and all(r["kind"] == "implicit" for r in used)
    assert all((r["offered"] is not None) == (len([c for c in r["trace"]["set"]]) > 1) for r in traced)
    text = (out / "summary.md").read_text()
    assert "| smollm2-135m | dev | in | implicit | 10 |" in text and "success (≤ 1 question)" in text
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)  # resumes: nothing left to decide
    assert again.returncode == 0 and len((out / "decisions.jsonl").read_text().splitlines()) == len(rows)
