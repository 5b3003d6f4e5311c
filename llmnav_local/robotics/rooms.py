"""Homes: rooms, the doorways between them, and the walls they leave (pure geometry).

A scene with `[[rooms]]` is a home. Its floor is the union of its rooms (axis-aligned rectangles
inside the home's outline, `size_m`, centred on the origin as in a single room) and the openings
of its doorways; everything else inside the outline is wall. So an interior wall is simply the
gap between two rooms, and a doorway is a hole through that gap. Schema::

    [[rooms]]
    name = "living room"                 # lower-case words, unique in the home
    bounds_m = [-6.0, -4.5, 0.0, 0.5]    # the room's floor: x_min, y_min, x_max, y_max
    closed = false                       # optional: a room with no door (a locked store room)

    [[doorways]]
    between = ["living room", "hall"]
    centre_m = [0.05, -1.0]              # a point on the wall between the two rooms
    width_m = 0.9                        # clear opening, at least MIN_DOORWAY_M

Every object of a home names its room (`room = "living room"`) and must lie inside it. Every room
must be reachable through doorways from the room of `robot_start`, unless it is marked closed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from llmnav_local.robotics.scene_reader import Reader

# Interior doors are 0.8-0.9 m clear in most building codes; the Husky is 0.67 m wide, so 0.8 m
# leaves 6.5 cm a side and is the least the planner is asked to pass (tests/robotics/test_homes.py).
MIN_DOORWAY_M = 0.8
MAX_DOORWAY_M = 4.0
MAX_WALL_GAP_M = 0.5  # [m] thickest interior wall a doorway may cross
MAX_ROOMS = 40
MIN_ROOM_SIDE_M = 1.2  # a room the Husky (0.99 x 0.67 m) can enter and leave
DOOR_INSIDE_M = 0.6  # [m] a doorway's "inside" point stands this far into the room from its opening
_ROOM_NAME_RE = re.compile(r"^[a-z][a-z0-9 ]*[a-z0-9]$")
_ROOM_KEYS = {"name", "bounds_m", "closed"}
_DOOR_KEYS = {"between", "centre_m", "width_m"}

Rect = tuple[float, float, float, float]  # [m] x_min, y_min, x_max, y_max


@dataclass(frozen=True)
class Room:
    name: str
    bounds: Rect  # [m] the floor
    closed: bool = False

    @property
    def centre(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return ((x0 + x1) / 2, (y0 + y1) / 2)

    def contains(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """True when (x, y) lies on the floor shrunk by `margin_m` [m]."""
        x0, y0, x1, y1 = self.bounds
        return x0 + margin_m <= x <= x1 - margin_m and y0 + margin_m <= y <= y1 - margin_m


@dataclass(frozen=True)
class Doorway:
    rooms: tuple[str, str]
    centre: tuple[float, float]  # [m] the middle of the opening
    width: float  # [m] clear opening
    axis: str  # "x" when the passage runs along x (through a wall that runs along y), else "y"
    opening: Rect  # [m] the hole through the wall, from one room's floor to the other's

    def other(self, room: str) -> str:
        return self.rooms[1] if room == self.rooms[0] else self.rooms[0]

    def inside(self, room: Room, depth_m: float = DOOR_INSIDE_M) -> tuple[float, float]:
        """The point `depth_m` into `room` straight in front of the opening."""
        x0, y0, x1, y1 = self.opening
        cx, cy = self.centre
        rx, ry = room.centre
        if self.axis == "x":
            return (x0 - depth_m, cy) if rx < cx else (x1 + depth_m, cy)
        return (cx, y0 - depth_m) if ry < cy else (cx, y1 + depth_m)

    def zone(self, reach_m: float) -> Rect:
        """The opening extended `reach_m` [m] into both rooms along the passage."""
        x0, y0, x1, y1 = self.opening
        if self.axis == "x":
            return (x0 - reach_m, y0, x1 + reach_m, y1)
        return (x0, y0 - reach_m, x1, y1 + reach_m)


def parse_rooms(r: Reader, raw, home: Rect) -> tuple[Room, ...]:
    """The `[[rooms]]` tables: names, floors inside the home's outline and apart from each other."""
    if not isinstance(raw, list) or not raw:
        raise r.fail("rooms", "need at least one [[rooms]] table")
    if len(raw) > MAX_ROOMS:
        raise r.fail("rooms", f"{len(raw)} rooms; the limit is {MAX_ROOMS} per scene")
    rooms: list[Room] = []
    for k, table in enumerate(raw):
        if not isinstance(table, dict):
            raise r.fail(f"rooms[{k}]", "must be a table")
        o = Reader(r.source, table, prefix=f"rooms[{k}].")
        _no_unknown(o, table, _ROOM_KEYS)
        name = o.get("name", str).lower()
        o.prefix = f"rooms[{k}] ({name})."
        if not _ROOM_NAME_RE.match(name):
            raise o.fail("name", f"use lower-case words, e.g. 'living room', got {name!r}")
        if any(room.name == name for room in rooms):
            raise o.fail("name", f"a second room called '{name}'")
        bounds = o.floats("bounds_m", 4)
        _check_room_bounds(o, bounds, home)
        for other in rooms:
            if _overlap(bounds, other.bounds):
                raise o.fail("bounds_m", f"overlaps room '{other.name}' {list(other.bounds)}")
        closed = table.get("closed", False)
        if not isinstance(closed, bool):
            raise o.fail("closed", f"expected true or false, got {closed!r}")
        rooms.append(Room(name, bounds, closed))
    return tuple(rooms)


