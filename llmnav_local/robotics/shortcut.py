"""Path shortening (the paper's path preprocessing): 5-step look-ahead with jump connection.

From the current waypoint, look up to `lookahead` waypoints ahead and jump to the farthest one
whose straight segment stays in free cells; repeat from there. The straight-line check walks
every cell the segment passes through (a supercover line), so a jump never clips a corner.
"""
from __future__ import annotations


import numpy as np

LOOKAHEAD = 5


def segment_samples(a, b):
    """The straight segment between cell centres `a` and `b`, sampled at quarter-cell steps, as
    integer cell indices: ((rows, cols) under the samples, from a to b; (rows, cols) of the extra
    cells it touches where it crosses a cell boundary exactly). numpy arrays."""
    (i0, j0), (i1, j1) = a, b
    di, dj = i1 - i0, j1 - j0
    steps = 4 * max(abs(di), abs(dj), 1)  # a quarter cell: no cell is stepped over
    t = np.arange(steps + 1) / steps
    fi, fj = i0 + 0.5 + di * t, j0 + 0.5 + dj * t
    ci, cj = np.floor(fi).astype(np.int64), np.floor(fj).astype(np.int64)
    ri, rj = np.round(fi), np.round(fj)
    # on a cell boundary the segment touches both neighbours
    on_i, on_j = np.abs(fi - ri) < 1e-9, np.abs(fj - rj) < 1e-9
    ei = np.concatenate([ri[on_i].astype(np.int64) - 1, ci[on_j]])
    ej = np.concatenate([cj[on_i], rj[on_j].astype(np.int64) - 1])
    return (ci, cj), (ei, ej)


def segment_cells(a, b) -> list[tuple[int, int]]:
    """Every cell a straight segment between cell centres `a` and `b` touches (supercover), sorted."""
    (ci, cj), (ei, ej) = segment_samples(a, b)
    return sorted(set(zip(ci.tolist(), cj.tolist())) | set(zip(ei.tolist(), ej.tolist())))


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
