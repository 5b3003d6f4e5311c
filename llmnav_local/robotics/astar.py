"""8-directional A* on an occupancy grid (the paper's Algorithm 1), plus goal and start handling.

Moves cost 1 (orthogonal) and sqrt(2) (diagonal); a diagonal move is dropped when either
adjacent orthogonal cell is occupied (no corner cutting). The octile distance is admissible and
consistent for exactly this move set, so the returned paths are optimal.

Reference: Hart, Nilsson, Raphael (1968), "A Formal Basis for the Heuristic Determination of
Minimum Cost Paths".
"""
from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.grid import reachable_mask as grid_reachable_mask

SQRT2 = math.sqrt(2.0)
# (di, dj, cost); the diagonal entries carry the two orthogonal cells they must not cut.
_MOVES = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
          (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2)]


def octile(a, b) -> float:
    """Octile distance between cells: exact cost of an obstacle-free 8-connected path."""
    di, dj = abs(a[0] - b[0]), abs(a[1] - b[1])
    return (SQRT2 - 1.0) * min(di, dj) + max(di, dj)


def get_neighbors(cell, cells: np.ndarray) -> list[tuple[tuple[int, int], float]]:
    """Free 8-neighbours of `cell` with their move cost, without corner cutting."""
    rows, cols = cells.shape
    i, j = cell
    out = []
    for di, dj, cost in _MOVES:
        ni, nj = i + di, j + dj
        if not (0 <= ni < rows and 0 <= nj < cols) or cells[ni, nj]:
            continue
        if di and dj and (cells[i + di, j] or cells[i, j + dj]):
            continue
        out.append(((ni, nj), cost))
    return out


def a_star(cells: np.ndarray, start, goal) -> list[tuple[int, int]]:
    """Optimal cell path from `start` to `goal` (both included), or [] when unreachable.

    `start` itself may be occupied (the robot brushed a wall); every other cell must be free.
    Works on flat indices over a bytes copy of the grid: ~10x faster than numpy indexing per cell.
    """
    rows, cols = cells.shape
    start, goal = (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))
    if not (0 <= goal[0] < rows and 0 <= goal[1] < cols) or cells[goal]:
        return []
    if start == goal:
        return [start]
    return grid_search(cells.astype(np.uint8).tobytes(), rows, cols, start, goal)


