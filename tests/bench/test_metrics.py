"""Navigation metrics (Anderson et al. 2018; habitat-lab) on hand-computed record sets."""
from __future__ import annotations

import math
import random

import pytest

from llmnav_local.bench.metrics import (cluster_bootstrap_ci, distinct_key, goal_points, goals_reached, mean_ci,
                                        reached_in_order, record_goals_reached, record_success, spl_term,
                                        success, summarize, wilson_ci)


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


# --- success in order ---------------------------------------------------------------------------

A, B = (0.0, 0.0), (4.0, 0.0)  # goal 1 and goal 2, 4 m apart


def line(*points, step=0.1):
    """A densely sampled polyline through `points` (every `step` m), as a driven trajectory."""
    out = [points[0]]
    for p, q in zip(points, points[1:]):
        k = max(1, math.ceil(math.dist(p, q) / step))
        out += [(p[0] + (q[0] - p[0]) * i / k, p[1] + (q[1] - p[1]) * i / k) for i in range(1, k + 1)]
    return out


@pytest.mark.parametrize("path, reached", [
    (line((0, 2), B, A), 1),  # goal 2 first, then goal 1, ends at goal 1: only goal 1 in order
    (line((0, 2), (0, 0.4), B), 2),  # passes goal 1 within 0.4 m, ends at goal 2
    (line((0, 2), (0, 0.5), B), 2),  # exactly at the margin counts
    (line((0, 2), (0, 0.6), B), 0),  # ends at goal 2, never within 0.5 m of goal 1
    (line((0, 2), B, A, B), 2),  # goal 2, goal 1, goal 2 again: in order after all
    (line((0, 2), A, (4, 1.0)), 1),  # goal 1, then stops 1 m short of goal 2
    (line((0, 2), A, B, (4, 2)), 1),  # drove through goal 2 but did not end there
])
def test_goals_reached_in_order(path, reached):
    assert goals_reached(path, [A, B]) == reached
    assert reached_in_order(path, [A, B]) == (reached == 2)


def test_one_goal_is_todays_rule_and_edges():
    rng = random.Random(7)
    for _ in range(200):
        path = [(rng.uniform(-1, 1), rng.uniform(-1, 1)) for _ in range(rng.randint(1, 6))]
        assert reached_in_order(path, [A]) == success(math.dist(path[-1], A))
    assert not reached_in_order(line(A, (1, 0)), [A])  # passed the goal, ended 1 m away
    assert goals_reached([], [A, B]) == 0 and not reached_in_order([(0, 0)], [])
    assert goals_reached([A, B], [None, B]) == 0  # a goal without a point is never reached
    assert goals_reached([(0.1, 0.0)], [A, (0.3, 0.0)]) == 2  # one point inside both margins
    assert goals_reached(line((0, 2), (0, 0.9), B), [A, B], margin_m=1.0) == 2


def test_goal_points_take_the_target_for_the_last_goal():
    truth = [{"object": "sofa", "xy": [1.0, 2.0]}, {"object": None, "xy": [5.0, 5.0]}]
    assert goal_points(truth, (4.6, 5.0)) == [[1.0, 2.0], (4.6, 5.0)]
    assert goal_points(None, (3.0, 1.0)) == [(3.0, 1.0)]


def multi_rec(path, final_dist, **extra):
    """A two-goal record (goal 1 at A, target B) written by the old code (no goals_reached)."""
    r = rec(final_dist, final_dist, 6.0, 5.0, truth=[{"object": "a", "xy": list(A)}, {"object": "b", "xy": list(B)}],
            target=list(B), trajectory=[list(p) for p in path], success=final_dist <= 0.5)
    return r | extra


def test_old_records_are_rescored_in_order_and_new_ones_read():
    skipped = multi_rec(line((0, 2), (0, 0.6), B), 0.0)  # old rule: a success; never came near goal 1
    visited = multi_rec(line((0, 2), (0, 0.4), B), 0.0)
    assert skipped["success"] and not record_success(skipped) and record_goals_reached(skipped) == 0
    assert record_success(visited) and record_goals_reached(visited) == 2
    assert record_goals_reached(multi_rec(line((0, 2), A, B), 1.2)) == 1  # the end decides the last goal
    m = summarize([skipped, visited])
    assert m["SR"] == 50.0 and m["n_success"] == 1 and m["SPL"] == pytest.approx(5 / 6 / 2)
    # a new record was judged on the full trajectory: its success stands (at the default margin)
    judged = multi_rec(line((0, 2), (0, 0.6), B), 0.0, goals_reached=2, success=True)
    assert record_success(judged) and not record_success(judged, margin_m=0.45)
    # one-goal records: the last-goal rule, with or without goals_reached
    assert record_success(rec(0.5, 0.5, 1.0, 1.0)) and not record_success(rec(0.51, 0.2, 1.0, 1.0))
    assert record_success(rec(0.7, 0.5, 1.0, 1.0), margin_m=1.0)


# --- distinct trials and their intervals --------------------------------------------------------

def agent_rec(start, goals, target=(1.0, 1.0), final=0.3, **extra):
    return rec(final, final, 3.0, 2.5, method="agent", scene="kitchen", start=list(start), target=list(target),
               truth=[{"object": "fridge", "xy": list(target)}], goals=goals, **extra)


