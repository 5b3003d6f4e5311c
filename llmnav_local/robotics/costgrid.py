"""The `robust` planner's map, search and shortening: Nav2's inflation cost on a grid.

Cost of a cell from its distance d [m] (cell centre to the nearest lethal cell centre), as
Nav2's inflation layer computes it (nav2_costmap_2d InflationLayer::computeCost):

    d == 0                      -> LETHAL (254)
    d <= inscribed_radius       -> INSCRIBED (253)
    d <= inflation_radius       -> int((253 - 1) * exp(-cost_scaling_factor * (d - inscribed_radius)))
    farther                     -> 0

Cells of cost >= INSCRIBED are not traversable (the robot's disc would overlap an obstacle);
the rest cost more the closer they are, so A* keeps clearance where the room allows it and
squeezes through where it must. Step cost (as Nav2's Smac 2-D planner): step length times
(1 + cost_penalty * cost / 252), so the octile distance stays an admissible heuristic.

The inscribed radius defaults to the paper's 0.45 m (the same free space the benchmark's
reference planner and "reachable" use); the decay reaches out to 1.0 m with a scaling factor
of 3.0, chosen from the measured turning swing of the Husky (control.MEASURED): at the 0.65 m
half-width-plus-bumper radius the cost is still ~138, at the ~1.0 m swept by a quarter turn
in place ~48, so paths hold about a turning radius off furniture when there is room.

Shortening (`shorten_on_cost`): any-angle string pulling (`shorten_any_angle`) that keeps a
straight shortcut only when it enters no cell above shortcut_max_cost (or above the worst cell
of the path it replaces) and, beyond `lookahead` cells, when it is no worse than the
replaced path in the search's own objective. The earlier rule, a 10-cell look-ahead, is
`shorten_lookahead` (PlannerSettings.shortening = "lookahead" brings it back).
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from llmnav_local.robotics.astar import Plan, plan, search_tree, tree_path
from llmnav_local.robotics.costs import FREE, INSCRIBED, LETHAL  # noqa: F401  (other modules import them from here)
from llmnav_local.robotics.doorway_lines import through_doorways
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, OccupancyGrid
from llmnav_local.robotics.shortcut import segment_cells


@dataclass(frozen=True)
class PlannerSettings:
    """The robust planner's settings (bench `--set PLANNER.name=value`); a CostGrid carries the
    ones it was built with, and its search and shortening read them from there."""

    cost_scaling_factor: float = 3.0  # [1/m]
    inflation_radius_m: float = 1.0  # [m] cost is 0 beyond this distance
    cost_penalty: float = 2.0  # Smac 2-D's cost_penalty
    shortcut_max_cost: int = 128  # a shortcut may not enter cells above this (or above the path's own worst)
    robust_lookahead: int = 10  # waypoints looked ahead when shortening
    shortening: str = "any-angle"  # or "lookahead": the paper's 5-step look-ahead shortening (docs/results.md compares them)

    def __post_init__(self):
        if self.shortening not in ("any-angle", "lookahead"):
            raise ValueError(f"shortening must be any-angle or lookahead, not {self.shortening!r}")


DEFAULT_SETTINGS = PlannerSettings()


def inflation_cost(distance_m, inscribed_radius_m: float = DEFAULT_INFLATION_M,
                   cost_scaling_factor: float = DEFAULT_SETTINGS.cost_scaling_factor,
                   inflation_radius_m: float = DEFAULT_SETTINGS.inflation_radius_m):
    """Nav2's inflation cost of a distance [m] (scalar or array) -> uint8 cost(s)."""
    d = np.asarray(distance_m, dtype=float)
    decay = (INSCRIBED - 1) * np.exp(-cost_scaling_factor * (d - inscribed_radius_m))
    cost = np.where(d <= 0, LETHAL, np.where(d <= inscribed_radius_m + 1e-9, INSCRIBED,
                                            np.where(d <= inflation_radius_m + 1e-9, np.floor(decay), FREE)))
    cost = cost.astype(np.uint8)
    return cost if cost.ndim else int(cost)


