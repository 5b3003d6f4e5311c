"""The robust planner's cost grid against Nav2's inflation formula, its A* and its shortening."""
import math

import networkx as nx
import numpy as np
import pytest

from llmnav_local.errors import UserError
from llmnav_local.robotics.astar import plan
from llmnav_local.robotics.costgrid import (DEFAULT_SETTINGS, INSCRIBED, LETHAL, CostGrid, cost_a_star, inflation_cost,
                                            plan_on_cost, shorten_any_angle, shorten_lookahead, shorten_on_cost)
from llmnav_local.robotics.grid import OccupancyGrid, build_occupancy
from llmnav_local.robotics.planners import check_planner, plan_and_shorten
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.robotics.shortcut import segment_cells, segment_samples


def nav2_cost(d: float, inscribed: float, factor: float, inflation: float) -> int:
    """nav2_costmap_2d InflationLayer::computeCost, written out independently (d in metres)."""
    if d == 0:
        return 254
    if d <= inscribed:
        return 253
    if d > inflation:
        return 0
    return int((253 - 1) * math.exp(-factor * (d - inscribed)))


@pytest.mark.parametrize("d", [0.0, 0.05, 0.3, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8, 1.0, 1.05, 2.0])
def test_inflation_cost_is_nav2s_formula(d):
    assert inflation_cost(d, 0.45, 3.0, 1.0) == nav2_cost(d, 0.45, 3.0, 1.0)


def test_inflation_cost_known_values():
    # (253 - 1) * exp(-3 * 0.15) = 160.68..., exp(-3 * 0.35) = 88.18..., exp(-3 * 0.55) = 48.41...
    assert inflation_cost([0.6, 0.8, 1.0], 0.45, 3.0, 1.0).tolist() == [160, 88, 48]
    assert inflation_cost(0.0) == LETHAL and inflation_cost(0.45) == INSCRIBED


def wall_grid(res=0.05):
    """A 4 m x 3 m room: lethal border (and a small box in a corner)."""
    return build_occupancy(parse_scene({"name": "t", "size_m": [4.0, 3.0], "objects": [
        {"name": "box", "category": "x", "centre_m": [1.9, 1.4], "size_m": [0.05, 0.05, 0.1]}]}), res, 0.45)


