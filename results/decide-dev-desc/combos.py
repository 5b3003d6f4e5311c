"""Sums of the meaning step's terms on the dev rows (python results/decide-dev-desc/combos.py):
objects ranked by the weights given, plus the need share; "none" decided by the rule in use
(interpretation + aside w2) or by the same weights. Two sets: the objects described
(desc: aliases and uses; names: aliases only), then the objects in reverse order (chat_rev;
"both" is the mean of the two orders' PMI)."""
import json, sys
sys.path.insert(0, "scripts")
from decide_analyse import norm
merged = {}
for p in ["results/decide-dev-aside/eval-qwen-chat.jsonl", "results/decide-dev-interp/eval-qwen.jsonl",
          "results/decide-dev-desc/eval-qwen-desc.jsonl", "results/decide-dev-desc/eval-qwen-reversed.jsonl"]:
    for l in open(p):
        r = json.loads(l); old = merged.setdefault(r["key"], r)
        if old is not r: old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning")]
for r in rows:
    r["chat_pmi"] = [a - b for a, b in zip(r["chat"], r["chat_null"])]
    r["both_pmi"] = [(a + b) / 2 for a, b in zip(r["chat_pmi"], r["chat_rev_pmi"])]
TERMS = {"interp": "interp_pmi", "chat": "chat_pmi", "chat_rev": "chat_rev_pmi", "both": "both_pmi",
         "desc": "chat_desc_pmi", "names": "chat_names_pmi"}
def terms(r, w):
    parts = {k: norm(r[key]) for k, key in TERMS.items()}
    return [sum(w.get(k, 0) * parts[k][i] for k in parts) for i in range(len(r["names"]) + 1)]
def run(wrank, wnone, need=1.0):
    tot = 0; by = {}
    for r in rows:
        sn = terms(r, wnone); absent = sn[-1] > max(sn[:-1])
        sr = terms(r, wrank)[:-1]; sr = [v + need * n for v, n in zip(sr, r["need"])]
        best = r["names"][max(range(len(sr)), key=sr.__getitem__)]
        ok = absent if r["target"] == "none" else (not absent and best == r["target"])
        by.setdefault(r["kind"], [0, 0]); by[r["kind"]][0] += ok; by[r["kind"]][1] += 1; tot += ok
    return tot, " ".join(f"{k}:{a}/{b}" for k, (a, b) in by.items())
USE = {"interp": 1, "chat": 2}
print("in use", run(USE, USE))
for wr in [USE, {"interp":1,"chat":2,"desc":1}, {"interp":1,"chat":2,"desc":2}, {"interp":1,"desc":2}, {"chat":1,"desc":1}, {"chat":2,"desc":2,"interp":1}, {"desc":1}, {"chat":1, "desc":1, "names":1}]:
    for need in (1.0, 0.5, 0.0):
        print(wr, need, run(wr, USE, need))
print("# the objects in reverse order")
print("in use", run(USE, USE))
for w in [{"chat_rev": 1}, {"chat": 1}, {"both": 1}, {"interp": 1, "chat_rev": 2}, {"interp": 1, "both": 2}, {"interp": 1, "chat": 1, "chat_rev": 1}, {"interp": 1, "both": 3}]:
    print(w, "rank+none", run(w, w), "| none by in-use", run(w, USE))