def distance_field(lethal: np.ndarray, resolution: float, max_m: float) -> np.ndarray:
    """Euclidean distance [m] from each cell centre to the nearest lethal cell centre, capped at max_m + 1 cell."""
    rows, cols = lethal.shape
    r = int(math.ceil(max_m / resolution)) + 1
    cap = (r + 1) * resolution
    dist = np.where(lethal.astype(bool), 0.0, cap)
    occ = lethal.astype(bool)
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            dd = math.hypot(di, dj) * resolution
            if dd == 0 or dd > cap:
                continue
            src = occ[max(0, -di):rows - max(0, di), max(0, -dj):cols - max(0, dj)]
            view = dist[max(0, di):rows - max(0, -di), max(0, dj):cols - max(0, -dj)]
            np.minimum(view, np.where(src, dd, cap), out=view)
    return dist


@dataclass
class CostGrid:
    """Nav2-style cost map over an occupancy grid's lethal cells."""

    cost: np.ndarray  # uint8 (rows, cols)
    dist: np.ndarray  # float [m] to the nearest lethal cell (capped)
    base: OccupancyGrid  # the grid it was built from (resolution, origin, lethal)
    inscribed_m: float
    inflation_m: float
    scaling: float
    settings: PlannerSettings = DEFAULT_SETTINGS  # what its search and shortening read

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, inscribed_m: float | None = None, inflation_m: float | None = None,
                  scaling: float | None = None, settings: PlannerSettings | None = None) -> "CostGrid":
        settings = settings or DEFAULT_SETTINGS
        inflation_m = settings.inflation_radius_m if inflation_m is None else inflation_m
        scaling = settings.cost_scaling_factor if scaling is None else scaling
        inscribed = grid.inflation_m if inscribed_m is None else inscribed_m
        inflation_m = max(inflation_m, inscribed)
        dist = distance_field(grid.lethal, grid.resolution, inflation_m)
        cg = cls(np.zeros(0, np.uint8), dist, grid, inscribed, inflation_m, scaling, settings)
        cg.cost = cg._costs(dist, grid.doorway)
        return cg

    def _costs(self, dist: np.ndarray, doorway: np.ndarray | None) -> np.ndarray:
        """Costs of distances [m]; in a doorway's cells (`doorway` True) with the grid's narrower inscribed radius."""
        cost = inflation_cost(dist, self.inscribed_m, self.scaling, self.inflation_m)
        if doorway is not None and doorway.any():
            narrow = min(self.inscribed_m, self.base.doorway_inflation_m)
            cost = np.where(doorway, inflation_cost(dist, narrow, self.scaling, self.inflation_m), cost).astype(np.uint8)
        return cost

    @property
    def resolution(self) -> float:
        return self.base.resolution

    @property
    def shape(self):
        return self.cost.shape

    @property
    def blocked(self) -> np.ndarray:
        """Cells the robot's centre may not enter (cost >= INSCRIBED), as uint8 0/1."""
        return (self.cost >= INSCRIBED).astype(np.uint8)

    def to_cell(self, pos):
        return self.base.to_cell(pos)

    def to_world(self, cell):
        return self.base.to_world(cell)

    def in_bounds(self, cell) -> bool:
        return self.base.in_bounds(cell)

    def cost_at(self, xy) -> int:
        c = self.to_cell(xy)
        return int(self.cost[c]) if self.in_bounds(c) else LETHAL

    def mark_lethal(self, points) -> int:
        """Add obstacle points [m] seen by a sensor: their cells become lethal, costs re-inflated
        around them (never lowered). Returns how many cells were new."""
        res = self.resolution
        r = int(math.ceil(self.inflation_m / res))
        new = 0
        rows, cols = self.cost.shape
        for p in points:
            ci, cj = self.to_cell(p)
            if not (0 <= ci < rows and 0 <= cj < cols) or self.cost[ci, cj] == LETHAL:
                continue
            new += 1
            i0, i1, j0, j1 = max(0, ci - r), min(rows, ci + r + 1), max(0, cj - r), min(cols, cj + r + 1)
            I, J = np.mgrid[i0:i1, j0:j1]
            d = np.hypot(I - ci, J - cj) * res
            sub = self.dist[i0:i1, j0:j1]
            np.minimum(sub, d, out=sub)
            door = None if self.base.doorway is None else self.base.doorway[i0:i1, j0:j1]
            self.cost[i0:i1, j0:j1] = self._costs(sub, door)
        return new


