"""Path shortening (the paper's path preprocessing): 5-step look-ahead with jump connection.

From the current waypoint, look up to `lookahead` waypoints ahead and jump to the farthest one
whose straight segment stays in free cells; repeat from there. The straight-line check walks
every cell the segment passes through (a supercover line), so a jump never clips a corner.
"""
from __future__ import annotations

import math

import numpy as np

LOOKAHEAD = 5


def segment_cells(a, b) -> list[tuple[int, int]]:
    """Every cell a straight segment between cell centres `a` and `b` touches (supercover)."""
    (i0, j0), (i1, j1) = a, b
    di, dj = i1 - i0, j1 - j0
    n = max(abs(di), abs(dj))
    if n == 0:
        return [(i0, j0)]
    cells = set()
    steps = 4 * n  # sample at a quarter cell and also include both cells at exact corner crossings
    for k in range(steps + 1):
        t = k / steps
        fi, fj = i0 + 0.5 + di * t, j0 + 0.5 + dj * t
        ci, cj = math.floor(fi), math.floor(fj)
        cells.add((ci, cj))
        # on a cell boundary the segment touches both neighbours
        if abs(fi - round(fi)) < 1e-9:
            cells.add((round(fi) - 1, cj))
        if abs(fj - round(fj)) < 1e-9:
            cells.add((ci, round(fj) - 1))
    return sorted(cells)


def line_is_free(cells: np.ndarray, a, b) -> bool:
    """True when the straight segment between two cell centres crosses only free cells."""
    rows, cols = cells.shape
    for i, j in segment_cells(a, b):
        if not (0 <= i < rows and 0 <= j < cols) or cells[i, j]:
            if (i, j) == tuple(a):  # the start may sit in inflation (see astar.escape_start)
                continue
            return False
    return True


def shorten_path(path, cells: np.ndarray, lookahead: int = LOOKAHEAD) -> list[tuple[int, int]]:
    """Keep the first and last cell; from each kept cell jump up to `lookahead` cells ahead."""
    if len(path) <= 2:
        return list(path)
    out = [path[0]]
    k = 0
    last = len(path) - 1
    while k < last:
        nxt = k + 1
        for m in range(min(k + lookahead, last), k + 1, -1):
            if line_is_free(cells, path[k], path[m]):
                nxt = m
                break
        out.append(path[nxt])
        k = nxt
    return out


def reduction(original, shortened) -> float:
    """Share of waypoints removed, e.g. 0.45 for the paper's ~45 %."""
    return 1.0 - len(shortened) / len(original) if original else 0.0
