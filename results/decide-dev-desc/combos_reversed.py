"""Sums with the aside question asked with the objects in reverse order (python
results/decide-dev-desc/combos_reversed.py): "both" is the mean of the two orders PMI."""
import json, sys
sys.path.insert(0, "scripts")
from decide_analyse import norm
merged = {}
for p in ["results/decide-dev-aside/eval-qwen-chat.jsonl", "results/decide-dev-interp/eval-qwen.jsonl", "results/decide-dev-desc/eval-qwen-desc.jsonl", "results/decide-dev-desc/eval-qwen-reversed.jsonl"]:
    for l in open(p):
        r = json.loads(l); old = merged.setdefault(r["key"], r)
        if old is not r: old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning")]
for r in rows:
    r["chat_pmi"] = [a - b for a, b in zip(r["chat"], r["chat_null"])]
    r["both_pmi"] = [(a + b) / 2 for a, b in zip(r["chat_pmi"], r["chat_rev_pmi"])]
def terms(r, w):
    parts = {k: norm(r[k + "_pmi"]) for k in ("interp", "chat", "chat_rev", "both", "chat_desc")}
    return [sum(w.get(k, 0) * parts[k][i] for k in parts) for i in range(len(r["names"]) + 1)]
def run(wrank, wnone, need=1.0, skip_use=False):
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
for w in [{"chat_rev": 1}, {"chat": 1}, {"both": 1}, {"interp": 1, "chat_rev": 2}, {"interp": 1, "both": 2}, {"interp": 1, "chat": 1, "chat_rev": 1}, {"interp": 1, "both": 3}]:
    print(w, "rank+none", run(w, w), "| none by in-use", run(w, USE))
