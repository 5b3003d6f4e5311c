"""Some sums of the terms on the dev rows (python results/decide-dev-desc/combos.py): objects
ranked by the weights given, "none" decided by the rule in use (interpretation + aside w2)."""
import json, math, sys, itertools
sys.path.insert(0, "scripts")
from decide_analyse import norm
merged = {}
for p in ["results/decide-dev-aside/eval-qwen-chat.jsonl", "results/decide-dev-interp/eval-qwen.jsonl", "results/decide-dev-desc/eval-qwen-desc.jsonl"]:
    for l in open(p):
        r = json.loads(l); old = merged.setdefault(r["key"], r)
        if old is not r: old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning")]
for r in rows:
    r["chat_pmi"] = [a - b for a, b in zip(r["chat"], r["chat_null"])]
def terms(r, w):
    parts = {"interp": norm(r["interp_pmi"]), "chat": norm(r["chat_pmi"]), "desc": norm(r["chat_desc_pmi"]), "names": norm(r["chat_names_pmi"])}
    return [sum(w.get(k, 0) * parts[k][i] for k in parts) for i in range(len(r["names"]) + 1)]
def run(wrank, wnone, need=1.0, oov_only=False):
    tot = 0; by = {}
    for r in rows:
        if oov_only and r["vocab"] == "in": continue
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
