"""`bench calibrate`: fit a model's goal calibration from its own `bench decide --all-terms` rows,
and re-decide recorded rows under any calibration without the model.

Each row's trace keeps every meaning term's scores and every grounder's proposals, so a
calibration can be applied after the fact (`rescore`). The fit:
  1. the cases are cut in two by a hash of their key: a fitting half and a conformal half;
  2. on the fitting half, the term weights, the grounders' bonuses, the none bias and the
     temperature minimise the negative log-likelihood of the truth (coordinate search on a grid);
  3. on the conformal half, q̂ is the ceil((n + 1) c) / n quantile of 1 - p(truth) (KnowNo).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import replace

from llmnav_local.agent.goal.calibrate import (NONE, Calibration, logits, prediction_set,
                                               probabilities)
from llmnav_local.agent.goal.chooser import _offered
from llmnav_local.bench.oov import target_objects

WEIGHT_GRID = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0)
BONUS_GRID = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
BIAS_GRID = tuple(x / 2 for x in range(-8, 9))
TEMP_GRID = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)


def samples(row: dict) -> list[tuple[dict, str]]:
    """The (meaning trace, truth) pairs of a row: its own decision, or each part's (a sequence,
    the two sides of "between"). Rows decided by name have none."""
    trace = row.get("trace") or {}
    truths = target_objects(row["target"]) or [NONE]
    if "terms" in trace:
        return [(trace, truths[0])]
    parts = trace.get("parts") or trace.get("pair") or []
    return [(t, truths[i]) for i, t in enumerate(parts) if i < len(truths) and t and "terms" in t]


def probs_of(trace: dict, cal: Calibration) -> list[float]:
    cands = trace["candidates"]
    k = len(cands) - 1
    evidence = {g: {cands.index(o) for o in found if o in cands} for g, found in trace["grounders"].items()}
    return probabilities(logits(cal, trace["terms"], evidence, k), cal.temperature)


def nll(pairs: list[tuple[dict, str]], cal: Calibration) -> float:
    total = 0.0
    for trace, truth in pairs:
        cands = trace["candidates"]
        if truth not in cands:
            continue
        total -= math.log(max(probs_of(trace, cal)[cands.index(truth)], 1e-12))
    return total / max(len(pairs), 1)


def half(key: str) -> int:
    """0: the fitting half, 1: the conformal half (a stable hash of the case's key); rows given
    for fitting only (dev) are always 0."""
    if key.startswith("fit-only/"):
        return 0
    return hashlib.sha256(key.encode("utf-8")).digest()[0] & 1


def fit(rows: list[dict], coverage: float, model: str, terms: tuple[str, ...] | None = None,
        rounds: int = 3) -> tuple[Calibration, dict]:
    """The calibration fitted on the rows' fitting half and made conformal on the other half."""
    fitting = [p for r in rows if half(r["key"]) == 0 for p in samples(r)]
    conformal = [p for r in rows if half(r["key"]) == 1 for p in samples(r)]
    if not fitting or not conformal:
        raise ValueError("no rows with meaning traces: run `bench decide --all-terms` first")
    names = terms or tuple(sorted({t for tr, _ in fitting for t in tr["terms"]}))
    grounders = sorted({g for tr, _ in fitting for g in tr["grounders"]})
    cal = Calibration(weights={t: 1.0 for t in names}, evidence={g: 2.0 for g in grounders}, model=model)
    best = nll(fitting, cal)
    knobs = ([("weight", t, WEIGHT_GRID) for t in names] + [("bonus", g, BONUS_GRID) for g in grounders]
             + [("bias", None, BIAS_GRID), ("temperature", None, TEMP_GRID)])
    for _ in range(rounds):
        for knob, name, grid in knobs:
            for value in grid:
                trial = _with(cal, knob, name, value)
                score = nll(fitting, trial)
                if score < best - 1e-9:
                    best, cal = score, trial
    cal = replace(cal, weights={t: w for t, w in cal.weights.items() if w})
    nonconf = [1.0 - probs_of(tr, cal)[tr["candidates"].index(t)] if t in tr["candidates"] else 1.0
               for tr, t in conformal]
    cal = cal.with_coverage(coverage, nonconf)
    return cal, {"fit_nll": round(best, 4), "fit_n": len(fitting), "conformal_n": len(conformal)}


def _with(cal: Calibration, knob: str, name: str | None, value: float) -> Calibration:
    if knob == "weight":
        return replace(cal, weights={**cal.weights, name: value})
    if knob == "bonus":
        return replace(cal, evidence={**cal.evidence, name: value})
    if knob == "bias":
        return replace(cal, none_bias=value)
    return replace(cal, temperature=value)


def decide_trace(trace: dict, cal: Calibration) -> tuple[str | None, bool, list[str] | None]:
    """(the likeliest object, absent, offered) of a recorded meaning decision under `cal`."""
    cands = trace["candidates"]
    probs = probs_of(trace, cal)
    chosen = prediction_set(probs, cands, cal.qhat)
    best = max(range(len(cands) - 1), key=lambda i: probs[i])
    if chosen == [NONE]:
        return None, True, None
    offered = _offered(chosen)
    return cands[best], False, offered if len(offered) > 1 else None


def rescore(row: dict, cal: Calibration, scene) -> dict:
    """The row as the decision would have been under `cal` (no model: its trace is replayed).
    Rows decided by name, or whose trace holds no terms, are returned as they are."""
    from llmnav_local.bench.decide import DecisionCase, judge, simulated_user

    trace = row.get("trace") or {}
    case = DecisionCase(row["split"], row["scene"], row["vocab"], row["kind"], row["text"], row["target"],
                        row.get("also", ""))
    new = dict(row)
    if "terms" in trace:
        stated, absent, offered = decide_trace(trace, cal)
        new.update(stated=stated, absent=absent, offered=offered, plan=row.get("plan"))
    elif trace.get("parts") and all(t and ("terms" in t or "named" in t) for t in trace["parts"]):
        goals, offered, part = [], None, 0
        for i, t in enumerate(trace["parts"]):
            if "terms" not in t:
                goals.append(t["named"])
                continue
            stated, absent, off = decide_trace(t, cal)
            goals.append(stated)
            if offered is None and off:
                offered, part = off, i
        parts = [dict(t, set=prediction_set(probs_of(t, cal), t["candidates"], cal.qhat)) if "terms" in t else t
                 for t in trace["parts"]]
        new.update(stated=goals[0], object=goals[0], absent=False, offered=offered, part=part, plan=goals[1:],
                   trace=dict(trace, parts=parts))
    elif trace.get("pair") and all(t and ("terms" in t or "named" in t) for t in trace["pair"]):
        sides = [t["named"] if "terms" not in t else decide_trace(t, cal)[0] for t in trace["pair"]]
        new.update(stated=f"point between the {sides[0]} and the {sides[1]}", absent=False, offered=None)
    else:
        return new | simulated_user(new)
    new["right"] = judge(case, new["stated"], new["absent"], scene, new.get("plan"))
    if new.get("trace") and "set" in new["trace"]:
        new["trace"] = {**new["trace"], "set": prediction_set(probs_of(new["trace"], cal), new["trace"]["candidates"], cal.qhat)}
    return new | simulated_user(new)


def read_rows(path, model: str | None = None) -> list[dict]:
    import json

    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if model is None or r.get("model") == model:
            rows.append(r)
    return rows


def coverage_table(rows: list[dict], cal: Calibration, levels, which: int | None = 1) -> str:
    """Per coverage level, on the rows of one half (1: the conformal half; None: all), rescored:
    empirical coverage, help rate, success after at most one question, silent wrong."""
    from llmnav_local.robotics.scene import load_scene

    scenes = {}
    conformal_pairs = [p for r in rows if half(r["key"]) == 1 for p in samples(r)]
    nonconf = [1.0 - probs_of(tr, cal)[tr["candidates"].index(t)] if t in tr["candidates"] else 1.0
               for tr, t in conformal_pairs]
    lines = ["| coverage | q̂ | rows | vocabulary | success (≤ 1 question) | help rate | silent wrong | "
             "wrong refusals | mean set | empirical coverage |", "|---|---|---|---|---|---|---|---|---|---|"]
    for level in levels:
        c = cal.with_coverage(level, nonconf)
        got = []
        for r in rows:
            if which is not None and half(r["key"]) != which:
                continue
            scene = scenes.setdefault(r["scene"], load_scene(r["scene"]))
            got.append(rescore(r, c, scene))
        for vocab in ("in", "out"):
            g = [r for r in got if r["vocab"] == vocab]
            if not g:
                continue
            n = len(g)
            cov = [r["covered"] for r in g if r["covered"] is not None]
            present = [r for r in g if r["target"] != "none"]
            lines.append(f"| {level:.2f} | {c.qhat:.3f} | {'conformal half' if which == 1 else 'all'} | {vocab} | "
                         f"{sum(r['success'] for r in g)}/{n} = {sum(r['success'] for r in g) / n:.2f} | "
                         f"{sum(r['asked'] for r in g) / n:.2f} | {sum(r['silent_wrong'] for r in g) / n:.3f} | "
                         f"{sum(r['wrong_refusal'] for r in present)}/{len(present)} | "
                         f"{sum(r['set_size'] for r in g) / n:.2f} | "
                         f"{(sum(cov) / len(cov)) if cov else float('nan'):.2f} ({len(cov)}) |")
    return "\n".join(lines)


def term_seconds(rows: list[dict]) -> dict[str, float]:
    """Per term, its median seconds over the rows' traces (what weighing it costs a decision)."""
    per: dict[str, list[float]] = {}
    for r in rows:
        for tr, _ in samples(r):
            for t, sec in (tr.get("term_s") or {}).items():
                per.setdefault(t, []).append(sec)
    return {t: sorted(v)[len(v) // 2] for t, v in per.items()}


def search_terms(rows: list[dict], coverage: float, model: str, tolerance: float = 0.02) -> tuple[tuple, list[dict]]:
    """Every non-empty subset of the scored terms, fitted: its NLL on the fitting half and its
    cost. Chosen: the cheapest subset whose NLL is within `tolerance` (relative) of the best."""
    from itertools import combinations

    names = sorted({t for r in rows for tr, _ in samples(r) for t in tr["terms"]})
    cost = term_seconds(rows)
    table = []
    for k in range(1, len(names) + 1):
        for subset in combinations(names, k):
            cal, info = fit(rows, coverage, model, subset)
            table.append({"terms": subset, "nll": info["fit_nll"], "seconds": round(sum(cost.get(t, 0.0) for t in subset), 2),
                          "weights": cal.weights})
    best = min(r["nll"] for r in table)
    ok = [r for r in table if r["nll"] <= best * (1 + tolerance)]
    chosen = min(ok, key=lambda r: (r["seconds"], r["nll"]))
    return chosen["terms"], sorted(table, key=lambda r: r["nll"])
