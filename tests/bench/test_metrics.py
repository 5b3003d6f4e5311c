"""Navigation metrics (Anderson et al. 2018; habitat-lab) on hand-computed record sets."""
from __future__ import annotations

import math
import random

import pytest

from llmnav_local.bench.metrics import mean_ci, spl_term, success, summarize, wilson_ci


def rec(final, mind, p, ell, reachable=True, **extra):
    return {"final_dist_m": final, "min_dist_m": mind, "path_length_m": p, "shortest_m": ell,
            "reachable": reachable, **extra}


# A: success (0.3 <= 0.5), p=5, ℓ=4 -> SPL term 4/5 = 0.8, p/ℓ = 1.25, su True
# B: failure (1.2 > 0.5) but came within 0.4 m -> oracle success, SPL term 0, su False
# C: success exactly at the margin (0.5 <= 0.5), p=2 < ℓ=2.5 (stopped 0.5 m early)
#    -> SPL term 2.5 / max(2, 2.5) = 1.0, p/ℓ = 0.8, su None (not applicable)
THREE = [
    rec(0.3, 0.2, 5.0, 4.0, su=True, collisions=1, steps=6, tokens=300, model_s=2.0, wall_s=3.0),
    rec(1.2, 0.4, 3.0, 3.5, su=False, collisions=0, steps=9, tokens=500, model_s=4.0, wall_s=5.0),
    rec(0.5, 0.5, 2.0, 2.5, su=None, collisions=2, steps=3, tokens=100, model_s=0.0, wall_s=1.0),
]


def test_three_trials_by_hand():
    m = summarize(THREE)
    assert m["n"] == 3 and m["n_success"] == 2 and m["n_reachable"] == 3
    assert m["TL"] == pytest.approx((5.0 + 3.0 + 2.0) / 3)  # 3.333 m
    assert m["NE"] == pytest.approx((0.3 + 1.2 + 0.5) / 3)  # 0.667 m
    assert m["SR"] == pytest.approx(200 / 3)  # 2 of 3, percent
    assert m["SR_reachable"] == pytest.approx(200 / 3)
    assert m["OSR"] == pytest.approx(100.0)  # all three came within 0.5 m
    assert m["PL"] == pytest.approx((1.25 + 0.8) / 2)  # successes only: 1.025
    assert m["PL_n"] == 2
    assert m["SPL"] == pytest.approx((0.8 + 0.0 + 1.0) / 3)  # 0.6
    assert m["SU"] == pytest.approx(50.0) and m["SU_n"] == 2  # C's su is None
    assert m["collisions"] == pytest.approx(1.0)
    assert m["steps"] == pytest.approx(6.0)
    assert m["tokens"] == pytest.approx(300.0)
    assert m["model_s"] == pytest.approx(2.0)
    assert m["wall_s"] == pytest.approx(3.0)
    # every rate and mean has a 95 % interval around it
    lo, hi = wilson_ci(2, 3)
    assert m["SR_ci"] == pytest.approx((100 * lo, 100 * hi))
    for key in ("TL", "NE", "SR", "SR_reachable", "OSR", "PL", "SPL", "SU",
                "collisions", "steps", "tokens", "model_s", "wall_s"):
        lo, hi = m[f"{key}_ci"]
        assert lo <= m[key] <= hi, key
    # TL: values 5, 3, 2; sample sd = sqrt(((5-10/3)^2 + (3-10/3)^2 + (2-10/3)^2) / 2)
    sd = math.sqrt(((5 - 10 / 3) ** 2 + (3 - 10 / 3) ** 2 + (2 - 10 / 3) ** 2) / 2)
    assert m["TL_ci"] == pytest.approx((10 / 3 - 1.96 * sd / math.sqrt(3),
                                        10 / 3 + 1.96 * sd / math.sqrt(3)))


