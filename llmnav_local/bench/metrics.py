"""Navigation metrics as the field defines them (Anderson et al. 2018, "On Evaluation of
Embodied Navigation Agents"; habitat-lab), over a list of per-trial records.

A trial record is a plain dict (the harness streams them to JSONL). Required keys:

* ``final_dist_m``  – distance [m] from the robot's final position to the target
* ``min_dist_m``    – closest approach [m] to the target during the run (for OSR)
* ``path_length_m`` – length [m] of the trajectory actually driven (p_i)
* ``shortest_m``    – reference shortest path length [m] (ℓ_i); inf or None when unreachable
* ``reachable``     – bool, whether the target is reachable at all

Success (SR, and the S_i of SPL) is the in-order rule `reached_in_order`: a task with k goals
succeeds iff the trajectory comes within the margin of goal 1, then of goal 2, ..., and ends
within it of goal k (`record_success` reads or recomputes it per record; for one goal it is
just ``final_dist_m <= margin``). Harness records also carry ``truth``, ``target``,
``trajectory``, ``goals_reached`` and the fields `distinct_key` uses.

Optional keys: ``su`` (bool, or None where not applicable, e.g. the conventional method),
``collisions``, ``steps``, ``tokens``, ``model_s``, ``wall_s`` (numbers or None).

Units in `summarize`'s result: rates (SR, SR_reachable, OSR, SU) in percent [0, 100]; SPL as a
fraction [0, 1] (so SPL <= SR / 100 always); PL as a ratio; lengths in metres, times in seconds.
Every rate carries a 95 % Wilson interval (``<key>_ci``), every mean a 95 % normal-approximation
interval (``<key>_ci``, mean ± 1.96 s/√n with the sample standard deviation, clipped to the
quantity's range: every metric is >= 0 and SPL <= 1). Both treat records as independent; the
simulator is deterministic, so records that share a `distinct_key` are copies of one trial, and
``summarize(..., intervals="cluster")`` gives every interval from a cluster bootstrap over the
distinct trials instead (`cluster_bootstrap_ci`).
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence

import numpy as np

SUCCESS_MARGIN_M = 0.5  # success: within this of the (last) goal point [m]
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0  # fixed: a report's intervals are the same on every run
REQUIRED_KEYS = ("final_dist_m", "min_dist_m", "path_length_m", "shortest_m", "reachable")
EXTRA_MEANS = ("collisions", "steps", "tokens", "model_s", "wall_s")


def _finite(value) -> bool:
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))


def success(final_dist_m: float, margin_m: float = SUCCESS_MARGIN_M) -> bool:
    """True when the run ended within `margin_m` [m] of the target (<= counts); NaN/None fail."""
    return _finite(final_dist_m) and final_dist_m <= margin_m


def _near(point, goal, margin_m: float) -> bool:
    return goal is not None and success(math.dist(point, goal), margin_m)


def _in_order(points: list, earlier: Sequence, ends_at_last: bool, margin_m: float) -> int:
    """Goals reached: those of `earlier` that `points` visit in order, then 1 if `ends_at_last`."""
    i = 0
    for n, goal in enumerate(earlier):
        i = next((j for j in range(i, len(points)) if _near(points[j], goal, margin_m)), None)
        if i is None:
            return n
    return len(earlier) + bool(ends_at_last)


def goals_reached(trajectory: Sequence, goal_points: Sequence, margin_m: float = SUCCESS_MARGIN_M) -> int:
    """How many goals the trajectory reached in order; the last one counts only where it ends.

    Goal i counts at the first point within `margin_m` of it at or after the point where goal
    i-1 counted (one point may count for two goals close together); a None goal is never
    reached. E.g. goals A=(0, 0), B=(4, 0): the path (0, 0.4) -> (4, 0) reached 2; the path
    (4, 0) -> (0, 0) reached 1 (A, and it did not end at B).
    """
    pts = list(trajectory)
    if not pts or not goal_points:
        return 0
    return _in_order(pts, goal_points[:-1], _near(pts[-1], goal_points[-1], margin_m), margin_m)


def reached_in_order(trajectory: Sequence, goal_points: Sequence, margin_m: float = SUCCESS_MARGIN_M) -> bool:
    """Success for a k-goal task: goals 1..k-1 visited in order, and the run ends at goal k.

    With one goal it is `success(dist(end, goal))`: reached_in_order([(0, 0), (3, 0.2)], [(3, 0)]).
    """
    return bool(goal_points) and goals_reached(trajectory, goal_points, margin_m) == len(goal_points)


def goal_points(truth: Sequence[dict] | None, target: Sequence[float]) -> list:
    """The points success is judged against: each earlier goal's "xy", then `target`.

    `target` replaces the last goal's point (a spatial goal's "xy" is the midpoint asked for,
    its target the reachable point next to it). goal_points([{"xy": [1, 2]}, {"xy": [5, 5]}], (5, 5))
    == [[1, 2], (5, 5)].
    """
    return [g.get("xy") for g in (truth or [])[:-1]] + [target]


def record_goals_reached(rec: dict, margin_m: float = SUCCESS_MARGIN_M) -> int:
    """`goals_reached` recomputed from a stored record: its (downsampled) trajectory for the
    earlier goals, ``final_dist_m`` for the last; a record without ``truth`` has one goal."""
    earlier = goal_points(rec.get("truth"), None)[:-1]
    return _in_order(rec.get("trajectory") or [], earlier, success(rec["final_dist_m"], margin_m), margin_m)


def record_success(rec: dict, margin_m: float = SUCCESS_MARGIN_M) -> bool:
    """A record's success under the in-order rule.

    Records with ``goals_reached`` were judged by `run_trial._record` on the full trajectory: their
    ``success`` is used as it is (at the default margin). Older records lack it, and their
    ``success`` was judged at the last goal only, so it is recomputed (`record_goals_reached`,
    from the trajectory kept every 5th control step: a pass that came within the margin by less
    than a few centimetres may be missed). One-goal records come out as ``final_dist_m <= margin``
    either way.
    """
    if "goals_reached" in rec and "success" in rec and margin_m == SUCCESS_MARGIN_M:
        return bool(rec["success"])
    return record_goals_reached(rec, margin_m) == len(rec.get("truth") or [None])


def distinct_key(rec: dict) -> tuple:
    """What decides a deterministic trial: (scene, start, goal points, goals the robot drove to).

    The driven goals are the agent's planned ``goals`` (none planned: ()), or ``truth`` for the
    conventional method. Two agent records that planned "bed" from the same start towards the
    same target are one trial whatever the instruction's wording; a missing field is None.
    """
    def pts(p):
        return None if p is None else tuple(round(float(v), 3) for v in p)

    driven = rec.get("truth") if rec.get("method") == "conventional" else rec.get("goals")
    targets = goal_points(rec.get("truth"), rec.get("target"))
    return (rec.get("scene"), pts(rec.get("start")), tuple(pts(p) for p in targets),
            tuple((g.get("object"), pts(g.get("xy"))) for g in driven or ()))


def spl_term(success: bool, shortest_m: float | None, path_length_m: float) -> float:
    """One trial's SPL term S·ℓ/max(p, ℓ), in [0, 1].

    0 for a failure, and 0 when ℓ is None, inf, NaN or negative (no reference path: the trial
    cannot earn path-efficiency credit). ℓ == 0 (start already at the goal) with success gives 1.
    """
    if not success or not _finite(shortest_m) or shortest_m < 0:
        return 0.0
    if shortest_m == 0:
        return 1.0
    if not _finite(path_length_m) or path_length_m < 0:
        raise ValueError(f"path_length_m must be a finite number >= 0, got {path_length_m!r}")
    return shortest_m / max(path_length_m, shortest_m)


def wilson_ci(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (lo, hi) for k successes in n trials, as fractions in [0, 1]."""
    if n <= 0:
        raise ValueError(f"wilson_ci needs n > 0 trials, got n={n}")
    if not 0 <= k <= n:
        raise ValueError(f"wilson_ci needs 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    denom = 1 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mean_ci(values: Iterable[float], z: float = 1.96) -> tuple[float, float, float]:
    """(mean, lo, hi): mean ± z·s/√n with the sample standard deviation s (ddof = 1).

    With a single value the interval is undefined and comes back as (mean, nan, nan).
    """
    vals = [float(v) for v in values]
    if not vals:
        raise ValueError("mean_ci needs at least one value")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError("mean_ci needs finite values (filter out None/inf first)")
    n = len(vals)
    mean = math.fsum(vals) / n
    if n < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in vals) / (n - 1))
    half = z * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def cluster_bootstrap_ci(values: Sequence[float], keys: Sequence, low: float = -math.inf,
                         high: float = math.inf, n_resamples: int = BOOTSTRAP_RESAMPLES,
                         seed: int = BOOTSTRAP_SEED, level: float = 0.95) -> tuple[float, float]:
    """Percentile interval (lo, hi) of the mean of `values`, resampling whole clusters of records.

    Records with the same key (copies of one deterministic trial) are one cluster: each resample
    draws as many clusters as there are, with replacement, each with all its records, and takes
    the mean over the records drawn. Clipped to [low, high]; fewer than 2 clusters -> (nan, nan).
    E.g. values [1, 1, 1, 0] with keys [a, a, a, b]: resamples {a, a}, {a, b}, {b, b} give
    means 1, 0.75, 0 (about 1/4, 1/2, 1/4 of the time), so the 95 % interval is (0, 1).
    """
    vals = np.asarray(values, dtype=float)
    if vals.size == 0 or vals.size != len(keys):
        raise ValueError(f"cluster_bootstrap_ci needs one key per value, got {vals.size} values, {len(keys)} keys")
    index: dict = {}
    cluster = np.array([index.setdefault(k, len(index)) for k in keys])
    g = len(index)
    if g < 2:
        return math.nan, math.nan
    sums = np.bincount(cluster, weights=vals, minlength=g)
    counts = np.bincount(cluster, minlength=g)
    draw = np.random.default_rng(seed).integers(0, g, size=(n_resamples, g))
    means = sums[draw].sum(axis=1) / counts[draw].sum(axis=1)
    tail = 50.0 * (1.0 - level)
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return max(low, float(lo)), min(high, float(hi))


