"""Distances to and between polylines [m]: the robust drive's off-path check, trajectory comparisons.

    >>> hausdorff([(0, 0), (1, 0)], [(0, 0.1), (1, 0.1)])
    0.1
"""
from __future__ import annotations

import math
from typing import Sequence

Point = Sequence[float]


def point_to_segment(p: Point, a: Point, b: Point) -> float:
    """Distance from p to the segment a-b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / L2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def point_to_polyline(p: Point, B: Sequence[Point]) -> float:
    """Distance from p to the polyline B (to its one point when it has one)."""
    if len(B) == 1:
        return math.dist(p, B[0])
    # point_to_segment inlined (the robust drive asks every control tick): the same operations
    px, py = p[0], p[1]
    best = None
    for a, b in zip(B, B[1:]):
        ax, ay = a[0], a[1]
        dx, dy = b[0] - ax, b[1] - ay
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
        d = math.hypot(px - ax - t * dx, py - ay - t * dy)
        if best is None or d < best:
            best = d
    return best


def directed_hausdorff(A: Sequence[Point], B: Sequence[Point]) -> float:
    """The farthest any vertex of A lies from the polyline B."""
    return max(point_to_polyline(p, B) for p in A)


def hausdorff(A: Sequence[Point], B: Sequence[Point]) -> float:
    """Symmetric Hausdorff distance between two polylines (vertices of one to segments of the other)."""
    return max(directed_hausdorff(A, B), directed_hausdorff(B, A))
