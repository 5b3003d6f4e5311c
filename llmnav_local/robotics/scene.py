"""Household scenes as data: one TOML file per scene in `scenes/`, validated on load.

Frame: x to the right, y up, metres, the room's interior centred on the origin, so the floor
spans [-width/2, width/2] x [-depth/2, depth/2]. Walls stand just outside that rectangle.

Schema (every key checked, errors name the file and the field)::

    name = "kitchen"                 # identifier, [a-z0-9_]
    title = "Kitchen"                # shown to people
    size_m = [8.0, 6.5]              # interior width (x), depth (y)
    wall_thickness_m = 0.15          # optional, default 0.15
    wall_height_m = 1.0              # optional, default 1.0
    robot_start = [0.0, 0.0, 0.0]    # optional default pose x, y, yaw_deg

    [[objects]]
    name = "fridge"                  # unique in the scene, plain words allowed ("dining table")
    aliases = ["refrigerator"]       # other words people use
    category = "appliance"
    shape = "box"                    # "box" or "cylinder"
    centre_m = [3.6, 2.8]            # footprint centre
    size_m = [0.8, 0.7, 1.8]         # box: x, y, height; cylinder: diameter, diameter, height
    yaw_deg = 0.0                    # optional rotation of the footprint
    colour = [0.9, 0.9, 0.95]        # RGB in [0, 1]
    uses = ["drink", "cold food"]    # optional: needs it serves ("I'm thirsty")

A home (several rooms, doorways, each object's `room`) adds `[[rooms]]` and `[[doorways]]`
tables: see `robotics.rooms`. There a name may repeat across rooms (two lamps); `find` then
answers None and `matches` every candidate, and "bedroom lamp" picks one.
"""
from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from llmnav_local.errors import SceneError
from llmnav_local.paths import data_path
from llmnav_local.robotics.rooms import (
    Doorway,
    Room,
    check_connected,
    free_point,
    parse_doorways,
    parse_rooms,
    polygon_overlap_m,
    room_at,
    wall_rects,
)
from llmnav_local.robotics.scene_object import (  # noqa: F401
    ARTICLES,
    SceneObject,
    normalize_word,
    strip_article,
)
from llmnav_local.robotics.scene_reader import MAX_TEXT_CHARS, MAX_WORDS  # noqa: F401
from llmnav_local.robotics.scene_reader import Reader as _Reader

_NAME_RE = re.compile(r"^[a-z0-9_]{1,64}$")
SCENE_NAME_RE = _NAME_RE  # a scene name, never a path (transcripts and records name scenes this way)
_OBJ_NAME_RE = re.compile(r"^[a-z][a-z0-9 ]*[a-z0-9]$")
SHAPES = ("box", "cylinder")

# Limits, checked when a scene is loaded, before any grid, simulator body or prompt is made.
# The planner's grid has cells of GRID_CELL_M plus one wall cell on each side; its memory grows
# with the cell count (about GRID_BYTES_PER_CELL while the map is rasterised and planned on), and
# rasterising costs cells x objects, so both are bounded (see docs/design.md, "Bad input, faults and limits").
GRID_CELL_M = 0.05  # = robotics.grid.DEFAULT_RESOLUTION_M
MAX_GRID_CELLS = 1_000_000  # e.g. 49 x 49 m, or 99 x 24 m
GRID_BYTES_PER_CELL = 200  # rasterising (float64 coordinate arrays and temporaries) and A* (its dicts)
MIN_ROOM_M = 1.5  # the Husky (0.99 x 0.67 m) must fit and turn
MAX_OBJECTS = 400  # a whole house is well under it; the goal decision shortlists past 12
MAX_WALL_THICKNESS_M, MAX_HEIGHT_M = 2.0, 20.0
# words the goal decision gives a meaning of its own: "none" is the candidate "nothing here matches",
# "point" starts a point goal, "neither" answers a question; an object called so would be mistaken
RESERVED_WORDS = frozenset({"none", "none of them", "nothing", "neither", "point", "all goals reached"})
MAX_SCENE_BYTES = 5_000_000  # a scene at the object limit is about 30 kB