def test_unreachable_counts_in_sr_and_ne_but_not_sr_reachable():
    records = THREE + [rec(2.0, 1.5, 4.0, math.inf, reachable=False),
                       rec(3.0, 3.0, 1.0, None, reachable=False)]
    m = summarize(records)
    assert m["n"] == 5 and m["n_reachable"] == 3
    assert m["SR"] == pytest.approx(100 * 2 / 5)
    assert m["SR_reachable"] == pytest.approx(100 * 2 / 3) and m["SR_reachable_n"] == 3
    assert m["NE"] == pytest.approx((0.3 + 1.2 + 0.5 + 2.0 + 3.0) / 5)
    assert m["SPL"] == pytest.approx((0.8 + 1.0) / 5)
    assert m["SU"] == pytest.approx(50.0)  # no su key on the new records: not applicable
    assert m["collisions_n"] == 3


def test_no_reachable_and_no_su_give_none():
    m = summarize([rec(2.0, 1.0, 1.0, None, reachable=False)])
    assert m["SR_reachable"] is None and m["SR_reachable_ci"] is None
    assert m["SU"] is None and m["PL"] is None and m["tokens"] is None
    assert m["SR"] == 0.0 and m["SPL"] == 0.0


def test_success_margin_and_spl_term_edges():
    assert success(0.5) and not success(0.5000001) and success(0.9, margin_m=1.0)
    assert not success(math.nan) and not success(None)
    assert spl_term(True, 4.0, 5.0) == pytest.approx(0.8)
    assert spl_term(True, 4.0, 3.0) == 1.0  # drove less than ℓ (stopped within the margin)
    assert spl_term(False, 4.0, 4.0) == 0.0
    assert spl_term(True, math.inf, 4.0) == 0.0
    assert spl_term(True, None, 4.0) == 0.0
    assert spl_term(True, 0.0, 0.0) == 1.0
    assert spl_term(True, 0.0, 2.0) == 1.0
    assert spl_term(False, 0.0, 0.0) == 0.0


def test_spl_never_exceeds_success_rate():
    rng = random.Random(1234)
    for _ in range(300):
        records = []
        for _ in range(rng.randint(1, 40)):
            ell = rng.choice([None, math.inf, 0.0, rng.uniform(0.1, 8.0)])
            final = rng.uniform(0.0, 2.0)
            records.append(rec(final, rng.uniform(0.0, final), rng.uniform(0.0, 10.0), ell,
                               reachable=ell not in (None, math.inf)))
        m = summarize(records, margin_m=rng.choice([0.25, 0.5, 1.0]))
        assert 0.0 <= m["SPL"] <= m["SR"] / 100 + 1e-12
        assert m["SR"] <= m["OSR"] + 1e-12


def test_wilson_known_values():
    lo, hi = wilson_ci(8, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    assert wilson_ci(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    lo, hi = wilson_ci(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_ci(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.7225, abs=1e-4)
    with pytest.raises(ValueError):
        wilson_ci(1, 0)
    with pytest.raises(ValueError):
        wilson_ci(5, 4)


def test_mean_ci():
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0
    assert (lo, hi) == pytest.approx((2 - 1.96 / math.sqrt(3), 2 + 1.96 / math.sqrt(3)))
    m, lo, hi = mean_ci([4.0])
    assert m == 4.0 and math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ValueError):
        mean_ci([])


def test_empty_and_malformed_records_raise():
    with pytest.raises(ValueError, match="no trial records"):
        summarize([])
    with pytest.raises(ValueError, match="record 0 lacks required key"):
        summarize([{"final_dist_m": 1.0}])
    with pytest.raises(ValueError, match="path_length_m"):
        summarize([rec(1.0, 1.0, math.nan, 1.0)])


def test_mean_intervals_stay_inside_the_quantitys_range():
    # SPL terms 0.9 and 0: mean 0.45, sd 0.636, half-width 1.96 * 0.636 / sqrt(2) = 0.882
    two = [rec(0.3, 0.3, 4.0, 3.6), rec(3.0, 2.0, 1.0, 3.0)]
    m = summarize(two)
    assert m["SPL"] == pytest.approx(0.45)
    assert m["SPL_ci"] == pytest.approx((0.0, 1.0))  # unclipped: (-0.432, 1.332)
    assert m["NE_ci"][0] == 0.0  # NE 0.3 and 3.0: unclipped lower bound -1.996
    assert m["NE_ci"][1] == pytest.approx(1.65 + 1.96 * math.sqrt(((0.3 - 1.65) ** 2 + (3.0 - 1.65) ** 2)) / math.sqrt(2))
