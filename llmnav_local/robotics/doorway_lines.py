"""A home's doorways on the robust planner's paths: their centre lines, and where the path turns onto one.

A 0.8 m doorway leaves the Husky (0.696 m over its wheels) 5.2 cm a side, so it must meet the
doorway straight and centred. `through_doorways` splits an A* cell path at each doorway it goes
through; the pieces between are shortened as usual (costgrid.shorten_on_cost) and the doorway's
stretch is replaced by points on its centre line. `doorway_entries` marks the first of those
points where the path turns onto the line sharply, for the drive to reach closely.
Each takes the robust planner's cost grid (`costgrid.CostGrid`) as `cg`.
"""
from __future__ import annotations

import math

from llmnav_local.robotics.costs import INSCRIBED
from llmnav_local.robotics.shortcut import segment_cells


# [m] along the passage from a doorway's centre: waypoints on its centre line, from far enough
# before it that the body (its front 0.5 m ahead of the base) is straight before it reaches the
# frame, to far enough after it that the rear is through before the next turn. A 0.8 m doorway
# leaves the Husky (0.696 m over its wheels) 5.2 cm a side; a shortcut crossing it at a slant
# touched a jamb in 23 of 30 random crossings, these lines in 2 of 30 (the follower's own
# 0.3 m waypoint tolerance; a 0.1 m one made it steer harder and touch more: 44).
DOORWAY_LINE_M = (-1.0, -0.6, -0.3, 0.0, 0.35, 0.7)
DOORWAY_LINE_SLACK_M = 0.1  # a line point this close (along the passage) to a kept waypoint is left out


def through_doorways(path, cg) -> list[tuple[str, list]]:
    """Split a cell path at the doorways it goes through: ("free", cells) pieces to shorten, and
    between them ("line", cells): a doorway's centre-line points (DOORWAY_LINE_M, the traversable
    ones ahead of the path's start and before its end) that replace the path's cells in that
    stretch, where the straight steps onto and off the line stay traversable."""
    path = [tuple(c) for c in path]
    pieces, start, head, k = [], 0, [], 0
    while k < len(path):
        door = _door_at(cg, path[k])
        if door is None:
            k += 1
            continue
        exit_k = k
        while exit_k + 1 < len(path) and _door_at(cg, path[exit_k + 1]) is door:
            exit_k += 1
        cut = _line_cut(path, start, k, exit_k, door, cg)
        if cut is None:
            k = exit_k + 1
            continue
        k_in, line, k_out = cut
        pieces += [("free", _dedup(head + path[start:k_in + 1] + [line[0]])), ("line", line)]
        head, start, k = [line[-1]], k_out, k_out + 1
    pieces.append(("free", _dedup(head + path[start:])))
    return pieces


def _dedup(cells):
    return [c for n, c in enumerate(cells) if n == 0 or c != cells[n - 1]]


def _door_at(cg, cell):
    x, y = cg.to_world(cell)
    for d in cg.base.doorways:
        x0, y0, x1, y1 = d.opening
        if x0 <= x <= x1 and y0 <= y <= y1:
            return d
    return None


