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
MAX_OBJECTS = 200
MAX_WORDS = 32  # aliases or uses of one object
MAX_TEXT_CHARS = 80  # a name, title, category, alias or use
MAX_WALL_THICKNESS_M, MAX_HEIGHT_M = 2.0, 20.0
# words the goal decision gives a meaning of its own: "none" is the candidate "nothing here matches",
# "point" starts a point goal, "neither" answers a question; an object called so would be mistaken
RESERVED_WORDS = frozenset({"none", "none of them", "nothing", "neither", "point", "all goals reached"})
MAX_SCENE_BYTES = 5_000_000  # a scene at the object limit is about 30 kB


def grid_cells(width: float, depth: float, cell_m: float = GRID_CELL_M) -> int:
    """Cells of the planner's grid for a width x depth m interior (one wall cell each side)."""
    return (math.ceil(width / cell_m) + 2) * (math.ceil(depth / cell_m) + 2)


@dataclass(frozen=True)
class SceneObject:
    name: str
    aliases: tuple[str, ...]
    category: str
    shape: str
    centre: tuple[float, float]  # [m]
    size: tuple[float, float, float]  # [m] x, y, height (cylinder: diameter, diameter, height)
    yaw_deg: float = 0.0
    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    uses: tuple[str, ...] = ()

    @property
    def words(self) -> tuple[str, ...]:
        """Every word a person may use for this object: its name first, then its aliases."""
        return (self.name, *self.aliases)

    def footprint(self) -> list[tuple[float, float]]:
        """Footprint polygon, counter-clockwise (a cylinder as a 24-gon)."""
        cx, cy = self.centre
        if self.shape == "cylinder":
            r = self.size[0] / 2
            return [(cx + r * math.cos(2 * math.pi * k / 24), cy + r * math.sin(2 * math.pi * k / 24))
                    for k in range(24)]
        hx, hy = self.size[0] / 2, self.size[1] / 2
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return [(cx + c * px - s * py, cy + s * px + c * py)
                for px, py in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]

    def distance_array(self, X, Y):
        """Vectorised `distance_to` over numpy arrays of x and y [m]."""
        import numpy as np

        cx, cy = self.centre
        if self.shape == "cylinder":
            return np.maximum(0.0, np.hypot(X - cx, Y - cy) - self.size[0] / 2)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx, ly = c * (X - cx) + s * (Y - cy), -s * (X - cx) + c * (Y - cy)
        return np.hypot(np.maximum(np.abs(lx) - self.size[0] / 2, 0.0),
                        np.maximum(np.abs(ly) - self.size[1] / 2, 0.0))

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside the footprint grown by `margin` [m]."""
        return self.distance_to(x, y) <= margin

    def distance_to(self, x: float, y: float) -> float:
        """Distance [m] from (x, y) to the footprint (0 inside)."""
        cx, cy = self.centre
        if self.shape == "cylinder":
            return max(0.0, math.hypot(x - cx, y - cy) - self.size[0] / 2)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx, ly = c * (x - cx) + s * (y - cy), -s * (x - cx) + c * (y - cy)
        dx, dy = max(abs(lx) - self.size[0] / 2, 0.0), max(abs(ly) - self.size[1] / 2, 0.0)
        return math.hypot(dx, dy)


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
    _lookup: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Interior floor rectangle (x_min, y_min, x_max, y_max) [m]."""
        return (-self.width / 2, -self.depth / 2, self.width / 2, self.depth / 2)

    def find(self, word: str) -> SceneObject | None:
        """The object a name or alias refers to (case, spaces and underscores ignored)."""
        return self._lookup.get(normalize_word(word))

    def object(self, word: str) -> SceneObject:
        """Like `find`, but an unknown word raises `SceneError` listing the known names."""
        obj = self.find(word)
        if obj is None:
            known = ", ".join(o.name for o in self.objects)
            raise SceneError(f"no object '{word}' in scene '{self.name}'; objects: {known}")
        return obj


ARTICLES = ("the ", "a ", "an ")


def strip_article(words: str) -> str:
    """`The couch ` -> "couch": lower case, one leading article dropped (goal texts, relations)."""
    words = words.strip().lower()
    for article in ARTICLES:
        if words.startswith(article):
            return words[len(article):].strip()
    return words


def normalize_word(word: str) -> str:
    return " ".join(word.replace("_", " ").replace("-", " ").lower().split())