def test_cost_grid_values_at_chosen_distances_from_a_wall():
    g = wall_grid()
    cg = CostGrid.from_grid(g, inscribed_m=0.45, inflation_m=1.0, scaling=3.0)
    # column of cells going up from the bottom wall at x = -1.0; the first interior row is 1
    j = g.to_cell((-1.0, 0.0))[1]
    lethal_rows = np.flatnonzero(g.lethal[:, j])
    wall_row = lethal_rows[lethal_rows < g.shape[0] // 2].max()
    for k in (1, 5, 9, 10, 12, 14, 16, 20, 21):
        d = k * g.resolution  # cell centre to the wall cell's centre
        assert cg.cost[wall_row + k, j] == nav2_cost(d, 0.45, 3.0, 1.0), k
    assert cg.cost[wall_row, j] == LETHAL


def test_cost_grid_blocked_equals_the_paper_grid_on_scenes(any_scene):
    g = build_occupancy(any_scene)
    assert np.array_equal(CostGrid.from_grid(g).blocked, g.cells)


def test_cost_grid_distance_field_is_exact_on_random_lethal():
    rng = np.random.default_rng(3)
    lethal = (rng.random((30, 40)) < 0.03).astype(np.uint8)
    g = OccupancyGrid(lethal.copy(), lethal, 0.05, (0.0, 0.0), 0.2)
    cg = CostGrid.from_grid(g, inflation_m=0.6)
    pts = np.argwhere(lethal)
    for i, j in [(0, 0), (15, 20), (29, 39), (7, 33)]:
        d = np.hypot(pts[:, 0] - i, pts[:, 1] - j).min() * 0.05
        if d <= 0.6:
            assert cg.dist[i, j] == pytest.approx(d)


def test_cost_a_star_is_optimal_on_its_cost():
    rng = np.random.default_rng(1)
    lethal = (rng.random((25, 25)) < 0.08).astype(np.uint8)
    lethal[0, 0] = lethal[24, 24] = 0
    g = OccupancyGrid(lethal.copy(), lethal, 0.05, (0.0, 0.0), 0.05)
    cg = CostGrid.from_grid(g, inscribed_m=0.05, inflation_m=0.3)
    cg.cost[0, 0] = cg.cost[24, 24] = 0
    path = cost_a_star(cg, (0, 0), (24, 24))
    G = nx.Graph()
    blocked = cg.cost >= INSCRIBED
    mult = 1 + 2.0 * cg.cost / 252
    for i in range(25):
        for j in range(25):
            if blocked[i, j]:
                continue
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if not (0 <= a < 25 and 0 <= b < 25) or blocked[a, b]:
                    continue
                if di and dj and (blocked[i + di, j] or blocked[i, j + dj]):
                    continue
                G.add_edge((i, j), (a, b), w=math.hypot(di, dj) * 0.5 * (mult[i, j] + mult[a, b]))
    if not nx.has_path(G, (0, 0), (24, 24)):
        assert path == []
        return
    best = nx.shortest_path_length(G, (0, 0), (24, 24), weight="w")
    got = sum(G[a][b]["w"] for a, b in zip(path, path[1:]))
    assert got == pytest.approx(best)


def test_robust_path_keeps_more_clearance_than_the_paper_path(any_scene):
    g = build_occupancy(any_scene)
    cg = CostGrid.from_grid(g)
    start = any_scene.robot_start[:2]
    rng = np.random.default_rng(0)
    free = np.argwhere(g.cells == 0)
    better = 0
    for c in free[rng.choice(len(free), 10, replace=False)]:
        goal = g.to_world(tuple(int(v) for v in c))
        a, b = plan(g, start, goal), plan_on_cost(cg, start, goal)
        if not a.ok:
            assert not b.ok
            continue
        assert b.ok and b.cells[-1] == a.cells[-1]
        # clearance as the cost map sees it: beyond its inflation radius every cell is equally free
        ca = np.mean([min(cg.dist[c], cg.inflation_m) for c in a.cells])
        cb = np.mean([min(cg.dist[c], cg.inflation_m) for c in b.cells])
        better += cb >= ca - 1e-9
        assert b.length_m <= 1.6 * a.length_m + 0.5  # a detour for clearance, not a tour of the room
    assert better >= 8


def test_shortcuts_stay_out_of_high_cost_cells(any_scene):
    g = build_occupancy(any_scene)
    cg = CostGrid.from_grid(g)
    rng = np.random.default_rng(2)
    free = np.argwhere(g.cells == 0)
    for c in free[rng.choice(len(free), 8, replace=False)]:
        p = plan_on_cost(cg, any_scene.robot_start[:2], g.to_world(tuple(int(v) for v in c)))
        if not p.ok:
            continue
        short = shorten_on_cost(p.cells, cg)
        assert short[0] == p.cells[0] and short[-1] == p.cells[-1]
        idx = [p.cells.index(s) for s in short]
        for (ka, a), (kb, b) in zip(zip(idx, short), zip(idx[1:], short[1:])):
            worst_path = max(int(cg.cost[q]) for q in p.cells[ka + 1:kb + 1])
            for q in segment_cells(a, b):
                if q != a:
                    assert cg.cost[q] < INSCRIBED and cg.cost[q] <= max(128, worst_path)


def supercover(a, b) -> set:
    """The cells a segment between cell centres touches, written out independently (a scalar
    walk at quarter-cell steps, both neighbours at exact boundary crossings)."""
    (i0, j0), (i1, j1) = a, b
    di, dj = i1 - i0, j1 - j0
    n = max(abs(di), abs(dj))
    if n == 0:
        return {(i0, j0)}
    cells = set()
    for k in range(4 * n + 1):
        t = k / (4 * n)
        fi, fj = i0 + 0.5 + di * t, j0 + 0.5 + dj * t
        ci, cj = math.floor(fi), math.floor(fj)
        cells.add((ci, cj))
        if abs(fi - round(fi)) < 1e-9:
            cells.add((round(fi) - 1, cj))
        if abs(fj - round(fj)) < 1e-9:
            cells.add((ci, round(fj) - 1))
    return cells


def test_segment_samples_touch_exactly_the_supercover_cells():
    rng = np.random.default_rng(5)
    for _ in range(500):
        a, b = tuple(int(v) for v in rng.integers(0, 30, 2)), tuple(int(v) for v in rng.integers(0, 30, 2))
        (ci, cj), (ei, ej) = segment_samples(a, b)
        got = set(zip(ci.tolist(), cj.tolist())) | set(zip(ei.tolist(), ej.tolist()))
        assert got == supercover(a, b), (a, b)
        assert segment_cells(a, b) == sorted(got)


def _objective(cells, cg, samples=None):
    """length x (1 + penalty * cost / 252) of a polyline through cell centres, in cells: grid
    steps as A* sums them, or a straight segment integrated on fine samples."""
    total = 0.0
    for a, b in zip(cells, cells[1:]):
        n = samples or 1
        for k in range(n):
            t0, t1 = k / n, (k + 1) / n
            p0 = (a[0] + (b[0] - a[0]) * t0 + 0.5, a[1] + (b[1] - a[1]) * t0 + 0.5)
            p1 = (a[0] + (b[0] - a[0]) * t1 + 0.5, a[1] + (b[1] - a[1]) * t1 + 0.5)
            f0, f1 = (1 + DEFAULT_SETTINGS.cost_penalty * cg.cost[int(p[0]), int(p[1])] / 252 for p in (p0, p1))
            total += math.dist(p0, p1) * 0.5 * (f0 + f1)
    return total


def test_any_angle_shortening_straightens_a_grid_path_in_open_space():
    z = np.zeros((60, 60), np.uint8)
    g = OccupancyGrid(z, z, 0.05, (0.0, 0.0), 0.45)
    cg = CostGrid.from_grid(g)
    path = cost_a_star(cg, (5, 5), (50, 30))  # 45 x 25 cells: 25 diagonal and 20 straight steps
    assert len(path) == 46
    assert shorten_any_angle(path, cg) == [(5, 5), (50, 30)]
    # the look-ahead rule keeps the grid path's bend: longer than the straight line
    la = shorten_lookahead(path, cg)
    length = lambda cells: sum(math.dist(a, b) for a, b in zip(cells, cells[1:]))
    assert length(la) > 1.02 * math.dist((5, 5), (50, 30))


def test_any_angle_shortcuts_keep_out_of_high_cost_cells_and_never_cost_more(any_scene):
    g = build_occupancy(any_scene)
    cg = CostGrid.from_grid(g)
    rng = np.random.default_rng(3)
    free = np.argwhere(cg.cost < 100)
    shorter = 0
    for c in free[rng.choice(len(free), 10, replace=False)]:
        p = plan_on_cost(cg, any_scene.robot_start[:2], g.to_world(tuple(int(v) for v in c)))
        if not p.ok or len(p.cells) < 3:
            continue
        short = shorten_any_angle(p.cells, cg)
        assert short[0] == p.cells[0] and short[-1] == p.cells[-1]
        idx = [p.cells.index(s) for s in short]
        assert idx == sorted(idx)
        for (ka, a), (kb, b) in zip(zip(idx, short), zip(idx[1:], short[1:])):
            replaced = p.cells[ka:kb + 1]
            worst_path = max(int(cg.cost[q]) for q in replaced[1:])
            for q in segment_cells(a, b):
                if q != a:
                    assert cg.cost[q] < INSCRIBED and cg.cost[q] <= max(128, worst_path)
            if kb - ka > 10:  # beyond the look-ahead window: no worse in the planner's objective
                assert _objective([a, b], cg, samples=4 * max(abs(b[0] - a[0]), abs(b[1] - a[1]))) \
                    <= _objective(replaced, cg) + 1e-6
        la = shorten_lookahead(p.cells, cg)
        length = lambda cells: sum(math.dist(u, v) for u, v in zip(cells, cells[1:]))
        shorter += length(short) < length(la) - 1e-9
    assert shorter >= 3


def _any_angle_one_by_one(path, cg, lookahead=10, max_cost=128, cost_penalty=2.0):
    """shorten_any_angle as it was written before issue #23 (one shortcut tested at a time), kept
    here as the reference the batched version must equal."""
    if len(path) <= 2:
        return list(path)
    cost = cg.cost
    rows, cols = cost.shape
    P = np.asarray(path, dtype=np.int64)
    pc = cost[P[:, 0], P[:, 1]].astype(np.int64)
    mult = 1.0 + cost_penalty * pc / (INSCRIBED - 1)
    step = np.hypot(*np.diff(P, axis=0).T)
    objective = np.concatenate([[0.0], np.cumsum(step * 0.5 * (mult[:-1] + mult[1:]))])

    def ok(k, m, limit):
        (ci, cj), (ei, ej) = segment_samples(path[k], path[m])
        ii, jj = np.concatenate([ci[1:], ei]), np.concatenate([cj[1:], ej])
        keep = (ii != path[k][0]) | (jj != path[k][1])
        ii, jj = ii[keep], jj[keep]
        if ii.size and (ii.min() < 0 or jj.min() < 0 or ii.max() >= rows or jj.max() >= cols):
            return False
        c = cost[ii, jj]
        if c.size and (c.max() >= INSCRIBED or c.max() > limit):
            return False
        if m - k <= lookahead:
            return True
        f = 1.0 + cost_penalty * cost[ci, cj] / (INSCRIBED - 1)
        seg = math.hypot(path[m][0] - path[k][0], path[m][1] - path[k][1]) * (f.sum() - 0.5 * (f[0] + f[-1])) / (f.size - 1)
        return seg <= objective[m] - objective[k] + 1e-9

    out = [tuple(path[0])]
    k, last = 0, len(path) - 1
    while k < last:
        nxt, m = k + 1, k + 1
        w = int(pc[m])
        while m < last:
            m += 1
            w = max(w, int(pc[m]))
            if ok(k, m, max(max_cost, w)):
                nxt = m
            elif m - nxt > 2 * lookahead:
                break
        out.append(tuple(path[nxt]))
        k = nxt
    return out


def test_any_angle_shortening_equals_the_one_by_one_test(any_scene):
    """The batched shortcut test (issue #23) keeps exactly the waypoints the one-by-one test kept:
    real plans on every scene, and random walks that leave the map and cross furniture."""
    g = build_occupancy(any_scene)
    cg = CostGrid.from_grid(g)
    rng = np.random.default_rng(23)
    free = np.argwhere(cg.cost < 200)
    n = 0
    for c in free[rng.choice(len(free), 25, replace=False)]:
        p = plan_on_cost(cg, any_scene.robot_start[:2], g.to_world(tuple(int(v) for v in c)))
        if p.ok and len(p.cells) >= 3:
            assert shorten_any_angle(p.cells, cg) == _any_angle_one_by_one(p.cells, cg)
            n += 1
    assert n >= 10
    rows, cols = cg.shape
    moves = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    for _ in range(40):
        cell = (int(rng.integers(0, rows)), int(rng.integers(0, cols)))
        walk = [cell]
        for _ in range(int(rng.integers(3, 120))):
            d = moves[int(rng.integers(0, 8))]
            walk.append((walk[-1][0] + d[0], walk[-1][1] + d[1]))
        walk = [(min(max(i, 0), rows - 1), min(max(j, 0), cols - 1)) for i, j in walk]
        for la, mc in ((10, 128), (3, 200), (1, 0)):
            assert shorten_any_angle(walk, cg, la, mc) == _any_angle_one_by_one(walk, cg, la, mc)


def test_planner_names():
    assert check_planner(None) == "robust" and check_planner(" Paper ") == "paper"
    with pytest.raises(UserError, match="unknown planner"):
        check_planner("nav2")


def test_plan_and_shorten_paper_is_the_paper_pipeline(any_scene):
    from llmnav_local.robotics.shortcut import shorten_path

    g = build_occupancy(any_scene)
    goal = g.to_world(tuple(int(v) for v in np.argwhere(g.cells == 0)[-1]))
    p, cells = plan_and_shorten(g, any_scene.robot_start[:2], goal, planner="paper")
    ref = plan(g, any_scene.robot_start[:2], goal)
    assert p.cells == ref.cells and cells == shorten_path(ref.cells, g.cells)


def test_cached_trees_answer_as_a_fresh_search_would(any_scene):
    """The search keeps a shortest-path tree per start (costgrid._SearchCache): its paths cost what
    A*'s cost, and no answer depends on which goals were asked before (bench records do not
    depend on the worker count or the job order)."""
    from llmnav_local.robotics import costgrid
    from llmnav_local.robotics.astar import grid_search

    cg = CostGrid.from_grid(build_occupancy(any_scene))
    rows, cols = cg.shape
    flat = cg.cost.ravel()
    mult = (1.0 + costgrid.DEFAULT_SETTINGS.cost_penalty * flat.astype(float) / (INSCRIBED - 1)).tolist()
    occ = (flat >= INSCRIBED).tobytes()
    free = [tuple(int(v) for v in c) for c in np.argwhere(cg.cost < INSCRIBED)]
    rng = np.random.default_rng(1)
    start = free[rng.integers(len(free))]
    goals = [free[k] for k in rng.integers(len(free), size=12)]

    def cost(p):
        return sum(math.hypot(a[0] - b[0], a[1] - b[1]) * 0.5 * (mult[a[0] * cols + a[1]] + mult[b[0] * cols + b[1]])
                   for a, b in zip(p, p[1:]))

    costgrid._CACHE = costgrid._SearchCache()
    forward = [cost_a_star(cg, start, g) for g in goals]
    costgrid._CACHE = costgrid._SearchCache()
    backward = [cost_a_star(cg, start, g) for g in reversed(goals)][::-1]
    assert forward == backward
    for g, p in zip(goals, forward):
        a = grid_search(occ, rows, cols, start, g, mult)
        assert bool(p) == bool(a)
        if p:
            assert p[0] == start and p[-1] == g
            assert cost(p) == pytest.approx(cost(a), rel=1e-9)
    # a changed map is another key: marking an obstacle on the path gives a path around it
    mid = forward[0][len(forward[0]) // 2] if len(forward[0]) > 4 else None
    if mid is not None:
        cg.mark_lethal([cg.to_world(mid)])
        again = cost_a_star(cg, start, goals[0])
        assert mid not in again


def test_planner_settings_travel_with_the_cost_grid(any_scene):
    """A CostGrid carries its PlannerSettings; the search and shortening read them from there."""
    from llmnav_local.robotics.costgrid import PlannerSettings
    from llmnav_local.robotics.planners import cost_grid_of

    g = build_occupancy(any_scene)
    wide = PlannerSettings(inflation_radius_m=1.5)
    assert cost_grid_of(g) is cost_grid_of(g) and cost_grid_of(g, wide) is not cost_grid_of(g)
    assert cost_grid_of(g, wide).settings == wide and cost_grid_of(g, wide).inflation_m == 1.5
    assert int((cost_grid_of(g, wide).cost > 0).sum()) > int((cost_grid_of(g).cost > 0).sum())
    look = CostGrid.from_grid(g, settings=PlannerSettings(shortening="lookahead"))
    path = [(5, c) for c in range(5, 30)]
    assert shorten_on_cost(path, look) == shorten_lookahead(path, look)
    with pytest.raises(ValueError, match="shortening"):
        PlannerSettings(shortening="theta*")