class _SearchCache:
    """What the cost-aware search reuses while a cost map does not change: its blocked bytes and
    step multipliers, and the shortest-path tree (Dijkstra) of each start it was asked from.

    Keyed by the cost array's bytes (a CRC), so a trial's copy of the map shares the trees of the
    map it was copied from until the range scan marks something on it. Every answer comes from a
    tree, cached or new, so it never depends on what was asked before (the bench's records stay
    the same for any worker count and order). A tree costs 50-270 ms on the bundled scenes, an
    A* 20-35 ms; the bench asks 60+ goals from each start. Paths equal A*'s in cost (both
    optimal); among equal-cost paths the tree's may be another."""

    TREES = 24  # trees kept (a 32k-cell grid: ~0.3 MB each)

    def __init__(self):
        self.inputs: dict = {}
        self.trees: dict = {}

    def search(self, cg: "CostGrid", start, goal, cost_penalty: float) -> list[tuple[int, int]]:
        rows, cols = cg.shape
        key = (cg.shape, zlib.crc32(cg.cost.tobytes()), cost_penalty)
        inputs = self.inputs.get(key)
        if inputs is None:
            if len(self.inputs) >= 4:
                self.inputs.pop(next(iter(self.inputs)))
            flat = cg.cost.ravel()
            mult = (1.0 + cost_penalty * flat.astype(float) / (INSCRIBED - 1)).tolist()
            inputs = self.inputs[key] = ((flat >= INSCRIBED).tobytes(), mult)
        occ, mult = inputs
        tkey = (key, start)
        tree = self.trees.get(tkey)
        if tree is None:
            if len(self.trees) >= self.TREES:
                self.trees.pop(next(iter(self.trees)))
            tree = self.trees[tkey] = search_tree(occ, rows, cols, start, mult)
        return tree_path(tree, cols, start, goal)


_CACHE = _SearchCache()


def cost_a_star(cg: CostGrid, start, goal, cost_penalty: float | None = None) -> list[tuple[int, int]]:
    """An optimal path minimising length x (1 + penalty * cost / 252) over cells of cost < INSCRIBED
    (A*, or the cached shortest-path tree of a start planned from before: _SearchCache).

    `start` may be blocked (the robot brushed furniture); the goal must not be. No corner cutting:
    a diagonal move needs both orthogonal neighbours traversable.
    """
    start, goal = (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))
    if not cg.in_bounds(goal) or cg.cost[goal] >= INSCRIBED:
        return []
    if start == goal:
        return [start]
    return _CACHE.search(cg, start, goal, cg.settings.cost_penalty if cost_penalty is None else cost_penalty)


def shorten_on_cost(path, cg: CostGrid, lookahead: int | None = None,
                    max_cost: int | None = None) -> list[tuple[int, int]]:
    """The robust planner's shortening (the grid's settings.shortening picks which): "any-angle"
    (default) or the look-ahead one ("lookahead", `shorten_lookahead`). Unset arguments take the
    grid's settings. In a home, each doorway a segment crosses is then lined up (`through_doorways`)."""
    def shorten(cells):
        if cg.settings.shortening == "lookahead":
            return shorten_lookahead(cells, cg, lookahead, max_cost)
        return shorten_any_angle(cells, cg, lookahead, max_cost)

    if not cg.base.doorways:
        return shorten(path)
    out: list = []
    for kind, cells in through_doorways(path, cg):
        for c in (shorten(cells) if kind == "free" else cells):
            if not out or tuple(c) != out[-1]:
                out.append(tuple(c))
    return out


def _settings(cg: CostGrid, lookahead, max_cost, cost_penalty):
    s = cg.settings
    return (s.robust_lookahead if lookahead is None else lookahead, s.shortcut_max_cost if max_cost is None else max_cost,
            s.cost_penalty if cost_penalty is None else cost_penalty)