def _no_unknown(o: Reader, table: dict, allowed: set) -> None:
    for key in table:
        if key not in allowed:
            raise o.fail(key, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _check_room_bounds(o: Reader, b: Rect, home: Rect) -> None:
    x0, y0, x1, y1 = b
    if x1 - x0 < MIN_ROOM_SIDE_M or y1 - y0 < MIN_ROOM_SIDE_M:
        raise o.fail("bounds_m", f"write x_min, y_min, x_max, y_max with each side at least {MIN_ROOM_SIDE_M} m, "
                                 f"got {list(b)}")
    hx0, hy0, hx1, hy1 = home
    if x0 < hx0 - 1e-9 or y0 < hy0 - 1e-9 or x1 > hx1 + 1e-9 or y1 > hy1 + 1e-9:
        raise o.fail("bounds_m", f"{list(b)} reaches outside the home [{hx0:g}, {hx1:g}] x [{hy0:g}, {hy1:g}]")


def _overlap(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] - 1e-9 and b[0] < a[2] - 1e-9 and a[1] < b[3] - 1e-9 and b[1] < a[3] - 1e-9


def parse_doorways(r: Reader, raw, rooms: tuple[Room, ...]) -> tuple[Doorway, ...]:
    """The `[[doorways]]` tables: each a hole of at least MIN_DOORWAY_M through the wall two rooms share."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise r.fail("doorways", "expected [[doorways]] tables")
    by_name = {room.name: room for room in rooms}
    doors = []
    for k, table in enumerate(raw):
        if not isinstance(table, dict):
            raise r.fail(f"doorways[{k}]", "must be a table")
        o = Reader(r.source, table, prefix=f"doorways[{k}].")
        _no_unknown(o, table, _DOOR_KEYS)
        between = table.get("between")
        if (not isinstance(between, list) or len(between) != 2 or not all(isinstance(v, str) for v in between)
                or between[0] == between[1]):
            raise o.fail("between", f"expected the names of two different rooms, got {between!r}")
        a, b = (v.strip().lower() for v in between)
        for name in (a, b):
            if name not in by_name:
                raise o.fail("between", f"no room '{name}'; rooms: {', '.join(by_name)}")
        o.prefix = f"doorways[{k}] ({a} - {b})."
        width = o.get("width_m", float)
        if width < MIN_DOORWAY_M:
            raise o.fail("width_m", f"a doorway must be at least {MIN_DOORWAY_M} m wide (the robot is 0.67 m "
                                    f"wide), got {width:g}")
        if width > MAX_DOORWAY_M:
            raise o.fail("width_m", f"at most {MAX_DOORWAY_M:g} m, got {width:g}")
        doors.append(_doorway(o, by_name[a], by_name[b], o.floats("centre_m", 2), width))
    return tuple(doors)


def _doorway(o: Reader, a: Room, b: Room, centre, width: float) -> Doorway:
    """The opening through the wall between `a` and `b` at `centre`."""
    for axis, lo, hi in (("x", 0, 2), ("y", 1, 3)):
        first, second = (a, b) if a.bounds[hi] <= b.bounds[lo] + 1e-9 else (b, a)
        face0, face1 = first.bounds[hi], second.bounds[lo]
        if face0 > face1 + 1e-9:
            continue  # not apart along this axis
        across = 1 - lo  # the other axis: 1 (y) for a passage along x, 0 (x) for one along y
        span0 = max(a.bounds[across], b.bounds[across])
        span1 = min(a.bounds[across + 2], b.bounds[across + 2])
        if span1 - span0 < width:
            break  # apart along this axis but side by side over less than the doorway's width
        if face1 - face0 > MAX_WALL_GAP_M:
            raise o.fail("between", f"the wall between '{a.name}' and '{b.name}' is {face1 - face0:.2f} m thick; "
                                    f"a doorway crosses at most {MAX_WALL_GAP_M} m")
        along, on = centre[across], centre[lo]
        if not (face0 - 1e-6 <= on <= face1 + 1e-6):
            raise o.fail("centre_m", f"{list(centre)} is not on the wall between '{a.name}' and '{b.name}' "
                                     f"({'xy'[lo]} = {face0:g} .. {face1:g})")
        if along - width / 2 < span0 - 1e-6 or along + width / 2 > span1 + 1e-6:
            raise o.fail("centre_m", f"a {width:g} m doorway at {'xy'[across]} = {along:g} does not fit the wall "
                                     f"the rooms share ({'xy'[across]} = {span0:g} .. {span1:g})")
        if axis == "x":
            opening = (face0, along - width / 2, face1, along + width / 2)
            mid = ((face0 + face1) / 2, along)
        else:
            opening = (along - width / 2, face0, along + width / 2, face1)
            mid = (along, (face0 + face1) / 2)
        return Doorway((a.name, b.name), mid, width, axis, opening)
    raise o.fail("between", f"rooms '{a.name}' and '{b.name}' share no wall at least {width:g} m long")


def check_connected(r: Reader, rooms: tuple[Room, ...], doors: tuple[Doorway, ...], start_room: str) -> None:
    """Every room not marked closed can be walked to from `start_room`; a closed room has no doorway."""
    index = {room.name: k for k, room in enumerate(rooms)}
    for j, d in enumerate(doors):
        for name in d.rooms:
            if rooms[index[name]].closed:
                raise r.fail(f"rooms[{index[name]}] ({name}).closed", f"marked closed, but doorways[{j}] leads into it")
    seen, todo = {start_room}, [start_room]
    while todo:
        here = todo.pop()
        for d in doors:
            if here in d.rooms and d.other(here) not in seen:
                seen.add(d.other(here))
                todo.append(d.other(here))
    for k, room in enumerate(rooms):
        if room.name not in seen and not room.closed:
            raise r.fail(f"rooms[{k}] ({room.name})", f"no doorway leads to it from the '{start_room}' (where the robot "
                                                      f"starts); add a [[doorways]] table or mark it closed = true")


def wall_rects(home: Rect, rooms: tuple[Room, ...], doors: tuple[Doorway, ...]) -> list[Rect]:
    """The home's interior walls as few rectangles: its outline less every room and opening.

    On the grid of every x and y where a room or an opening begins or ends, a cell is wall when its
    centre is on no floor; wall cells are merged into runs along x, and equal runs of neighbouring
    bands along y into one rectangle.
    """
    floors = [room.bounds for room in rooms] + [d.opening for d in doors]
    xs = sorted({home[0], home[2], *(f[0] for f in floors), *(f[2] for f in floors)})
    ys = sorted({home[1], home[3], *(f[1] for f in floors), *(f[3] for f in floors)})

    def solid(i: int, j: int) -> bool:
        x, y = (xs[j] + xs[j + 1]) / 2, (ys[i] + ys[i + 1]) / 2
        return not any(f[0] < x < f[2] and f[1] < y < f[3] for f in floors)

    open_rects: dict[tuple[int, int], list] = {}  # run (j0, j1) -> rectangle still growing along y
    out: list[Rect] = []
    for i in range(len(ys) - 1):
        runs, j = [], 0
        while j < len(xs) - 1:
            if solid(i, j):
                j0 = j
                while j < len(xs) - 1 and solid(i, j):
                    j += 1
                runs.append((j0, j))
            else:
                j += 1
        grown = {}
        for run in runs:
            rect = open_rects.pop(run, None) or [xs[run[0]], ys[i], xs[run[1]], ys[i]]
            rect[3] = ys[i + 1]
            grown[run] = rect
        out += [tuple(rect) for rect in open_rects.values()]
        open_rects = grown
    out += [tuple(rect) for rect in open_rects.values()]
    return [tuple(round(v, 6) for v in rect) for rect in out if rect[2] - rect[0] > 1e-6 and rect[3] - rect[1] > 1e-6]


def room_at(rooms: tuple[Room, ...], x: float, y: float) -> Room | None:
    """The room whose floor holds (x, y); None in a wall or a doorway's opening."""
    for room in rooms:
        if room.contains(x, y):
            return room
    return None


def free_point(room: Room, doors: tuple[Doorway, ...], obstacles, clearance_m: float) -> tuple[float, float]:
    """A goal point for `room`: its centre when `clearance_m` [m] from every obstacle and wall, else
    the inside of one of its doorways, else the most open point of a 10 cm lattice over its floor."""
    def clear(p) -> float:
        x0, y0, x1, y1 = room.bounds
        edge = min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1])
        return min([edge, *(o.distance_to(*p) for o in obstacles)])

    candidates = [room.centre] + [d.inside(room) for d in doors if room.name in d.rooms]
    for p in candidates:
        if clear(p) >= clearance_m:
            return (round(p[0], 3), round(p[1], 3))
    x0, y0, x1, y1 = room.bounds
    lattice = [(x0 + 0.05 + 0.1 * i, y0 + 0.05 + 0.1 * j)
               for i in range(max(1, int((x1 - x0) / 0.1))) for j in range(max(1, int((y1 - y0) / 0.1)))]
    best = max(lattice, key=lambda p: (round(clear(p), 3), -math.dist(p, room.centre)))
    return (round(best[0], 3), round(best[1], 3))


def polygon_overlap_m(p, q) -> float:
    """How deep two convex polygons overlap [m] (separating axes): <= 0 when they are apart or touch."""
    depth = math.inf
    for poly in (p, q):
        n = len(poly)
        for k in range(n):
            (ax, ay), (bx, by) = poly[k], poly[(k + 1) % n]
            nx, ny = ay - by, bx - ax
            norm = math.hypot(nx, ny)
            if norm < 1e-12:
                continue
            nx, ny = nx / norm, ny / norm
            pp = [x * nx + y * ny for x, y in p]
            qq = [x * nx + y * ny for x, y in q]
            depth = min(depth, min(max(pp), max(qq)) - max(min(pp), min(qq)))
            if depth <= 0:
                return depth
    return depth
