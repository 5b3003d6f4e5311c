"""The summed-scale margin between the two best objects on dev, right against wrong decisions, for
MeaningRule.unsure_margin. python results/decide-dev-examples/margins.py results/decide-dev-aside/eval-qwen-chat.jsonl results/decide-dev-interp/eval-qwen.jsonl"""
import json, sys
sys.path.insert(0, "scripts")
import decide_analyse as A
merged = {}
for path in sys.argv[1:]:
    for line in open(path):
        r = json.loads(line); old = merged.setdefault(r["key"], r)
        if old is not r: old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning")]
f = A.plus(A.norm_of(A.interp_pmi), A.norm_of(A.chat_pmi), w=[1.0, 2.0]); rule = A.with_need(f)
right, wrong2, wrongfar = [], [], []
for r in rows:
    absent, obj = A.decide(rule, f, r)
    if absent or r["target"] == "none": continue
    s = rule(r)[:-1]; order = sorted(range(len(s)), key=lambda i: -s[i])
    m = s[order[0]] - s[order[1]]
    top2 = [r["names"][i] for i in order[:2]]
    (right if obj == r["target"] else wrong2 if r["target"] in top2 else wrongfar).append(round(m, 2))
print("right", sorted(right)); print("wrong, truth 2nd", sorted(wrong2)); print("wrong, truth further", sorted(wrongfar))
for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0):
    print(t, "asked on right", sum(m < t for m in right), "/", len(right), "; caught", sum(m < t for m in wrong2), "/", len(wrong2), "; asked on far-wrong", sum(m < t for m in wrongfar), "/", len(wrongfar))
