"""The use rule (GoalChooser._by_use) replayed on recorded first-goal decisions (python
results/use-rule/replay.py ROWS.jsonl ...): the rule is text matching only, and where it does not
fire the chooser runs exactly as before, so a row's new decision is the rule's object where it
fires and the recorded decision elsewhere. Prints, per file and kind, right before -> after, and
every row where the rule fired with the recorded decision and the truth."""
import json, math, sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from conftest import fake_session  # a session at the scene's robot start, as bench decide's agent
from llmnav_local.agent.goals import GoalChooser


def main(*paths):
    choosers = {}
    for path in paths:
        before, after, n = defaultdict(int), defaultdict(int), defaultdict(int)
        fr_before = fr_after = 0
        for line in open(path):
            r = json.loads(line)
            if "kind" not in r:
                continue
            k = (r.get("vocab", "out" if r["kind"] in ("paraphrase", "synonym", "typo", "negation", "absent") else "in"), r["kind"])
            ch = choosers.setdefault(r["scene"], GoalChooser(object(), fake_session(r["scene"]), guard=True))
            d = None
            if ch._names_nothing(r["text"]):
                d = ch._by_use(r["text"], ch._candidates([], r["text"]), 0.0)
            truth = r["target"]
            right_after = r["right"] if d is None else (truth != "none" and ch.session.scene.find(d.stated).name == truth)
            absent_after = r["absent"] if d is None else False
            if d is not None:
                print(f"  fired {k[1]:10s} {r['text'][:60]!r} -> {ch.session.scene.find(d.stated).name} by {d.use!r}"
                      f" (recorded {r.get('object') or ('none' if r['absent'] else None)}, truth {truth})")
            n[k] += 1; before[k] += r["right"]; after[k] += right_after
            if truth != "none":
                fr_before += r["absent"]; fr_after += absent_after
        print(path)
        for k in sorted(n):
            print(f"  {k[0]:3s} {k[1]:11s} {before[k]}/{n[k]} -> {after[k]}/{n[k]}")
        print(f"  false refusals {fr_before} -> {fr_after}")


if __name__ == "__main__":
    main(*sys.argv[1:])
