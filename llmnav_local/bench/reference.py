"""Independent shortest-path reference for SPL, in continuous space (a visibility graph).

The benchmark's shortest length ℓ must not come from the robot's own 8-connected grid A* (a grid
path overestimates the true length by up to ~8 %, and it would not be independent). This module
computes Euclidean shortest paths for a disc robot of radius `radius_m` [m]:

* Configuration space (C-free): the room interior shrunk by `radius_m` on every side, minus every
  object footprint grown by `radius_m` (Minkowski sum with a disc).
* The rounded corners of a grown footprint are replaced by a polygon that CIRCUMSCRIBES the arcs
  (at most 15 degrees of arc per segment, so 6 segments per box corner) and a cylinder by a
  circumscribed 24-gon. The obstacles used here therefore contain the true inflated regions: a
  path never cuts into them, and its length exceeds the exact shortest length by at most
  tan(7.5°)/(7.5° in rad) - 1 ≈ 0.29 % of the part that wraps around arcs.
* Every grown obstacle is convex. Shortest paths among convex obstacles bend only at obstacle
  vertices, so the graph's nodes are the start, the goal and the obstacle vertices (pushed
  outward by 1e-6 m so that segments may touch them). A vertex outside the shrunk room or inside
  another grown obstacle is dropped, which makes overlapping obstacles work: where two grown
  obstacles overlap, the crossing points of their boundaries are convex corners of C-free, never
  bend points. An edge joins two nodes when the segment between them does not cross the interior
  of any grown obstacle (Cyrus-Beck clipping, vectorised with numpy); it stays inside the shrunk
  room because the room is convex.
* The vertex-vertex graph is static: it is built once per planner, and its all-pairs shortest
  distances are computed once (Floyd-Warshall, vectorised). A query only tests the segments from
  start and goal to every node, then takes min over (i, j) of |s-v_i| + D[i, j] + |v_j-g|, which is
  exactly Dijkstra's answer on the graph with start and goal connected, at a fraction of its cost.

Units: metres everywhere. Points are (x, y) in the scene's wall frame (room interior centred on
the origin, see `llmnav_local.scene`).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from llmnav_local.robotics.grid import DOORWAY_INFLATION_M
from llmnav_local.robotics.scene import Scene, SceneObject

ARC_STEP_RAD = math.radians(15.0)  # largest arc angle one polygon segment stands for [rad]
PUSH_M = 1e-6  # graph nodes sit this far outside their obstacle [m]
TOL_M = 1e-9  # a point counts as inside an obstacle only when deeper than this [m]
_CHUNK = 200_000  # segments per vectorised batch (bounds temporary memory)
_VECTOR_CELLS = 400_000  # segments x half-planes up to which all obstacles are tested in one pass
_MEMO = 4096  # points remembered per planner (nearest free point, visible nodes)
_GRAPHS: dict = {}  # (obstacles, radius) -> (nodes, all-pairs distances, next hops)


def _graph_key(scene: Scene, radius_m: float) -> tuple:
    objs = tuple((o.shape, tuple(map(float, o.centre)), tuple(map(float, o.size)), float(o.yaw_deg))
                 for o in scene.obstacles)
    return (tuple(map(float, scene.bounds)), objs, float(radius_m))


def home_walls(scene: Scene, radius_m: float) -> tuple[SceneObject, ...]:
    """A home's interior walls for a disc of `radius_m`: each end at a doorway's jamb cut back so
    that the disc passes the doorway as the planner's grid lets it (DOORWAY_INFLATION_M from the
    frame, not radius_m). Shortest paths may then hug those ends as closely: a lower bound still."""
    trim = max(0.0, radius_m - DOORWAY_INFLATION_M)
    out = []
    for w in scene.walls:
        x0, y0 = w.centre[0] - w.size[0] / 2, w.centre[1] - w.size[1] / 2
        x1, y1 = x0 + w.size[0], y0 + w.size[1]
        for d in scene.doorways:
            ox0, oy0, ox1, oy1 = d.opening
            if d.axis == "x" and x0 < ox1 and ox0 < x1:  # jambs above and below the opening
                y1 = y1 - trim if abs(y1 - oy0) < 1e-6 else y1
                y0 = y0 + trim if abs(y0 - oy1) < 1e-6 else y0
            elif d.axis == "y" and y0 < oy1 and oy0 < y1:  # jambs left and right of it
                x1 = x1 - trim if abs(x1 - ox0) < 1e-6 else x1
                x0 = x0 + trim if abs(x0 - ox1) < 1e-6 else x0
        if x1 - x0 > 1e-6 and y1 - y0 > 1e-6:
            out.append(replace(w, centre=((x0 + x1) / 2, (y0 + y1) / 2), size=(x1 - x0, y1 - y0, w.size[2])))
    return tuple(out)


def grown_polygon(obj: SceneObject, radius_m: float) -> np.ndarray:
    """The footprint of `obj` grown by `radius_m` [m], as a convex CCW polygon (K, 2) [m].

    The polygon circumscribes the exact Minkowski sum with a disc: rounded corners (and whole
    cylinders) become tangent segments spanning at most `ARC_STEP_RAD` of arc each.
    """
    if obj.shape == "cylinder":
        k = 24
        delta = 2 * math.pi / k
        rho = (obj.size[0] / 2 + radius_m) / math.cos(delta / 2)
        cx, cy = obj.centre
        ang = (np.arange(k) + 0.5) * delta
        return np.column_stack([cx + rho * np.cos(ang), cy + rho * np.sin(ang)])
    fp = np.asarray(obj.footprint(), dtype=float)  # CCW convex
    if radius_m <= 0:
        return fp
    out = []
    m = len(fp)
    for i in range(m):
        prev, cur, nxt = fp[i - 1], fp[i], fp[(i + 1) % m]
        e_in, e_out = cur - prev, nxt - cur
        a0 = math.atan2(-e_in[0], e_in[1])  # outward normal (dy, -dx) of the incoming edge
        a1 = math.atan2(-e_out[0], e_out[1])
        phi = (a1 - a0) % (2 * math.pi)  # exterior angle, in (0, pi) for a convex CCW polygon
        k = max(1, math.ceil(phi / ARC_STEP_RAD - 1e-9))
        delta = phi / k
        rho = radius_m / math.cos(delta / 2)
        for j in range(k):
            a = a0 + (j + 0.5) * delta
            out.append((cur[0] + rho * math.cos(a), cur[1] + rho * math.sin(a)))
    return np.asarray(out)


def _half_planes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (K, 2) and offsets (K,) of a convex CCW polygon: inside ⇔ n·x < c."""
    d = np.roll(poly, -1, axis=0) - poly
    n = np.column_stack([d[:, 1], -d[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, poly)


class ReferencePlanner:
    """Continuous-space shortest paths for a disc robot of radius `radius_m` [m] in `scene`.

    Build once per scene (the static visibility graph and its all-pairs distances are computed
    here), then query `shortest_length` / `shortest_path` as often as needed.
    """

    def __init__(self, scene: Scene, radius_m: float = 0.40):
        if not (isinstance(radius_m, (int, float)) and math.isfinite(radius_m) and radius_m >= 0):
            raise ValueError(f"radius_m must be a finite number >= 0, got {radius_m!r}")
        self.scene = scene
        self.radius_m = float(radius_m)
        xmin, ymin, xmax, ymax = scene.bounds
        r = self.radius_m
        # shrunk room (x_min, y_min, x_max, y_max) [m]; empty when the room is narrower than 2r
        self.room = (xmin + r, ymin + r, xmax - r, ymax - r)
        self._room_empty = self.room[0] > self.room[2] or self.room[1] > self.room[3]
        self.obstacles: list[np.ndarray] = [grown_polygon(o, r) for o in scene.objects + home_walls(scene, r)]
        self._planes = [_half_planes(p) for p in self.obstacles]
        self._bbox = np.array([[p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()]
                               for p in self.obstacles]).reshape(-1, 4)
        # every obstacle's half-planes stacked, so one matrix product tests all obstacles at once;
        # _starts[k] is obstacle k's first row (np.*.reduceat folds each obstacle's rows)
        k = len(self._planes)
        self._N = np.vstack([n for n, _ in self._planes]) if k else np.zeros((0, 2))
        self._C = np.concatenate([c for _, c in self._planes]) if k else np.zeros(0)
        self._starts = np.cumsum([0] + [len(c) for _, c in self._planes[:-1]]) if k else np.zeros(0, int)
        self._edges = None  # nearest_free's boundary edges, built on first use
        self._free_memo: dict = {}  # nearest_free of a point asked before (starts repeat over trials)
        self._vis_memo: dict = {}  # nodes visible from a point asked before
        key = _graph_key(scene, self.radius_m)
        graph = _GRAPHS.get(key)
        if graph is None:  # the static graph depends only on the obstacles: built once per process
            nodes = self._make_nodes()
            self.nodes = nodes
            graph = (nodes, *self._all_pairs())
            _GRAPHS[key] = graph
            while len(_GRAPHS) > 16:
                _GRAPHS.pop(next(iter(_GRAPHS)))
        self.nodes, self._dist, self._next = graph  # (N, 2) graph vertices [m]; shared, read only

    # ---- geometry -------------------------------------------------------------------------

    def _make_nodes(self) -> np.ndarray:
        pts = []
        for poly, (n, _) in zip(self.obstacles, self._planes):
            # vertex i joins edge i-1 and edge i: push along the bisector of their normals
            bis = n + np.roll(n, 1, axis=0)
            bis /= np.linalg.norm(bis, axis=1, keepdims=True)
            pts.append(poly + PUSH_M * bis)
        if not pts:
            return np.zeros((0, 2))
        pts = np.vstack(pts)
        return pts[self._free_mask(pts)]

    def _in_room(self, pts: np.ndarray) -> np.ndarray:
        if self._room_empty:
            return np.zeros(len(pts), dtype=bool)
        x0, y0, x1, y1 = self.room
        return ((pts[:, 0] >= x0 - TOL_M) & (pts[:, 0] <= x1 + TOL_M)
                & (pts[:, 1] >= y0 - TOL_M) & (pts[:, 1] <= y1 + TOL_M))

    def _inside_any(self, pts: np.ndarray) -> np.ndarray:
        """True where a point lies strictly inside (deeper than TOL_M) some grown obstacle."""
        if not len(self._C) or not len(pts):
            return np.zeros(len(pts), dtype=bool)
        inner = pts @ self._N.T - self._C < -TOL_M  # (P, all half-planes)
        return np.logical_and.reduceat(inner, self._starts, axis=1).any(axis=1)

    def _free_mask(self, pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        return self._in_room(pts) & ~self._inside_any(pts)

    def _blocked(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """(S,) True where segment p0[k]-p1[k] crosses the interior of a grown obstacle."""
        out = np.zeros(len(p0), dtype=bool)
        for start in range(0, len(p0), _CHUNK):
            a, b = p0[start:start + _CHUNK], p1[start:start + _CHUNK]
            out[start:start + len(a)] = self._blocked_chunk(a, b)
        return out

    def _blocked_chunk(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        if len(p0) * max(1, len(self._C)) <= _VECTOR_CELLS:
            return self._blocked_all(p0, p1)
        return self._blocked_loop(p0, p1)

    def _blocked_all(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """`_blocked_loop` for all obstacles in one pass (few segments: start/goal to every node)."""
        if not len(self._C) or not len(p0):
            return np.zeros(len(p0), dtype=bool)
        lo_xy, hi_xy = np.minimum(p0, p1), np.maximum(p0, p1)
        bb = self._bbox
        cand = ((hi_xy[:, 0, None] > bb[None, :, 0]) & (lo_xy[:, 0, None] < bb[None, :, 2])
                & (hi_xy[:, 1, None] > bb[None, :, 1]) & (lo_xy[:, 1, None] < bb[None, :, 3]))  # (S, K)
        d = p1 - p0
        num = (self._C - TOL_M)[None, :] - p0 @ self._N.T  # > 0: start lies inside this half-plane
        den = d @ self._N.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        t_lo = np.maximum(np.maximum.reduceat(np.where(den < 0, t, -np.inf), self._starts, axis=1), 0.0)
        t_hi = np.minimum(np.minimum.reduceat(np.where(den > 0, t, np.inf), self._starts, axis=1), 1.0)
        parallel_out = np.logical_or.reduceat((den == 0) & (num <= 0), self._starts, axis=1)
        return (cand & (t_lo < t_hi) & ~parallel_out).any(axis=1)

    def _blocked_loop(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        blocked = np.zeros(len(p0), dtype=bool)
        lo_xy, hi_xy = np.minimum(p0, p1), np.maximum(p0, p1)
        for (n, c), (bx0, by0, bx1, by1) in zip(self._planes, self._bbox):
            cand = ~blocked & (hi_xy[:, 0] > bx0) & (lo_xy[:, 0] < bx1) \
                & (hi_xy[:, 1] > by0) & (lo_xy[:, 1] < by1)
            idx = np.flatnonzero(cand)
            if idx.size == 0:
                continue
            a = p0[idx]
            d = p1[idx] - a
            num = (c - TOL_M)[None, :] - a @ n.T  # > 0: start lies inside this half-plane
            den = d @ n.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / den
            t_lo = np.maximum(np.where(den < 0, t, -np.inf).max(axis=1), 0.0)
            t_hi = np.minimum(np.where(den > 0, t, np.inf).min(axis=1), 1.0)
            parallel_out = np.any((den == 0) & (num <= 0), axis=1)
            blocked[idx] = (t_lo < t_hi) & ~parallel_out
        return blocked

    def _all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """All-pairs shortest distances [m] and next-hop indices over the static node graph."""
        v = self.nodes
        n = len(v)
        dist = np.full((n, n), np.inf)
        if n:
            iu, ju = np.triu_indices(n, k=1)
            ok = ~self._blocked(v[iu], v[ju])
            w = np.linalg.norm(v[iu[ok]] - v[ju[ok]], axis=1)
            dist[iu[ok], ju[ok]] = w
            dist[ju[ok], iu[ok]] = w
            np.fill_diagonal(dist, 0.0)
        nxt = np.where(np.isfinite(dist), np.arange(n)[None, :], -1)
        for k in range(n):  # Floyd-Warshall, one numpy sweep per intermediate node
            alt = dist[:, k, None] + dist[None, k, :]
            better = alt < dist
            if better.any():
                dist = np.where(better, alt, dist)
                nxt = np.where(better, nxt[:, k, None], nxt)
        return dist, nxt

    # ---- public API -----------------------------------------------------------------------

    def is_free(self, x: float, y: float) -> bool:
        """True when a robot centred at (x, y) [m] is in C-free (boundary counts as free)."""
        return bool(self._free_mask(np.array([[x, y]], dtype=float))[0])

    def nearest_free(self, x: float, y: float) -> tuple[float, float]:
        """The C-free point [m] closest to (x, y) [m]; (x, y) itself when already free.

        Raises ValueError when C-free is empty (the whole room is covered).
        """
        key = (float(x), float(y))
        hit = self._free_memo.get(key)
        if hit is None:
            hit = self._nearest_free(*key)
            if len(self._free_memo) >= _MEMO:
                self._free_memo.clear()
            self._free_memo[key] = hit
        return hit

    def _nearest_free(self, x: float, y: float) -> tuple[float, float]:
        p = np.array([x, y], dtype=float)
        if self._free_mask(p)[0]:
            return float(x), float(y)
        if self._room_empty:
            raise ValueError("configuration space is empty: the room is narrower than the robot")
        x0, y0, x1, y1 = self.room
        rect = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        if self._edges is None:
            # every boundary edge of C-free lies on an obstacle edge or a room edge: the nearest
            # point is a projection onto one of them, a vertex, or a crossing of two of them.
            edges_a, edges_b, owner = [], [], []
            for k, poly in enumerate([*self.obstacles, rect]):
                edges_a.append(poly)
                edges_b.append(np.roll(poly, -1, axis=0))
                owner.append(np.full(len(poly), k))
            a, b, owner = np.vstack(edges_a), np.vstack(edges_b), np.concatenate(owner)
            d = b - a
            self._edges = (a, d, owner, np.einsum("ij,ij->i", d, d))
        a, d, owner, dd = self._edges
        t = np.clip(np.einsum("ij,ij->i", p - a, d) / dd, 0.0, 1.0)
        proj = a + t[:, None] * d
        cheap = np.vstack([np.clip(p, rect[0], rect[2])[None, :], proj, a])
        cheap = cheap[self._free_mask(cheap)]
        d_best = np.linalg.norm(cheap - p, axis=1).min() if len(cheap) else np.inf
        # a crossing lies on both of its edges, so it can only beat d_best when both edges pass
        # closer than d_best: that prunes the pairwise intersection to the few edges nearby
        near = np.flatnonzero(np.linalg.norm(proj - p, axis=1) < d_best)
        i, j = np.triu_indices(len(near), k=1)
        i, j = near[i], near[j]
        keep = owner[i] != owner[j]
        i, j = i[keep], j[keep]
        cross = d[i, 0] * d[j, 1] - d[i, 1] * d[j, 0]
        ok = np.abs(cross) > 1e-15
        i, j, cross = i[ok], j[ok], cross[ok]
        w = a[j] - a[i]
        ti = (w[:, 0] * d[j, 1] - w[:, 1] * d[j, 0]) / cross
        tj = (w[:, 0] * d[i, 1] - w[:, 1] * d[i, 0]) / cross
        hit = (ti >= 0) & (ti <= 1) & (tj >= 0) & (tj <= 1)
        crossings = a[i[hit]] + ti[hit, None] * d[i[hit]]
        cands = np.vstack([cheap, crossings[self._free_mask(crossings)]])
        if len(cands) == 0:
            raise ValueError("configuration space is empty: obstacles cover the whole room")
        best = cands[np.argmin(np.linalg.norm(cands - p, axis=1))]
        best = np.clip(best, rect[0], rect[2])
        return float(best[0]), float(best[1])

    def _solve(self, start_xy, goal_xy) -> tuple[float, list[tuple[float, float]]]:
        try:
            s = np.array(self.nearest_free(*map(float, start_xy)))
            g = np.array(self.nearest_free(*map(float, goal_xy)))
        except ValueError:
            return math.inf, []
        direct = float(np.linalg.norm(g - s))
        if direct == 0.0:
            return 0.0, [(float(s[0]), float(s[1]))]
        if not self._blocked(s[None, :], g[None, :])[0]:
            return direct, [(float(s[0]), float(s[1])), (float(g[0]), float(g[1]))]
        v = self.nodes
        if len(v) == 0:
            return math.inf, []
        idx_s, idx_g = self._visible(s), self._visible(g)
        if idx_s.size == 0 or idx_g.size == 0:
            return math.inf, []
        ds = np.linalg.norm(v[idx_s] - s, axis=1)
        dg = np.linalg.norm(v[idx_g] - g, axis=1)
        total = ds[:, None] + self._dist[np.ix_(idx_s, idx_g)] + dg[None, :]
        flat = int(np.argmin(total))
        length = float(total.flat[flat])
        if not math.isfinite(length):
            return math.inf, []
        i, j = int(idx_s[flat // idx_g.size]), int(idx_g[flat % idx_g.size])
        path = [(float(s[0]), float(s[1])), (float(v[i, 0]), float(v[i, 1]))]
        while i != j:
            i = int(self._next[i, j])
            path.append((float(v[i, 0]), float(v[i, 1])))
        path.append((float(g[0]), float(g[1])))
        return length, path

    def _visible(self, p: np.ndarray) -> np.ndarray:
        """Indices of the graph nodes the segment from `p` reaches unblocked (memoised per point)."""
        key = (float(p[0]), float(p[1]))
        hit = self._vis_memo.get(key)
        if hit is None:
            v = self.nodes
            hit = np.flatnonzero(~self._blocked(np.repeat(p[None, :], len(v), 0), v))
            if len(self._vis_memo) >= _MEMO:
                self._vis_memo.clear()
            self._vis_memo[key] = hit
        return hit

    def shortest_path(self, start_xy, goal_xy) -> list[tuple[float, float]]:
        """Shortest collision-free polyline [(x, y), ...] [m] from start to goal; [] if none.

        A start or goal outside C-free (inside an inflated obstacle or too close to a wall) is
        first moved to `nearest_free`; the path then starts (ends) at the moved point.
        """
        return self._solve(start_xy, goal_xy)[1]

    def shortest_length(self, start_xy, goal_xy) -> float:
        """Length [m] of `shortest_path` (after the same `nearest_free` moves); math.inf if none."""
        return self._solve(start_xy, goal_xy)[0]