def grid_cells(width: float, depth: float, cell_m: float = GRID_CELL_M) -> int:
    """Cells of the planner's grid for a width x depth m interior (one wall cell each side)."""
    return (math.ceil(width / cell_m) + 2) * (math.ceil(depth / cell_m) + 2)


@dataclass(frozen=True)
class Scene:
    name: str
    title: str
    width: float  # [m] interior, along x
    depth: float  # [m] interior, along y
    objects: tuple[SceneObject, ...]
    wall_thickness: float = 0.15  # [m]
    wall_height: float = 1.0  # [m]
    robot_start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x [m], y [m], yaw [deg]
    source: str = ""
    rooms: tuple[Room, ...] = ()  # a home's rooms; () for a single room
    doorways: tuple[Doorway, ...] = ()
    walls: tuple[SceneObject, ...] = ()  # a home's interior walls, as boxes (the outer four are `bounds`)
    _lookup: dict = field(default_factory=dict, repr=False, compare=False)  # word -> objects it may mean

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Interior floor rectangle (x_min, y_min, x_max, y_max) [m]."""
        return (-self.width / 2, -self.depth / 2, self.width / 2, self.depth / 2)

    @property
    def obstacles(self) -> tuple[SceneObject, ...]:
        """Everything the robot can hit inside the outer walls: the furniture, then the interior walls."""
        return self.objects + self.walls

    def matches(self, word: str) -> tuple[SceneObject, ...]:
        """Every object a name or alias may mean ("lamp": one per room that has one); a room
        before or after it ("bedroom lamp", "lamp in the bedroom") picks that room's."""
        return self._lookup.get(normalize_word(word), ())

    def find(self, word: str) -> SceneObject | None:
        """The one object a word refers to (case, spaces and underscores ignored); None when it
        names none, or several (a name repeated across rooms: see `matches`)."""
        found = self.matches(word)
        return found[0] if len(found) == 1 else None

    def object(self, word: str) -> SceneObject:
        """Like `find`, but an unknown or ambiguous word raises `SceneError` saying which objects exist."""
        found = self.matches(word)
        if len(found) == 1:
            return found[0]
        if found:
            raise SceneError(f"'{word}' names {len(found)} objects in scene '{self.name}': "
                             f"{', '.join(self.label(o) for o in found)}; say which room")
        known = ", ".join(self.label(o) for o in self.objects)
        raise SceneError(f"no object '{word}' in scene '{self.name}'; objects: {known}")

    def label(self, obj: SceneObject) -> str:
        """A name that means `obj` alone: its name, or "<room> <name>" when another room has one too."""
        if obj.room is None or len(self.matches(obj.name)) == 1:
            return obj.name
        return f"{obj.room} {obj.name}"

    def room(self, name: str) -> Room:
        for room in self.rooms:
            if room.name == normalize_word(name):
                return room
        raise SceneError(f"no room '{name}' in scene '{self.name}'; rooms: {', '.join(r.name for r in self.rooms)}")

    def room_at(self, x: float, y: float) -> Room | None:
        """The room holding the point (x, y) [m]; None in a wall, a doorway or a single-room scene."""
        return room_at(self.rooms, x, y)

    def doorways_of(self, room: str) -> tuple[Doorway, ...]:
        """The doorways into `room`."""
        name = self.room(room).name
        return tuple(d for d in self.doorways if name in d.rooms)

    def room_goal(self, room: str, clearance_m: float = 0.45) -> tuple[float, float]:
        """A point [m] to drive to for "go to the <room>": its centre when `clearance_m` from every
        obstacle, else the inside of a doorway, else its most open point."""
        r = self.room(room)
        near = [o for o in self.obstacles if o.room in (None, r.name)]
        return free_point(r, self.doorways, near, clearance_m)


_SCENE_KEYS = {"name", "title", "size_m", "wall_thickness_m", "wall_height_m", "robot_start", "objects",
               "rooms", "doorways"}
