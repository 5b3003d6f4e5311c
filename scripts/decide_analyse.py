"""Scoring rules for the meaning step, compared offline on the raw scores of decide_eval.py.

    python scripts/decide_analyse.py runs/decide/dev.jsonl [--bias B ...]
"""
from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict


def lse(xs):
    m = max(xs)
    return m + math.log(sum(math.exp(x - m) for x in xs))


def per_object(row, lead, how):
    words = row["words"]
    s = row["scores"][lead]
    n = row["scores"][lead + "_null"]
    k = row["ntok_" + lead]
    vals = defaultdict(list)
    for i, (obj, _) in enumerate(words):
        if how == "sum":
            v = s[i]
        elif how == "mean":
            v = s[i] / k[i]
        elif how == "pmi":
            v = s[i] - n[i]
        elif how == "pmi_half":
            v = s[i] - 0.5 * n[i]
        vals[obj].append(v)
    none = None
    if len(s) > len(words):
        i = len(words)
        none = {"sum": s[i], "mean": s[i] / k[i], "pmi": s[i] - n[i], "pmi_half": s[i] - 0.5 * n[i]}[how]
    return vals, none


def need_objects(row):
    vals = defaultdict(list)
    for (obj, _), v in zip(row["uses"], row["scores"]["need"]):
        vals[obj].append(v)
    return {o: lse(v) for o, v in vals.items()}


def norm(d):
    z = lse(list(d.values()))
    return {o: v - z for o, v in d.items()}


def decide(row, rule, agg, bias):
    """(object or 'none', margin) for a row that names nothing."""
    if rule.startswith("both:"):
        how = rule.split(":")[1].split("+")[0]
        va, na = per_object(row, "means", how)
        vb, nb = per_object(row, "needs", how)
        oa = {o: max(v) for o, v in va.items()}
        ob = {o: max(v) for o, v in vb.items()}
        za, zb = lse(list(oa.values()) + [na]), lse(list(ob.values()) + [nb])
        objs = {o: (oa[o] - za) + (ob[o] - zb) for o in oa}
        none = (na - za) + (nb - zb)
        if "+need" in rule:
            nd = norm(need_objects(row))
            objs = {o: v + nd.get(o, -30.0) for o, v in objs.items()}
        ranked = sorted(objs.items(), key=lambda kv: -kv[1])
        if bias is not None and none + bias > ranked[0][1]:
            return "none", none + bias - ranked[0][1], ranked
        return ranked[0][0], ranked[0][1] - ranked[1][1], ranked
    lead, how = rule.split("+")[0].split(":")
    vals, none = per_object(row, lead, how)
    objs = {o: (max(v) if agg == "max" else lse(v)) for o, v in vals.items()}
    top = max(objs.values())
    if none is not None and bias is not None and none + bias > top:
        ranked = sorted(objs.items(), key=lambda kv: -kv[1])
        return "none", none + bias - top, ranked
    if "+need" in rule:
        nd = norm(need_objects(row))
        no = norm(objs)
        objs = {o: no[o] + nd.get(o, -30.0) for o in objs}
    ranked = sorted(objs.items(), key=lambda kv: -kv[1])
    best, second = ranked[0], ranked[1]
    return best[0], best[1] - second[1], ranked


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--bias", type=float, nargs="*", default=[None, -2, -1, 0, 1, 2, 3])
    ap.add_argument("--show", default="")
    a = ap.parse_args()
    rows = [json.loads(l) for f in a.files for l in open(f) if l.strip()]
    kinds = sorted({r["kind"] for r in rows})
    print(f"{len(rows)} rows; named-nothing rows: {sum(1 for r in rows if not r['named'])}")
    # today
    line = {k: [0, 0] for k in kinds}
    for r in rows:
        ok = (r["target"] == "none" and False) or (r["today"] is not None and r["today"].split(" ")[0] != "point"
                                                    and _obj(r, r["today"]) == r["target"])
        line[r["kind"]][0] += ok
        line[r["kind"]][1] += 1
    print("today".ljust(24), "  ".join(f"{k}:{v[0]}/{v[1]}" for k, v in line.items()))
    rules = [f"{l}:{h}" for l in ("means", "needs") for h in ("sum", "mean", "pmi", "pmi_half")]
    rules += [r + "+need" for r in rules if "pmi" in r or "sum" in r]
    rules += ["both:pmi", "both:pmi+need", "both:pmi_half", "both:sum"]
    for rule in rules:
        for agg in ("max",):
            for bias in a.bias:
                line = {k: [0, 0] for k in kinds}
                for r in rows:
                    if r["named"] and not r.get("negation"):
                        got = _obj(r, r["today"]) if r["today"] else None
                    else:
                        got, _, _ = decide(r, rule, agg, bias)
                    line[r["kind"]][0] += got == r["target"]
                    line[r["kind"]][1] += 1
                print(f"{rule}/{agg}/b={bias}".ljust(24), "  ".join(f"{k}:{v[0]}/{v[1]}" for k, v in line.items()))
    if a.show:
        rule, agg, bias = a.show.split(",")
        for r in rows:
            if r["named"] and not r.get("negation"):
                continue
            got, margin, ranked = decide(r, rule, agg, float(bias))
            mark = "OK " if got == r["target"] else "BAD"
            print(mark, r["kind"], r["scene"], repr(r["text"]), "->", got, f"({margin:.2f})", "truth", r["target"],
                  "top:", [(o, round(v, 1)) for o, v in ranked[:3]])


def _obj(row, stated):
    for o, w in row["words"]:
        if w == stated:
            return o
    return stated


if __name__ == "__main__":
    main()