def _line_cut(path, start: int, k: int, exit_k: int, door, cg):
    """(index the path leaves for the line, the line's cells, index where it rejoins) for the
    doorway the path is in from k to exit_k; None when no straight line fits."""
    axis = 0 if door.axis == "x" else 1
    sign = 1.0 if cg.to_world(path[exit_k])[axis] >= cg.to_world(path[max(start, k - 1)])[axis] else -1.0

    def along(c):  # [m] ahead of the doorway's centre, in the direction of travel
        return sign * (cg.to_world(c)[axis] - door.centre[axis])

    # how far the path itself goes before and after the doorway, near it (a goal just past the
    # doorway, or a start just before it, leaves out the line points beyond)
    window = int(math.ceil(1.5 * (max(abs(v) for v in DOORWAY_LINE_M) + 0.3) / cg.resolution))
    first = min(along(path[m]) for m in range(max(start, k - window), k + 1))
    last = max(along(path[m]) for m in range(exit_k, min(len(path), exit_k + window)))
    line = []
    for off in DOORWAY_LINE_M:
        p = list(door.centre)
        p[axis] += sign * off
        c = cg.to_cell(p)
        if first + DOORWAY_LINE_SLACK_M < off < last - DOORWAY_LINE_SLACK_M and cg.in_bounds(c) \
                and cg.cost[c] < INSCRIBED:
            line.append(c)
    if len(line) < 2:
        return None
    k_in = k
    while k_in > start and along(path[k_in]) > along(line[0]):
        k_in -= 1
    k_out = exit_k
    while k_out < len(path) - 1 and along(path[k_out]) < along(line[-1]):
        k_out += 1
    if not (_traversable(cg, path[k_in], line[0]) and _traversable(cg, line[-1], path[k_out])):
        return None
    return k_in, line, k_out


# Where a path turns sharply onto a doorway's line (a side door off a 1.5 m hall), the follower's
# usual 0.3 m waypoint tolerance lets it start the turn early and meet the doorway at a slant;
# reaching that point within 0.2 m puts it on the line first. Measured on four flat trials that
# touched jambs (0.9 m doorways): 19 contacts with 0.3 m, 12 with 0.1 m; with the 1.0 m hall
# doorways now shipped, 0 with 0.2 m or 0.15 m, and 0.1 m made the robot circle the point and
# touch once on the way to the fridge. A 0.1 m tolerance at every line point: 44 contacts in 30
# random crossings of a 0.8 m doorway, against 2 with this rule.
DOORWAY_ENTRY_TURN_RAD = math.radians(45)  # [rad] a turn onto a doorway's line at least this sharp ...
DOORWAY_ENTRY_TOL_M = 0.2  # [m] ... is begun this close to the line's first point (robust drive)


def doorway_entries(cg, waypoints) -> list[bool]:
    """For each waypoint [m]: is it the first of a run of points on one doorway's centre line
    (where the robot turns onto the line, so it must stand on it, not 0.3 m beside it)?"""
    def line_of(p):
        for n, d in enumerate(cg.base.doorways):
            k = 0 if d.axis == "x" else 1
            if abs(p[1 - k] - d.centre[1 - k]) <= cg.resolution and \
                    abs(p[k] - d.centre[k]) <= max(abs(v) for v in DOORWAY_LINE_M) + cg.resolution:
                return n
        return None

    lines = [line_of(p) for p in waypoints]
    out = []
    for i, n in enumerate(lines):
        entry = n is not None and 0 < i < len(waypoints) - 1 and lines[i - 1] != n
        if entry:  # only where the path turns onto the line (a side door off a hall), not where it runs along it
            (ax, ay), (bx, by), (cx, cy) = waypoints[i - 1], waypoints[i], waypoints[i + 1]
            turn = abs(math.remainder(math.atan2(cy - by, cx - bx) - math.atan2(by - ay, bx - ax), math.tau))
            entry = turn > DOORWAY_ENTRY_TURN_RAD
        out.append(entry)
    return out


def _traversable(cg, a, b) -> bool:
    for c in segment_cells(a, b):
        if not cg.in_bounds(c) or cg.cost[c] >= INSCRIBED:
            return False
    return True


def _crosses(pa, pb, rect) -> bool:
    """Does the segment pa -> pb [m] meet the rectangle (Liang-Barsky clipping)?"""
    t0, t1 = 0.0, 1.0
    dx, dy = pb[0] - pa[0], pb[1] - pa[1]
    for p, q in ((-dx, pa[0] - rect[0]), (dx, rect[2] - pa[0]), (-dy, pa[1] - rect[1]), (dy, rect[3] - pa[1])):
        if abs(p) < 1e-12:
            if q < 0:
                return False
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 > t1:
            return False
    return True