def test_distinct_key_is_scene_start_goal_points_and_driven_goals():
    fridge, sofa = [{"object": "fridge", "xy": None}], [{"object": "sofa", "xy": None}]
    a = agent_rec((0, 0, 1.5), fridge, instruction="Go to the fridge.")
    assert distinct_key(a) == distinct_key(agent_rec((0, 0, 1.5), fridge, instruction="Fetch me a drink."))
    assert distinct_key(a) == distinct_key(agent_rec((0.00001, 0, 1.5), fridge))  # float noise
    assert distinct_key(a) != distinct_key(agent_rec((0, 0, 1.5), sofa))
    assert distinct_key(a) != distinct_key(agent_rec((1, 0, 1.5), fridge))
    assert distinct_key(a) != distinct_key(agent_rec((0, 0, 1.5), fridge, target=(2.0, 1.0)))
    assert distinct_key(agent_rec((0, 0, 0), None)) == distinct_key(agent_rec((0, 0, 0), []))  # planned nothing
    conv = agent_rec((0, 0, 1.5), None) | {"method": "conventional"}  # drove the truth
    assert distinct_key(conv) == distinct_key(agent_rec((0, 0, 1.5), [{"object": "fridge", "xy": [1.0, 1.0]}]))
    m = summarize([a, a, agent_rec((0, 0, 1.5), sofa, final=2.0)])
    assert (m["n"], m["distinct"]) == (3, 2)


def test_cluster_bootstrap_known_values():
    assert cluster_bootstrap_ci([1, 1, 1, 0], "aaab") == pytest.approx((0.0, 1.0))
    assert cluster_bootstrap_ci([1, 0, 1], "aaa") == (pytest.approx(math.nan, nan_ok=True),) * 2
    half = [1] * 5 + [0] * 5
    lo, hi = cluster_bootstrap_ci(half, "abcdefghij")
    assert cluster_bootstrap_ci(half, "abcdefghij") == (lo, hi)  # the fixed seed: the same every time
    assert 0.1 <= lo < 0.5 < hi <= 0.9  # about 0.5 ± 1.96 * sqrt(0.25 / 10) = (0.19, 0.81)
    assert cluster_bootstrap_ci([2.0, -1.0], "ab", low=0.0, high=1.0) == (0.0, 1.0)  # clipped
    with pytest.raises(ValueError):
        cluster_bootstrap_ci([1.0, 2.0], "a")


def distinct_set(n=40, wins=12):
    """n distinct agent trials (one start each), the first `wins` successes, SU where success."""
    return [agent_rec((k, 0, 0), [{"object": "fridge", "xy": None}], final=0.2 if k < wins else 1.5, su=k < wins)
            for k in range(n)]


def width(ci):
    return ci[1] - ci[0]


def test_copies_of_a_trial_do_not_narrow_the_cluster_interval():
    once = distinct_set()
    five = [r for r in once for _ in range(5)]  # every trial recorded five times
    boot1, boot5 = summarize(once, intervals="cluster"), summarize(five, intervals="cluster")
    wil1, wil5 = summarize(once), summarize(five)
    assert (boot5["n"], boot5["distinct"], boot5["SR"]) == (200, 40, 30.0)
    for key in ("SR", "SU", "SPL"):
        assert width(boot5[f"{key}_ci"]) == pytest.approx(width(boot1[f"{key}_ci"]), rel=0.15), key
        assert width(boot5[f"{key}_ci"]) > 1.8 * width(wil5[f"{key}_ci"]), key  # not 1/sqrt(5) narrower
        assert width(wil5[f"{key}_ci"]) < 0.55 * width(wil1[f"{key}_ci"]), key  # Wilson/normal shrink
    with pytest.raises(ValueError, match="intervals"):
        summarize(once, intervals="bogus")


def test_cluster_intervals_stay_inside_the_quantitys_range():
    rng = random.Random(99)
    for _ in range(100):
        records = [agent_rec((rng.randint(0, 3), 0, 0), [], final=rng.uniform(0, 1), su=rng.random() < 0.5)
                   for _ in range(rng.randint(1, 8))]
        m = summarize(records, intervals="cluster")
        for key, high in (("SR", 100.0), ("SU", 100.0), ("SPL", 1.0), ("NE", math.inf)):
            lo, hi = m[f"{key}_ci"]
            if m["distinct"] < 2:
                assert math.isnan(lo) and math.isnan(hi)
            else:
                assert 0.0 <= lo <= hi <= high, key


def test_false_success_is_judged_against_the_tasks_target():
    from llmnav_local.bench.metrics import false_success

    # the agent's own goal point does not matter: the task's target (success) does
    assert false_success({"claims_arrival": True, "claim_dist_m": 0.24, "success": True}) is False
    assert false_success({"claims_arrival": True, "claim_dist_m": 0.24, "success": False}) is True
    assert false_success({"claims_arrival": True, "claim_dist_m": None}) is True  # claims it without a drive
    assert false_success({"claims_arrival": False, "claim_dist_m": 3.0, "success": False}) is False  # honest
    assert false_success({"method": "conventional"}) is None


def test_the_report_says_how_many_false_successes_the_run_itself_called_unsure():
    from llmnav_local.bench.report import _false_successes

    recs = [{"claims_arrival": True, "success": False, "unsure": ["armchair", "sofa"]},
            {"claims_arrival": True, "success": False, "unsure": None},
            {"claims_arrival": True, "success": True, "unsure": ["sofa", "armchair"]},
            {"method": "conventional"}]
    said = _false_successes(recs)
    assert said.startswith("False successes: 2 of 3 agent records") and "(1 of them said the run was unsure" in said
    # records from before the field: the count alone, no claim about what they said
    old = [{k: v for k, v in r.items() if k != "unsure"} for r in recs]
    assert "unsure" not in _false_successes(old) and "2 of 3" in _false_successes(old)