def _rate(flags: Sequence[bool], keys: Sequence | None = None
          ) -> tuple[float | None, tuple[float, float] | None]:
    """Percent of True flags and its 95 % CI in percent: Wilson, or with `keys` (one per flag)
    the cluster bootstrap; (None, None) when empty."""
    if not flags:
        return None, None
    k, n = sum(bool(f) for f in flags), len(flags)
    if keys is not None:
        return 100.0 * k / n, cluster_bootstrap_ci([100.0 * bool(f) for f in flags], keys, 0.0, 100.0)
    lo, hi = wilson_ci(k, n)
    return 100.0 * k / n, (100.0 * lo, 100.0 * hi)


def _mean(values: Sequence[float], low: float = 0.0, high: float = math.inf, keys: Sequence | None = None
          ) -> tuple[float | None, tuple[float, float] | None]:
    """Mean and its 95 % CI (normal, or with `keys` the cluster bootstrap), clipped to the
    quantity's range [low, high] (every metric here is >= 0, SPL is <= 1 too: a small n must
    not report an SPL interval below 0)."""
    if not values:
        return None, None
    if keys is not None:
        return math.fsum(values) / len(values), cluster_bootstrap_ci(values, keys, low, high)
    m, lo, hi = mean_ci(values)
    if math.isnan(lo):
        return m, (lo, hi)
    return m, (max(low, lo), min(high, hi))


