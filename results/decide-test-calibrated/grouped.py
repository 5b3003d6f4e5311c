"""Grouped tables of the test split's rows, kinds only, never texts: python results/decide-test-calibrated/grouped.py results/decide-test-calibrated/decisions.jsonl"""
import json, sys

from llmnav_local.bench.decide import simulated_user
rows = [json.loads(l) for l in open(sys.argv[1])]
GROUPS = [("in-vocabulary (object, alias, use)", lambda r: r["vocab"] == "in"),
          ("paraphrased need", lambda r: r["kind"] == "paraphrase"),
          ("synonym, typo", lambda r: r["kind"] in ("synonym", "typo")),
          ("fits two objects", lambda r: r["kind"] == "two"),
          ("negation", lambda r: r["kind"] == "negation"),
          ("absent (unrelated, related)", lambda r: r["kind"] in ("absent", "absent_related")),
          ("structure in other words (sequence, between, correction)", lambda r: r["kind"] in ("sequence", "between", "correction")),
          ("**all out-of-vocabulary**", lambda r: r["vocab"] == "out")]
models = sorted({r["model"] for r in rows}, key=lambda m: m.startswith("smol"))
print("| instructions | n | " + " | ".join(f"{m}: success ≤ 1 question, help rate, silent wrong" for m in models) + " |")
print("|---|---|" + "---|" * len(models))
for name, f in GROUPS:
    cells = []
    n = 0
    for m in models:
        g = [r if "success" in r else r | simulated_user(r) for r in rows if r["model"] == m and f(r)]
        n = len(g)
        if not g:
            cells.append("")
            continue
        cells.append(f"{sum(r['success'] for r in g)}/{n} = {sum(r['success'] for r in g)/n:.2f}, "
                     f"{sum(r['asked'] for r in g)/n:.2f}, {sum(r['silent_wrong'] for r in g)/n:.2f}")
    print(f"| {name} | {n} | " + " | ".join(cells) + " |")
for m in models:
    g = [r for r in rows if r["model"] == m]
    present = [r for r in g if r["target"] != "none"]
    absent = [r for r in g if r["target"] == "none"]
    wr = sum(r["wrong_refusal"] for r in present)
    refused_or_offered = sum(bool(r["absent"]) or ("none" in (r.get("offered") or [])) for r in absent)
    cov = [r["covered"] for r in g if r.get("covered") is not None]
    oov_secs = sorted(r["seconds"] for r in g if r["vocab"] == "out" and r.get("trace"))
    toks = sorted(r.get("tokens", 0) for r in g if r["vocab"] == "out" and r.get("trace"))
    print(f"\n{m}: wrong refusals {wr}/{len(present)}; absent refused or 'none' offered {refused_or_offered}/{len(absent)}; "
          f"empirical coverage {sum(cov)}/{len(cov)} = {sum(cov)/max(len(cov),1):.3f}; "
          f"OOV decisions through the pipeline {len(oov_secs)}: median {oov_secs[len(oov_secs)//2]:.2f} s, "
          f"median tokens evaluated {toks[len(toks)//2]}")