class _Reader:
    """Typed access to a TOML table that reports `file: field: problem`."""

    def __init__(self, source: str, table: dict, prefix: str = ""):
        self.source, self.table, self.prefix = source, table, prefix

    def fail(self, key: str, msg: str) -> SceneError:
        return SceneError(f"{self.source}: {self.prefix}{key}: {msg}")

    def get(self, key, kind, default=...):
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing (required)")
            return default
        value = self.table[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise self.fail(key, f"expected a number, got {value!r}")
            return float(value)
        if kind is str:
            if not isinstance(value, str) or not value.strip():
                raise self.fail(key, f"expected a non-empty string, got {value!r}")
            if len(value.strip()) > MAX_TEXT_CHARS:
                raise self.fail(key, f"longer than {MAX_TEXT_CHARS} characters ({len(value.strip())})")
            return value.strip()
        raise AssertionError(kind)

    def floats(self, key, n, default=..., positive=False, unit=False):
        if key not in self.table and default is not ...:
            return default
        value = self.table.get(key, ...)
        if value is ...:
            raise self.fail(key, "missing (required)")
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise self.fail(key, f"expected a list of {n} numbers, got {value!r}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise self.fail(key, f"numbers must be finite, got {value!r}")
        if positive and any(v <= 0 for v in out):
            raise self.fail(key, f"every value must be > 0, got {value!r}")
        if unit and any(not 0 <= v <= 1 for v in out):
            raise self.fail(key, f"every value must be in [0, 1], got {value!r}")
        return out

    def strings(self, key):
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
            raise self.fail(key, f"expected a list of non-empty strings, got {value!r}")
        if len(value) > MAX_WORDS:
            raise self.fail(key, f"at most {MAX_WORDS} entries, got {len(value)}")
        if any(len(v.strip()) > MAX_TEXT_CHARS for v in value):
            raise self.fail(key, f"every entry must be at most {MAX_TEXT_CHARS} characters")
        return tuple(v.strip().lower() for v in value)


_SCENE_KEYS = {"name", "title", "size_m", "wall_thickness_m", "wall_height_m", "robot_start", "objects"}
_OBJECT_KEYS = {"name", "aliases", "category", "shape", "centre_m", "size_m", "yaw_deg", "colour", "uses"}


def parse_scene(data: dict, source: str = "<scene>") -> Scene:
    """Validate a scene table (already parsed from TOML) and build the `Scene`."""
    r = _Reader(source, data)
    for key in data:
        if key not in _SCENE_KEYS:
            raise r.fail(key, f"unknown field (allowed: {', '.join(sorted(_SCENE_KEYS))})")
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
    raw_objects = data.get("objects")
    if not isinstance(raw_objects, list) or not raw_objects:
        raise r.fail("objects", "need at least one [[objects]] table")
    if len(raw_objects) > MAX_OBJECTS:
        raise r.fail("objects", f"{len(raw_objects):,} objects; the limit is {MAX_OBJECTS} per scene")
    objects: list[SceneObject] = []
    lookup: dict[str, SceneObject] = {}
    for k, raw in enumerate(raw_objects):
        if not isinstance(raw, dict):
            raise r.fail(f"objects[{k}]", "must be a table")
        o = _Reader(source, raw, prefix=f"objects[{k}].")
        for key in raw:
            if key not in _OBJECT_KEYS:
                raise o.fail(key, f"unknown field (allowed: {', '.join(sorted(_OBJECT_KEYS))})")
        oname = o.get("name", str).lower()
        o.prefix = f"objects[{k}] ({oname})."
        if not _OBJ_NAME_RE.match(oname):
            raise o.fail("name", f"use lower-case words, e.g. 'dining table', got {oname!r}")
        shape = o.get("shape", str, "box")
        if shape not in SHAPES:
            raise o.fail("shape", f"must be one of {SHAPES}, got {shape!r}")
        size = o.floats("size_m", 3, positive=True)
        if size[2] > MAX_HEIGHT_M:
            raise o.fail("size_m", f"the height must be at most {MAX_HEIGHT_M:g} m, got {size[2]:g}")
        if shape == "cylinder" and size[0] != size[1]:
            raise o.fail("size_m", f"a cylinder needs equal diameters, got {size[0]} and {size[1]}")
        centre = o.floats("centre_m", 2)
        obj = SceneObject(
            name=oname,
            aliases=o.strings("aliases"),
            category=o.get("category", str),
            shape=shape,
            centre=centre,
            size=size,
            yaw_deg=o.get("yaw_deg", float, 0.0),
            colour=o.floats("colour", 3, default=(0.6, 0.6, 0.6), unit=True),
            uses=o.strings("uses"),
        )
        xmin, ymin, xmax, ymax = -width / 2, -depth / 2, width / 2, depth / 2
        for px, py in obj.footprint():
            if not (xmin - 1e-6 <= px <= xmax + 1e-6 and ymin - 1e-6 <= py <= ymax + 1e-6):
                raise o.fail("centre_m", f"footprint corner ({px:.2f}, {py:.2f}) is outside the room "
                                         f"[{xmin}, {xmax}] x [{ymin}, {ymax}]")
        for idx, word in enumerate(obj.words):
            key = normalize_word(word)
            field_name = "name" if idx == 0 else "aliases"
            if not key:
                raise o.fail(field_name, f"{word!r} is empty once '_' and '-' are read as spaces")
            if key in lookup:
                raise o.fail(field_name, f"'{word}' already names '{lookup[key].name}'")
            if key in RESERVED_WORDS:
                raise o.fail(field_name, f"'{word}' is a reserved word of the goal decision "
                                         f"({', '.join(sorted(RESERVED_WORDS))}); call the object otherwise")
            lookup[key] = obj
        objects.append(obj)
    return Scene(name=name, title=title, width=width, depth=depth, objects=tuple(objects),
                 wall_thickness=wall_t, wall_height=wall_h, robot_start=start, source=source,
                 _lookup=lookup)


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