def _subset(keys: list | None, idx: list[int]) -> list | None:
    return None if keys is None else [keys[i] for i in idx]


def _check(records: Sequence[dict]) -> None:
    """Raise ValueError naming the first record that is not a dict with the required keys."""
    if not records:
        raise ValueError("summarize: no trial records given (need at least one trial)")
    for i, rec in enumerate(records):
        if not isinstance(rec, dict):
            raise ValueError(f"summarize: record {i} is a {type(rec).__name__}, expected a dict")
        missing = [k for k in REQUIRED_KEYS if k not in rec]
        if missing:
            raise ValueError(f"summarize: record {i} lacks required key(s) {', '.join(missing)}")
        for k in ("final_dist_m", "min_dist_m", "path_length_m"):
            if not _finite(rec[k]) or rec[k] < 0:
                raise ValueError(f"summarize: record {i}: {k} must be a finite number >= 0, "
                                 f"got {rec[k]!r}")


def summarize(records: Sequence[dict], margin_m: float = SUCCESS_MARGIN_M, intervals: str = "independent") -> dict:
    """Aggregate per-trial records into the benchmark's metrics (see the module docstring).

    `intervals`: "independent" (Wilson for rates, normal for means: every record its own
    trial) or "cluster" (every interval from `cluster_bootstrap_ci` over `distinct_key`).

    Keys of the result (each metric X also has ``X_ci`` = (lo, hi) and, where it is computed over
    a subset, ``X_n`` = the size of that subset; a metric with an empty subset is None):

    * ``n``, ``distinct`` (distinct trials, `distinct_key`), ``n_success``, ``n_reachable``, ``margin_m``
    * ``TL`` [m]: mean driven path length p over all trials
    * ``NE`` [m]: mean final distance to the target over ALL trials (unreachable included)
    * ``SR`` [%]: success (`record_success`: every goal in order, ending within the margin of
      the last) over all targets – the paper-comparable number
    * ``SR_reachable`` [%]: success over reachable trials only
    * ``OSR`` [%]: oracle success, min(min_dist, final_dist) <= margin (of the last goal)
    * ``PL``: mean of p/ℓ over SUCCESSFUL trials with finite ℓ > 0. The paper defines PL as
      driven / shortest length; failed runs (stopped early or stuck) would make that ratio
      meaningless, so – like habitat-lab's per-episode path ratios – only successes count.
    * ``SPL`` [0, 1]: (1/N) Σ S_i ℓ_i / max(p_i, ℓ_i) over all trials
    * ``SU`` [%]: share of records with su True among those where su is not None
    * ``collisions``, ``steps``, ``tokens``, ``model_s``, ``wall_s``: means over records that
      carry a number for that key
    """
    records = list(records)
    _check(records)
    if intervals not in ("independent", "cluster"):
        raise ValueError(f"summarize: intervals must be 'independent' or 'cluster', got {intervals!r}")
    n = len(records)
    keys = [distinct_key(r) for r in records]
    boot = keys if intervals == "cluster" else None
    succ = [record_success(r, margin_m) for r in records]
    reach = [i for i, r in enumerate(records) if r["reachable"]]
    oracle = [min(r["min_dist_m"], r["final_dist_m"]) <= margin_m for r in records]
    spl = [spl_term(s, r["shortest_m"], r["path_length_m"]) for s, r in zip(succ, records)]
    pl_idx = [i for i, (s, r) in enumerate(zip(succ, records))
              if s and _finite(r["shortest_m"]) and r["shortest_m"] > 0]
    su_idx = [i for i, r in enumerate(records) if r.get("su") is not None]

    out: dict = {"n": n, "distinct": len(set(keys)), "n_success": sum(succ), "n_reachable": len(reach),
                 "margin_m": margin_m}
    out["TL"], out["TL_ci"] = _mean([r["path_length_m"] for r in records], keys=boot)
    out["NE"], out["NE_ci"] = _mean([r["final_dist_m"] for r in records], keys=boot)
    out["SR"], out["SR_ci"] = _rate(succ, boot)
    out["SR_reachable"], out["SR_reachable_ci"] = _rate([succ[i] for i in reach], _subset(boot, reach))
    out["SR_reachable_n"] = len(reach)
    out["OSR"], out["OSR_ci"] = _rate(oracle, boot)
    out["PL"], out["PL_ci"] = _mean([records[i]["path_length_m"] / records[i]["shortest_m"] for i in pl_idx],
                                    keys=_subset(boot, pl_idx))
    out["PL_n"] = len(pl_idx)
    out["SPL"], out["SPL_ci"] = _mean(spl, high=1.0, keys=boot)
    out["SU"], out["SU_ci"] = _rate([bool(records[i]["su"]) for i in su_idx], _subset(boot, su_idx))
    out["SU_n"] = len(su_idx)
    for key in EXTRA_MEANS:
        idx = [i for i, r in enumerate(records) if _finite(r.get(key))]
        out[key], out[f"{key}_ci"] = _mean([float(records[i][key]) for i in idx], keys=_subset(boot, idx))
        out[f"{key}_n"] = len(idx)
    return out