def shorten_any_angle(path, cg: CostGrid, lookahead: int | None = None, max_cost: int | None = None,
                      cost_penalty: float | None = None) -> list[tuple[int, int]]:
    """Any-angle shortening on the cost map (string pulling, in the spirit of Theta*).

    An 8-direction grid path is up to 8 % longer than the straight line it stands for, and a
    look-ahead of a few cells only straightens it piece by piece. Here, from each kept cell, the
    farthest later path cell is taken to which the straight segment
      - crosses only traversable cells, none costing more than max(max_cost, the worst cell of
        the path it replaces) (the look-ahead rule), and
      - is no worse in the planner's own objective: its integral of (1 + penalty * cost / 252)
        along its length is at most that of the path it replaces (as A* summed it).
    So a shortcut is kept where it is shorter without coming closer to furniture than the
    optimal path found worth it; within `lookahead` cells the look-ahead rule alone suffices
    (as before). The scan stops 2 x lookahead cells after the last shortcut kept.
    """
    if len(path) <= 2:
        return list(path)
    lookahead, max_cost, cost_penalty = _settings(cg, lookahead, max_cost, cost_penalty)
    cost = cg.cost
    P = np.asarray(path, dtype=np.int64)
    pc = cost[P[:, 0], P[:, 1]].astype(np.int64)
    mult = 1.0 + cost_penalty * pc / (INSCRIBED - 1)
    step = np.hypot(*np.diff(P, axis=0).T)
    objective = np.concatenate([[0.0], np.cumsum(step * 0.5 * (mult[:-1] + mult[1:]))])

    out = [tuple(path[0])]
    k, last = 0, len(path) - 1
    while k < last:
        nxt, m = k + 1, k + 1
        worst = np.maximum.accumulate(pc[k + 1:])  # worst[m - k - 1]: the worst cell of path[k+1..m]
        block = _FIRST_BLOCK
        stop = False
        while m < last and not stop:
            ms = np.arange(m + 1, min(last, m + block) + 1)
            limits = np.maximum(max_cost, worst[ms - k - 1])
            oks = _shortcuts_ok(P, k, ms, limits, cost, lookahead, cost_penalty, objective)
            for m, good in zip(ms.tolist(), oks.tolist()):
                if good:
                    nxt = m
                elif m - nxt > 2 * lookahead:
                    stop = True
                    break
            block = min(2 * block, _MAX_BLOCK)
        out.append(tuple(path[nxt]))
        k = nxt
    return out


_FIRST_BLOCK, _MAX_BLOCK = 24, 96  # shortcuts tried at once from a kept cell (24, 48, 96, 96, ...): past 2 x lookahead + 2 a miss may stop the scan