_OBJECT_KEYS = {"name", "aliases", "category", "shape", "centre_m", "size_m", "yaw_deg", "colour", "uses", "room"}
OVERLAP_TOLERANCE_M = 0.01  # a home's furniture may touch (units in a row), not stand inside each other
WALL_COLOUR = (0.85, 0.83, 0.8)


def parse_scene(data: dict, source: str = "<scene>") -> Scene:
    """Validate a scene table (already parsed from TOML) and build the `Scene`."""
    r = _Reader(source, data)
    for key in data:
        if key not in _SCENE_KEYS:
            raise r.fail(key, f"unknown field (allowed: {', '.join(sorted(_SCENE_KEYS))})")
    head = _parse_header(r)
    rooms, doors, walls = _parse_home(r, head) if "rooms" in data else ((), (), ())
    if "doorways" in data and not rooms:
        raise r.fail("doorways", "doorways need [[rooms]] tables to lead between")
    objects = _parse_objects(r, data.get("objects"), head, rooms)
    lookup = _index_words(source, objects, bool(rooms))
    return Scene(name=head["name"], title=head["title"], width=head["width"], depth=head["depth"],
                 objects=objects, wall_thickness=head["wall_t"], wall_height=head["wall_h"],
                 robot_start=head["start"], source=source, rooms=rooms, doorways=doors, walls=walls,
                 _lookup=lookup)


def _parse_header(r: _Reader) -> dict:
    """The scene's own keys: name, title, size, walls and the robot's start."""
    name = r.get("name", str)
    if not _NAME_RE.match(name):
        raise r.fail("name", f"must match [a-z0-9_]+ (at most 64 characters), got {name!r}")
    title = r.get("title", str, name.replace("_", " ").title())
    width, depth = r.floats("size_m", 2, positive=True)
    if min(width, depth) < MIN_ROOM_M:
        raise r.fail("size_m", f"the room must be at least {MIN_ROOM_M} m on each side (the robot is "
                               f"0.99 x 0.67 m), got {width:g} x {depth:g} m")
    cells = grid_cells(width, depth)
    if cells > MAX_GRID_CELLS:
        raise r.fail("size_m", f"a {width:g} x {depth:g} m room needs {cells:,} grid cells of {GRID_CELL_M} m "
                               f"(about {cells * GRID_BYTES_PER_CELL / 1e9:.1f} GB to plan on); the limit is "
                               f"{MAX_GRID_CELLS:,} cells (about {MAX_GRID_CELLS * GRID_BYTES_PER_CELL / 1e9:.1f} GB), "
                               f"e.g. 49 x 49 m")
    wall_t = r.get("wall_thickness_m", float, 0.15)
    wall_h = r.get("wall_height_m", float, 1.0)
    for key, value, top in (("wall_thickness_m", wall_t, MAX_WALL_THICKNESS_M), ("wall_height_m", wall_h, MAX_HEIGHT_M)):
        if not 0 < value <= top:
            raise r.fail(key, f"must be > 0 and <= {top:g}, got {value}")
    start = r.floats("robot_start", 3, default=(0.0, 0.0, 0.0))
    if not (abs(start[0]) < width / 2 and abs(start[1]) < depth / 2):
        raise r.fail("robot_start", f"{start[:2]} is outside the {width} x {depth} m room")
    return {"name": name, "title": title, "width": width, "depth": depth, "wall_t": wall_t, "wall_h": wall_h,
            "start": start}


def _parse_home(r: _Reader, head: dict):
    """A home's rooms, doorways and the interior walls they leave (robotics.rooms)."""
    home = (-head["width"] / 2, -head["depth"] / 2, head["width"] / 2, head["depth"] / 2)
    rooms = parse_rooms(r, r.table.get("rooms"), home)
    doors = parse_doorways(r, r.table.get("doorways"), rooms)
    start = room_at(rooms, *head["start"][:2])
    if start is None:
        raise r.fail("robot_start", f"{list(head['start'][:2])} is in no room (inside a wall or a doorway)")
    check_connected(r, rooms, doors, start.name)
    walls = tuple(SceneObject(name="wall", aliases=(), category="wall", shape="box",
                              centre=((x0 + x1) / 2, (y0 + y1) / 2), size=(x1 - x0, y1 - y0, head["wall_h"]),
                              colour=WALL_COLOUR)
                  for x0, y0, x1, y1 in wall_rects(home, rooms, doors))
    return rooms, doors, walls