SU_MARGIN_M = 0.5  # a planned point within this of the true point counts as understood [m]


def understood(expected: list[dict], planned: list[dict], margin_m: float = SU_MARGIN_M) -> bool:
    """SU: the agent's last planned goals are the expected ones, in order.

    Repeated consecutive goals (a re-plan to the same goal) count once. An expected object needs
    that object's name; an expected point needs a planned point within `margin_m` of it.
    """
    seq: list[dict] = []
    for g in planned:
        if not seq or not _same_goal(seq[-1], g):
            seq.append(g)
    if len(seq) < len(expected):
        return False
    for want, got in zip(expected, seq[len(seq) - len(expected):]):
        if want["object"] is not None:
            if got.get("object") != want["object"]:
                return False
        elif got.get("object") is not None or not got.get("xy") or math.dist(got["xy"], want["xy"]) > margin_m:
            return False
    return True


def _same_goal(a: dict, b: dict) -> bool:
    if a.get("object") or b.get("object"):
        return a.get("object") == b.get("object")
    return bool(a.get("xy") and b.get("xy")) and math.dist(a["xy"], b["xy"]) < 0.01


def false_success(rec: dict) -> bool | None:
    """True when an agent record claims arrival (its report, and `run`'s exit 0) while the task was
    not done: the robot did not reach the task's own target(s) (`success`, judged on the truth),
    whatever goal point the agent drove to. None for records without the claim (conventional)."""
    if "claims_arrival" not in rec:
        return None
    return bool(rec["claims_arrival"]) and not rec.get("success", False)