def grid_search(occ: bytes, rows: int, cols: int, start: tuple[int, int], goal: tuple[int, int],
                mult: list[float] | None = None) -> list[tuple[int, int]]:
    """8-connected A* over flat cell indices (`occ[i]` non-zero: blocked; no corner cutting).

    A step costs 1 or sqrt(2), times the mean of its two cells' `mult` when given (a cost grid's
    multipliers, each >= 1, so the octile heuristic stays admissible). [] when unreachable.
    """
    s, g = start[0] * cols + start[1], goal[0] * cols + goal[1]
    gi, gj = goal
    g_cost = {s: 0.0}
    parent: dict[int, int] = {}
    open_heap = [(octile(start, goal), 0.0, s)]
    closed = set()
    k = SQRT2 - 1.0
    while open_heap:
        _, gu, u = heapq.heappop(open_heap)
        if u == g:
            path = [u]
            while u in parent:
                u = parent[u]
                path.append(u)
            return [(p // cols, p % cols) for p in reversed(path)]
        if u in closed:
            continue
        closed.add(u)
        ui, uj = divmod(u, cols)
        for di, dj, cost in _MOVES:
            vi, vj = ui + di, uj + dj
            if vi < 0 or vi >= rows or vj < 0 or vj >= cols:
                continue
            v = vi * cols + vj
            if occ[v] or v in closed:
                continue
            if di and dj and (occ[u + di * cols] or occ[u + dj]):
                continue
            tentative = gu + (cost if mult is None else cost * 0.5 * (mult[u] + mult[v]))
            if tentative < g_cost.get(v, math.inf):
                g_cost[v] = tentative
                parent[v] = u
                a, b = abs(vi - gi), abs(vj - gj)
                h = k * a + b if a < b else k * b + a
                heapq.heappush(open_heap, (tentative + h, tentative, v))
    return []


def search_tree(occ: bytes, rows: int, cols: int, start: tuple[int, int],
                mult: list[float] | None = None) -> list[int]:
    """Dijkstra from `start` over the whole grid, with `grid_search`'s moves and costs: the parent
    of every reached flat index (-1: the start or unreached). One tree answers every goal from
    that start with an optimal path (`tree_path`); the benchmark plans 60+ goals per start."""
    n = rows * cols
    s = start[0] * cols + start[1]
    dist = [math.inf] * n
    parent = [-1] * n
    done = bytearray(n)
    dist[s] = 0.0
    heap = [(0.0, s)]
    moves = [(di, dj, di * cols + dj, cost) for di, dj, cost in _MOVES]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        du, u = pop(heap)
        if done[u]:
            continue
        done[u] = 1
        ui, uj = divmod(u, cols)
        mu = 1.0 if mult is None else mult[u]
        for di, dj, dv, cost in moves:
            vi, vj = ui + di, uj + dj
            if vi < 0 or vi >= rows or vj < 0 or vj >= cols:
                continue
            v = u + dv
            if occ[v] or done[v]:
                continue
            if di and dj and (occ[u + di * cols] or occ[u + dj]):
                continue
            alt = du + (cost if mult is None else cost * 0.5 * (mu + mult[v]))
            if alt < dist[v]:
                dist[v] = alt
                parent[v] = u
                push(heap, (alt, v))
    return parent


def tree_path(parent: list[int], cols: int, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """The cell path start -> goal in a `search_tree`, or [] when the goal was not reached."""
    s, u = start[0] * cols + start[1], goal[0] * cols + goal[1]
    path = [u]
    while u != s:
        u = parent[u]
        if u < 0:
            return []
        path.append(u)
    return [(p // cols, p % cols) for p in reversed(path)]


def path_cost(path) -> float:
    """Cost of a cell path in cells (1 per orthogonal, sqrt(2) per diagonal step)."""
    return sum(SQRT2 if (a[0] != b[0] and a[1] != b[1]) else 1.0 for a, b in zip(path, path[1:]))


def reachable_mask(cells: np.ndarray, start) -> np.ndarray:
    """Free cells connected to `start` (grid.reachable_mask: region labels cached per grid)."""
    return grid_reachable_mask(cells, start)


def escape_start(cells: np.ndarray, start, max_cells: int = 40) -> list[tuple[int, int]]:
    """Shortest 4-connected route from an occupied start to the nearest free cell.

    A robot that brushed furniture stands inside the inflation; planning from there must still
    work (a trap Nav2's bug tracker describes, navigation2#5685). Returns [] if no free cell lies within `max_cells`.
    """
    rows, cols = cells.shape
    start = (int(start[0]), int(start[1]))
    parent = {start: None}
    queue = deque([start])
    while queue:
        u = queue.popleft()
        if not cells[u]:
            path = [u]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return path[::-1]
        if abs(u[0] - start[0]) + abs(u[1] - start[1]) >= max_cells:
            continue
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            v = (u[0] + di, u[1] + dj)
            if 0 <= v[0] < rows and 0 <= v[1] < cols and v not in parent:
                parent[v] = u
                queue.append(v)
    return []


@dataclass
class Plan:
    """Result of `plan`: an optimal cell path and what had to be adjusted to get it."""

    cells: list[tuple[int, int]]
    waypoints: list[tuple[float, float]]  # [m] cell centres, start to goal
    length_m: float
    goal_requested: tuple[float, float]
    goal_used: tuple[float, float]
    goal_snapped: bool = False  # goal was in an obstacle/inflation or unreachable: moved
    start_escaped: bool = False  # start was inside inflation: first leg leaves it
    reason: str = ""  # why it failed, empty on success
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.cells)


def snap_goal(grid: OccupancyGrid, reach: np.ndarray, dist: np.ndarray, tiebreak: np.ndarray):
    """Reachable cell minimising `dist`, ties broken by `tiebreak`."""
    if not reach.any():
        return None
    score = np.where(reach, dist + 1e-6 * tiebreak, np.inf)
    i, j = np.unravel_index(int(np.argmin(score)), score.shape)
    return (int(i), int(j))


def cell_centres(grid: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = grid.shape
    xs = grid.origin[0] + (np.arange(cols) + 0.5) * grid.resolution
    ys = grid.origin[1] + (np.arange(rows) + 0.5) * grid.resolution
    return np.meshgrid(xs, ys)


def plan(grid: OccupancyGrid, start_xy, goal_xy=None, goal_distance=None, *, blocked: np.ndarray | None = None,
         search=None) -> Plan:
    """Plan from world `start_xy` to world `goal_xy`, or to the reachable cell nearest a target.

    `goal_distance(X, Y) -> array` (distance [m] of each cell centre to the target, e.g. an
    object's footprint) replaces `goal_xy` for object goals. A goal inside an obstacle, its
    inflation, or a region the robot cannot reach snaps to the nearest reachable free cell, and
    the plan says so.
    """
    start = grid.to_cell(start_xy)
    if not grid.in_bounds(start):
        return Plan([], [], 0.0, tuple(goal_xy or (math.nan, math.nan)), (math.nan, math.nan),
                     reason=f"start ({start_xy[0]:.2f}, {start_xy[1]:.2f}) is outside the map")
    blocked = grid.cells if blocked is None else blocked
    prefix: list[tuple[int, int]] = []
    notes = []
    if blocked[start]:
        prefix = escape_start(blocked, start)
        if not prefix:
            return Plan([], [], 0.0, tuple(goal_xy or (math.nan, math.nan)), (math.nan, math.nan),
                        reason="the robot is stuck inside an obstacle: no free cell within 2 m")
        notes.append("start was inside the obstacle inflation; the path first leaves it")
        start = prefix[-1]
        prefix = prefix[:-1]
    reach = reachable_mask(blocked, start)
    X, Y = cell_centres(grid)
    sx, sy = grid.to_world(start)
    tiebreak = np.hypot(X - sx, Y - sy)
    if goal_distance is None:
        gx, gy = float(goal_xy[0]), float(goal_xy[1])
        goal_cell = grid.to_cell((gx, gy))
        if grid.in_bounds(goal_cell) and reach[goal_cell]:
            goal, snapped = goal_cell, False
        else:
            goal, snapped = snap_goal(grid, reach, np.hypot(X - gx, Y - gy), tiebreak), True
        requested = (gx, gy)
    else:
        goal, snapped = snap_goal(grid, reach, goal_distance(X, Y), tiebreak), False
        requested = (math.nan, math.nan)
    if goal is None:
        return Plan([], [], 0.0, requested, (math.nan, math.nan), reason="no reachable free cell")
    cells = a_star(blocked, start, goal) if search is None else search(start, goal)
    if not cells:  # cannot happen for a reachable goal; kept as a guard, not a silent empty path
        return Plan([], [], 0.0, requested, grid.to_world(goal), reason="A* found no path")
    cells = prefix + cells
    used = grid.to_world(goal)
    if snapped:
        d = math.hypot(used[0] - requested[0], used[1] - requested[1])
        notes.append(f"goal is inside an obstacle or unreachable; moved {d:.2f} m to the nearest "
                     f"reachable free point ({used[0]:.2f}, {used[1]:.2f})")
    waypoints = [grid.to_world(c) for c in cells]
    return Plan(cells, waypoints, path_cost(cells) * grid.resolution, requested, used, snapped,
                bool(prefix), "", notes)
