"""Navigation metrics as the field defines them (Anderson et al. 2018, "On Evaluation of
Embodied Navigation Agents"; habitat-lab), over a list of per-trial records.

A trial record is a plain dict (the harness streams them to JSONL). Required keys:

* ``final_dist_m``  – distance [m] from the robot's final position to the target
* ``min_dist_m``    – closest approach [m] to the target during the run (for OSR)
* ``path_length_m`` – length [m] of the trajectory actually driven (p_i)
* ``shortest_m``    – reference shortest path length [m] (ℓ_i); inf or None when unreachable
* ``reachable``     – bool, whether the target is reachable at all

Optional keys: ``su`` (bool, or None where not applicable, e.g. the conventional method),
``collisions``, ``steps``, ``tokens``, ``model_s``, ``wall_s`` (numbers or None).

Units in `summarize`'s result: rates (SR, SR_reachable, OSR, SU) in percent [0, 100]; SPL as a
fraction [0, 1] (so SPL <= SR / 100 always); PL as a ratio; lengths in metres, times in seconds.
Every rate carries a 95 % Wilson interval (``<key>_ci``), every mean a 95 % normal-approximation
interval (``<key>_ci``, mean ± 1.96 s/√n with the sample standard deviation, clipped to the
quantity's range: every metric is >= 0 and SPL <= 1).
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence

REQUIRED_KEYS = ("final_dist_m", "min_dist_m", "path_length_m", "shortest_m", "reachable")
EXTRA_MEANS = ("collisions", "steps", "tokens", "model_s", "wall_s")


def _finite(value) -> bool:
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))


def success(final_dist_m: float, margin_m: float = 0.5) -> bool:
    """True when the run ended within `margin_m` [m] of the target (<= counts); NaN/None fail."""
    return _finite(final_dist_m) and final_dist_m <= margin_m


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


def _rate(flags: Sequence[bool]) -> tuple[float | None, tuple[float, float] | None]:
    """Percent of True flags and its Wilson 95 % CI in percent; (None, None) when empty."""
    if not flags:
        return None, None
    k, n = sum(bool(f) for f in flags), len(flags)
    lo, hi = wilson_ci(k, n)
    return 100.0 * k / n, (100.0 * lo, 100.0 * hi)


def _mean(values: Sequence[float], low: float = 0.0, high: float = math.inf
          ) -> tuple[float | None, tuple[float, float] | None]:
    """Mean and its normal 95 % CI, clipped to the quantity's range [low, high] (every metric
    here is >= 0, SPL is <= 1 too: a small n must not report an SPL interval below 0)."""
    if not values:
        return None, None
    m, lo, hi = mean_ci(values)
    if math.isnan(lo):
        return m, (lo, hi)
    return m, (max(low, lo), min(high, hi))


def summarize(records: Sequence[dict], margin_m: float = 0.5) -> dict:
    """Aggregate per-trial records into the benchmark's metrics (see the module docstring).

    Keys of the result (each metric X also has ``X_ci`` = (lo, hi) and, where it is computed over
    a subset, ``X_n`` = the size of that subset; a metric with an empty subset is None):

    * ``n``, ``n_success``, ``n_reachable``, ``margin_m``
    * ``TL`` [m]: mean driven path length p over all trials
    * ``NE`` [m]: mean final distance to the target over ALL trials (unreachable included)
    * ``SR`` [%]: success (final_dist <= margin) over all targets – the paper-comparable number
    * ``SR_reachable`` [%]: success over reachable trials only
    * ``OSR`` [%]: oracle success, min(min_dist, final_dist) <= margin
    * ``PL``: mean of p/ℓ over SUCCESSFUL trials with finite ℓ > 0. The paper defines PL as
      driven / shortest length; failed runs (stopped early or stuck) would make that ratio
      meaningless, so – like habitat-lab's per-episode path ratios – only successes count.
    * ``SPL`` [0, 1]: (1/N) Σ S_i ℓ_i / max(p_i, ℓ_i) over all trials
    * ``SU`` [%]: share of records with su True among those where su is not None
    * ``collisions``, ``steps``, ``tokens``, ``model_s``, ``wall_s``: means over records that
      carry a number for that key
    """
    records = list(records)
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

    n = len(records)
    succ = [success(r["final_dist_m"], margin_m) for r in records]
    reach = [bool(r["reachable"]) for r in records]
    oracle = [min(r["min_dist_m"], r["final_dist_m"]) <= margin_m for r in records]
    spl = [spl_term(s, r["shortest_m"], r["path_length_m"]) for s, r in zip(succ, records)]
    pl = [r["path_length_m"] / r["shortest_m"] for s, r in zip(succ, records)
          if s and _finite(r["shortest_m"]) and r["shortest_m"] > 0]
    su = [bool(r["su"]) for r in records if r.get("su") is not None]

    out: dict = {"n": n, "n_success": sum(succ), "n_reachable": sum(reach), "margin_m": margin_m}
    out["TL"], out["TL_ci"] = _mean([r["path_length_m"] for r in records])
    out["NE"], out["NE_ci"] = _mean([r["final_dist_m"] for r in records])
    out["SR"], out["SR_ci"] = _rate(succ)
    out["SR_reachable"], out["SR_reachable_ci"] = _rate([s for s, ok in zip(succ, reach) if ok])
    out["SR_reachable_n"] = sum(reach)
    out["OSR"], out["OSR_ci"] = _rate(oracle)
    out["PL"], out["PL_ci"] = _mean(pl)
    out["PL_n"] = len(pl)
    out["SPL"], out["SPL_ci"] = _mean(spl, high=1.0)
    out["SU"], out["SU_ci"] = _rate(su)
    out["SU_n"] = len(su)
    for key in EXTRA_MEANS:
        vals = [float(r[key]) for r in records if _finite(r.get(key))]
        out[key], out[f"{key}_ci"] = _mean(vals)
        out[f"{key}_n"] = len(vals)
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
