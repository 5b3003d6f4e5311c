"""Sums of the meaning step's terms on the dev rows with the lexicon's definitions in the aside
question (python results/lexicon-dev/gloss_combos.py GLOSS_ROWS.jsonl): as
results/decide-dev-desc/combos.py, the recorded terms of the aside round plus chat_gloss_pmi and
chat_gloss_art_pmi from gloss_aside.py. Objects ranked by the weights given, plus the need
share; "none" by the same weights or by the rule in use (interpretation + aside w2)."""
import json, sys
from pathlib import Path
sys.path.insert(0, "scripts")
sys.path.insert(0, "tests")
from conftest import fake_session
from decide_analyse import norm
from llmnav_local.agent.goals import GoalChooser
merged = {}
for p in ["results/decide-dev-aside/eval-qwen-chat.jsonl", "results/decide-dev-interp/eval-qwen.jsonl", sys.argv[1]]:
    for l in open(p):
        r = json.loads(l); old = merged.setdefault(r["key"], r)
        if old is not r: old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning") and "chat_gloss_pmi" in r.get("rules", {})]
CH = {}
for r in rows:
    r["chat_pmi"] = [a - b for a, b in zip(r["chat"], r["chat_null"])]
    ch = CH.setdefault(r["scene"], GoalChooser(object(), fake_session(r["scene"]), guard=True))
    words = ch._candidates([], r["text"])
    d = ch._by_use(r["text"], words, 0.0) or ch._by_kind(r["text"], words, 0.0)
    r["fixed"] = ch.session.scene.find(d.stated).name if d else None  # decided before the meaning step
TERMS = {"interp": "interp_pmi", "chat": "chat_pmi", "gloss": "chat_gloss_pmi", "gloss_art": "chat_gloss_art_pmi"}
def terms(r, w):
    parts = {k: norm(r[key]) for k, key in TERMS.items()}
    return [sum(w.get(k, 0) * parts[k][i] for k in parts) for i in range(len(r["names"]) + 1)]
def run(wrank, wnone, need=1.0):
    tot = 0; by = {}; fr = 0
    for r in rows:
        sn = terms(r, wnone); absent = sn[-1] > max(sn[:-1])
        sr = terms(r, wrank)[:-1]; sr = [v + need * n for v, n in zip(sr, r["need"])]
        best = r["names"][max(range(len(sr)), key=sr.__getitem__)]
        if r["fixed"]:
            absent, best = False, r["fixed"]
        ok = absent if r["target"] == "none" else (not absent and best == r["target"])
        fr += absent and r["target"] != "none"
        by.setdefault(r["kind"], [0, 0]); by[r["kind"]][0] += ok; by[r["kind"]][1] += 1; tot += ok
    return f"{tot}/{len(rows)} false refusals {fr} " + " ".join(f"{k}:{a}/{b}" for k, (a, b) in sorted(by.items()))
USE = {"interp": 1, "chat": 2}
print("in use", run(USE, USE))
for g in ("gloss", "gloss_art"):
    for w in [{"interp": 1, g: 2}, {g: 1}, {"interp": 1, "chat": 1, g: 1}, {"interp": 1, "chat": 2, g: 1}, {"interp": 1, "chat": 2, g: 2}]:
        print(w, "rank+none", run(w, w), "| none by in-use", run(w, USE))