def _parse_objects(r: _Reader, raw_objects, head: dict, rooms: tuple[Room, ...]) -> tuple[SceneObject, ...]:
    if not isinstance(raw_objects, list) or not raw_objects:
        raise r.fail("objects", "need at least one [[objects]] table")
    if len(raw_objects) > MAX_OBJECTS:
        raise r.fail("objects", f"{len(raw_objects):,} objects; the limit is {MAX_OBJECTS} per scene")
    objects: list[SceneObject] = []
    for k, raw in enumerate(raw_objects):
        if not isinstance(raw, dict):
            raise r.fail(f"objects[{k}]", "must be a table")
        o = _Reader(r.source, raw, prefix=f"objects[{k}].")
        obj = _parse_object(o, raw, k, rooms)
        floor = next((room.bounds for room in rooms if room.name == obj.room), None) or \
            (-head["width"] / 2, -head["depth"] / 2, head["width"] / 2, head["depth"] / 2)
        _check_inside(o, obj, floor, f"room '{obj.room}'" if rooms else "the room")
        if rooms:
            _check_apart(o, obj, objects)
        objects.append(obj)
    return tuple(objects)


def _parse_object(o: _Reader, raw: dict, k: int, rooms: tuple[Room, ...]) -> SceneObject:
    for key in raw:
        if key not in _OBJECT_KEYS:
            raise o.fail(key, f"unknown field (allowed: {', '.join(sorted(_OBJECT_KEYS))})")
    oname = o.get("name", str).lower()
    o.prefix = f"objects[{k}] ({oname})."
    if not _OBJ_NAME_RE.match(oname):
        raise o.fail("name", f"use lower-case words, e.g. 'dining table', got {oname!r}")
    room = _object_room(o, raw, rooms)
    shape = o.get("shape", str, "box")
    if shape not in SHAPES:
        raise o.fail("shape", f"must be one of {SHAPES}, got {shape!r}")
    size = o.floats("size_m", 3, positive=True)
    if size[2] > MAX_HEIGHT_M:
        raise o.fail("size_m", f"the height must be at most {MAX_HEIGHT_M:g} m, got {size[2]:g}")
    if shape == "cylinder" and size[0] != size[1]:
        raise o.fail("size_m", f"a cylinder needs equal diameters, got {size[0]} and {size[1]}")
    return SceneObject(name=oname, aliases=o.strings("aliases"), category=o.get("category", str), shape=shape,
                       centre=o.floats("centre_m", 2), size=size, yaw_deg=o.get("yaw_deg", float, 0.0),
                       colour=o.floats("colour", 3, default=(0.6, 0.6, 0.6), unit=True), uses=o.strings("uses"),
                       room=room)


def _object_room(o: _Reader, raw: dict, rooms: tuple[Room, ...]) -> str | None:
    if not rooms:
        if "room" in raw:
            raise o.fail("room", "only objects of a scene with [[rooms]] name a room")
        return None
    room = o.get("room", str).lower()
    if room not in {r.name for r in rooms}:
        raise o.fail("room", f"no room '{room}'; rooms: {', '.join(r.name for r in rooms)}")
    return room


def _check_inside(o: _Reader, obj: SceneObject, floor, where: str) -> None:
    xmin, ymin, xmax, ymax = floor
    for px, py in obj.footprint():
        if not (xmin - 1e-6 <= px <= xmax + 1e-6 and ymin - 1e-6 <= py <= ymax + 1e-6):
            raise o.fail("centre_m", f"footprint corner ({px:.2f}, {py:.2f}) is outside {where} "
                                     f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}]")


def _check_apart(o: _Reader, obj: SceneObject, placed: list[SceneObject]) -> None:
    """A home's furniture stands apart (touching at most): rooms are checked one object at a time."""
    mine = obj.footprint()
    for other in placed:
        if other.room == obj.room and polygon_overlap_m(mine, other.footprint()) > OVERLAP_TOLERANCE_M:
            raise o.fail("centre_m", f"the footprint overlaps '{other.name}' in the {obj.room}")