def _shortcuts_ok(P: np.ndarray, k: int, ms: np.ndarray, limits: np.ndarray, cost: np.ndarray, lookahead: int,
                  cost_penalty: float, objective: np.ndarray) -> np.ndarray:
    """shorten_any_angle's test of the shortcuts P[k] -> P[m] for every m of `ms` at once: the
    same samples as shortcut.segment_samples (the same float operations, element by element),
    the same cells, and the objective's integral summed per shortcut by numpy's own sum of
    that shortcut's samples, so every answer equals the one-by-one test's."""
    rows, cols = cost.shape
    i0, j0 = int(P[k, 0]), int(P[k, 1])
    di, dj = P[ms, 0] - i0, P[ms, 1] - j0
    steps = 4 * np.maximum(np.maximum(np.abs(di), np.abs(dj)), 1)
    n = steps + 1  # samples per shortcut
    first = np.concatenate([[0], np.cumsum(n)[:-1]])  # where each shortcut's samples start
    seg = np.repeat(np.arange(ms.size), n)
    idx = np.arange(int(n.sum())) - first[seg]
    t = idx / steps[seg]
    fi, fj = (i0 + 0.5) + di[seg] * t, (j0 + 0.5) + dj[seg] * t
    ci, cj = np.floor(fi).astype(np.int64), np.floor(fj).astype(np.int64)
    ri, rj = np.round(fi), np.round(fj)
    on_i, on_j = np.abs(fi - ri) < 1e-9, np.abs(fj - rj) < 1e-9
    # the cells each shortcut enters: its samples but the first (its start), and the extra cells
    # where it runs along a cell boundary; none counts that is the start cell itself
    later = idx > 0
    ii = np.concatenate([ci[later], ri[on_i].astype(np.int64) - 1, ci[on_j]])
    jj = np.concatenate([cj[later], cj[on_i], rj[on_j].astype(np.int64) - 1])
    owner = np.concatenate([seg[later], seg[on_i], seg[on_j]])
    keep = (ii != i0) | (jj != j0)
    ii, jj, owner = ii[keep], jj[keep], owner[keep]
    inside = (ii >= 0) & (jj >= 0) & (ii < rows) & (jj < cols)
    c = np.where(inside, cost[np.clip(ii, 0, rows - 1), np.clip(jj, 0, cols - 1)], 0).astype(np.int64)
    bad = np.zeros(ms.size, dtype=bool)
    bad[owner[~inside]] = True
    most = np.full(ms.size, -1, dtype=np.int64)
    np.maximum.at(most, owner, c)
    ok = ~bad & (most < INSCRIBED) & (most <= limits)
    far = ok & (ms - k > lookahead)
    if far.any():
        f = 1.0 + cost_penalty * cost[np.clip(ci, 0, rows - 1), np.clip(cj, 0, cols - 1)] / (INSCRIBED - 1)
        ends = first + n
        bound = objective[ms] - objective[k] + 1e-9
        # each shortcut's integral from running sums first (off by far less than _SUM_BAND from
        # numpy's sum of its samples); only a shortcut that close to its bound is summed again as
        # the one-by-one test summed it, so every answer is that test's
        run = np.concatenate([[0.0], np.cumsum(f)])
        quick = np.hypot(di, dj) * (run[ends] - run[first] - 0.5 * (f[first] + f[ends - 1])) / (n - 1)
        ok &= ~far | (quick <= bound + _SUM_BAND)
        for s in np.flatnonzero(far & ok & (quick > bound - _SUM_BAND)).tolist():
            fs = f[first[s]:ends[s]]
            length = math.hypot(int(di[s]), int(dj[s])) * (fs.sum() - 0.5 * (fs[0] + fs[-1])) / (fs.size - 1)
            ok[s] = length <= bound[s]
    return ok


_SUM_BAND = 1e-5  # [cells] a block's running sums (<= 96 shortcuts, ~10^5 samples of 1..3) are off by < 1e-6


def shorten_lookahead(path, cg: CostGrid, lookahead: int | None = None,
                      max_cost: int | None = None) -> list[tuple[int, int]]:
    """Look-ahead shortening that keeps a shortcut only when it stays out of high-cost cells:
    every cell it crosses must cost at most max(max_cost, the worst cell of the path it replaces)."""
    if len(path) <= 2:
        return list(path)
    lookahead, max_cost, _ = _settings(cg, lookahead, max_cost, None)
    out = [path[0]]
    k, last = 0, len(path) - 1
    cost = cg.cost
    rows, cols = cost.shape
    while k < last:
        nxt = k + 1
        for m in range(min(k + lookahead, last), k + 1, -1):
            limit = max(max_cost, max(int(cost[c]) for c in path[k + 1:m + 1]))
            ok = True
            for c in segment_cells(path[k], path[m]):
                if c == tuple(path[k]):
                    continue
                if not (0 <= c[0] < rows and 0 <= c[1] < cols) or cost[c] >= INSCRIBED or cost[c] > limit:
                    ok = False
                    break
            if ok:
                nxt = m
                break
        out.append(path[nxt])
        k = nxt
    return out


def plan_on_cost(cg: CostGrid, start_xy, goal_xy=None, goal_distance=None) -> Plan:
    """`astar.plan` on the cost grid: same goal snapping and start escape, cost-aware search."""
    return plan(cg.base, start_xy, goal_xy, goal_distance, blocked=cg.blocked,
                search=lambda start, goal: cost_a_star(cg, start, goal))