def _index_words(source: str, objects: tuple[SceneObject, ...], home: bool) -> dict:
    """Word -> the objects it may mean. A word names one object per room (per scene without rooms);
    in a home every word also has room-qualified forms ("bedroom lamp", "lamp in the bedroom")."""
    lookup: dict[str, tuple[SceneObject, ...]] = {}
    named: dict[tuple, SceneObject] = {}  # (room, word) -> the object it names there
    for k, obj in enumerate(objects):
        o = _Reader(source, {}, prefix=f"objects[{k}] ({obj.name}).")
        for idx, word in enumerate(obj.words):
            key = normalize_word(word)
            field_name = "name" if idx == 0 else "aliases"
            if not key:
                raise o.fail(field_name, f"{word!r} is empty once '_' and '-' are read as spaces")
            if (obj.room, key) in named:
                where = f" in the {obj.room}" if home else ""
                raise o.fail(field_name, f"'{word}' already names '{named[obj.room, key].name}'{where}")
            if key in RESERVED_WORDS:
                raise o.fail(field_name, f"'{word}' is a reserved word of the goal decision "
                                         f"({', '.join(sorted(RESERVED_WORDS))}); call the object otherwise")
            named[obj.room, key] = obj
            forms = [key] + ([f"{obj.room} {key}", f"{key} in {obj.room}", f"{key} in the {obj.room}"] if home else [])
            for form in forms:
                if obj not in lookup.get(form, ()):
                    lookup[form] = lookup.get(form, ()) + (obj,)
    return lookup


def load_scene_file(path: str | Path) -> Scene:
    """Load and validate one scene file."""
    path = Path(path)
    try:
        if path.is_dir():
            raise SceneError(f"{path}: is a folder, not a scene file")
        with path.open("rb") as f:
            raw = f.read(MAX_SCENE_BYTES + 1)
    except OSError as exc:
        raise SceneError(f"{path}: cannot read scene file ({exc.strerror or exc})") from None
    except ValueError as exc:  # a NUL byte in the name
        raise SceneError(f"{path!r}: not a usable path ({exc})") from None
    if len(raw) > MAX_SCENE_BYTES:
        raise SceneError(f"{path}: larger than {MAX_SCENE_BYTES:,} bytes; not a scene file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    return parse_scene(data, source=str(path))


def scene_dirs() -> list[Path]:
    """Folders searched for scenes: the shipped `scenes/`, then $LLMNAV_SCENES (os.pathsep list)."""
    import os

    dirs = [data_path("scenes")]
    dirs += [Path(p) for p in os.environ.get("LLMNAV_SCENES", "").split(os.pathsep) if p]
    return dirs


def scene_files() -> dict[str, Path]:
    """Scene name (file stem) -> file, later folders overriding earlier ones."""
    found: dict[str, Path] = {}
    for d in scene_dirs():
        for f in sorted(Path(d).glob("*.toml")):
            found[f.stem] = f
    return found


def load_scene(name_or_path: str) -> Scene:
    """A scene by name (`kitchen`) or by path to a `.toml` file."""
    p = Path(name_or_path)
    try:
        is_file = p.suffix == ".toml" or p.exists()
    except (OSError, ValueError):  # a name too long for a path, a NUL byte: not a file, so a name
        is_file = False
    if is_file:
        return load_scene_file(p)
    return load_scene_name(name_or_path)


def load_scene_name(name: str) -> Scene:
    """A scene by its name only (`kitchen`), never a path: for names read from files
    (transcripts, benchmark records), so a file cannot make us read another file."""
    files = scene_files()
    if not isinstance(name, str) or name not in files:  # the keys are file stems: never a path
        shown = str(name) if len(str(name)) <= 80 else str(name)[:80] + " ..."
        raise SceneError(f"unknown scene '{shown}'; available: {', '.join(sorted(files))}")
    return load_scene_file(files[name])
