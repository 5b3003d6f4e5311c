"""Scene schema, loader validation and the navigability of the shipped scenes.

Only numpy and `llmnav_local.scene` / `llmnav_local.errors` are used here, so these tests do not
depend on the planner or the simulator. Run this file as a script to print the reachability
numbers of every shipped scene:

    python tests/test_scene.py
"""
from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from llmnav_local.errors import SceneError
from llmnav_local.robotics.scene import Scene, SceneObject, load_scene, load_scene_file, scene_files

SCENES = ("living_room", "kitchen", "bedroom", "bathroom", "office", "dining_room", "garage", "kids_room",
          "home_gym", "hallway")

# Navigability model (mirrors the planner's assumptions, kept local on purpose).
CELL = 0.05  # [m] grid resolution
INFLATE = 0.40  # [m] obstacle and wall inflation of the planner
APPROACH = 1.0  # [m] a reachable free cell this close to a footprint edge "reaches" the object
# Free floor after inflation / interior area. The 0.40 m wall band alone costs 27 % of a
# 6 x 5 m bedroom and an inflated double bed another 17 %, so the bedroom gets a lower bar.
MIN_FREE_RATIO = {"living_room": 0.55, "kitchen": 0.55, "bedroom": 0.40, "bathroom": 0.55, "office": 0.55,
                  "dining_room": 0.55, "garage": 0.45, "kids_room": 0.45, "home_gym": 0.45, "hallway": 0.45}
CONTACT = 0.05  # [m] a gap this small counts as "standing against" (wall or other piece)
CORRIDOR = 1.1  # [m] any other gap must be at least this wide
START_CLEARANCE = 0.8  # [m] robot_start to any footprint or wall
MIN_HEIGHT = 0.3  # [m] every object is an obstacle, nothing flat


# --------------------------------------------------------------------------- grid analysis


def cell_centres(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    xmin, ymin, xmax, ymax = scene.bounds
    nx, ny = int(round((xmax - xmin) / CELL)), int(round((ymax - ymin) / CELL))
    xs = xmin + (np.arange(nx) + 0.5) * CELL
    ys = ymin + (np.arange(ny) + 0.5) * CELL
    return np.meshgrid(xs, ys, indexing="ij")  # arrays [nx, ny]


def object_distances(scene: Scene, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """[n_objects, nx, ny] distance of every cell centre to every footprint (SceneObject.distance_to)."""
    out = np.empty((len(scene.objects),) + gx.shape)
    for k, obj in enumerate(scene.objects):
        out[k] = np.vectorize(obj.distance_to, otypes=[float])(gx, gy)
    return out


def wall_distance(scene: Scene, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    xmin, ymin, xmax, ymax = scene.bounds
    return np.minimum.reduce([gx - xmin, xmax - gx, gy - ymin, ymax - gy])


def label_components(free: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected component labels of the free cells (0 = blocked), and how many there are."""
    labels = np.zeros(free.shape, dtype=np.int32)
    nx, ny = free.shape
    n = 0
    for i0, j0 in zip(*np.nonzero(free)):
        if labels[i0, j0]:
            continue
        n += 1
        labels[i0, j0] = n
        queue = deque([(i0, j0)])
        while queue:
            i, j = queue.popleft()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < nx and 0 <= b < ny and free[a, b] and not labels[a, b]:
                    labels[a, b] = n
                    queue.append((a, b))
    return labels, n


def analyse(scene: Scene) -> dict:
    """Rasterise the scene, inflate, flood-fill from robot_start and measure reachability."""
    gx, gy = cell_centres(scene)
    dist = object_distances(scene, gx, gy)
    blocked = (wall_distance(scene, gx, gy) <= INFLATE) | (dist.min(axis=0) <= INFLATE)
    free = ~blocked
    labels, n_components = label_components(free)
    xmin, ymin, _, _ = scene.bounds
    sx, sy = scene.robot_start[0], scene.robot_start[1]
    si, sj = int((sx - xmin) / CELL), int((sy - ymin) / CELL)
    start_label = labels[si, sj]
    reachable = labels == start_label if start_label else np.zeros_like(free)
    approach = {}
    for k, obj in enumerate(scene.objects):
        d = dist[k][reachable]
        approach[obj.name] = float(d.min()) if d.size else math.inf
    return {
        "free_ratio": float(free.mean()),
        "components": n_components,
        "start_free": bool(start_label),
        "reachable_ratio": float(reachable.mean()),
        "approach": approach,
        "reachable": reachable,
        "grid": (gx, gy),
    }


_ANALYSES: dict[str, dict] = {}


def analysis(name: str) -> dict:
    if name not in _ANALYSES:
        _ANALYSES[name] = analyse(load_scene(name))
    return _ANALYSES[name]


# --------------------------------------------------------------------------- geometry helpers


def _overlap_sat(a: list, b: list) -> bool:
    """True when two convex polygons overlap with positive area (separating-axis test)."""
    for poly in (a, b):
        for k in range(len(poly)):
            (x1, y1), (x2, y2) = poly[k], poly[(k + 1) % len(poly)]
            nx, ny = y2 - y1, x1 - x2
            norm = math.hypot(nx, ny)
            nx, ny = nx / norm, ny / norm
            pa = [nx * x + ny * y for x, y in a]
            pb = [nx * x + ny * y for x, y in b]
            if max(pa) <= min(pb) + 1e-6 or max(pb) <= min(pa) + 1e-6:
                return False
    return True


def gap(a: SceneObject, b: SceneObject) -> float:
    """Distance [m] between two footprints (0 when they touch or overlap)."""
    fa, fb = a.footprint(), b.footprint()
    if _overlap_sat(fa, fb):
        return 0.0
    return min(min(b.distance_to(x, y) for x, y in fa), min(a.distance_to(x, y) for x, y in fb))


def wall_gaps(scene: Scene, obj: SceneObject) -> dict[str, float]:
    xmin, ymin, xmax, ymax = scene.bounds
    fp = obj.footprint()
    return {
        "west": min(x - xmin for x, _ in fp),
        "east": min(xmax - x for x, _ in fp),
        "south": min(y - ymin for _, y in fp),
        "north": min(ymax - y for _, y in fp),
    }


def _ok_gap(g: float) -> bool:
    return g <= CONTACT + 1e-6 or g >= CORRIDOR - 1e-6


def clusters(scene: Scene) -> list[list[SceneObject]]:
    """Groups of pieces that touch (gap <= CONTACT), e.g. a run of kitchen units or desk + chair."""
    objs = list(scene.objects)
    parent = list(range(len(objs)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, a in enumerate(objs):
        for j in range(i + 1, len(objs)):
            if gap(a, objs[j]) <= CONTACT + 1e-6:
                parent[root(j)] = root(i)
    groups: dict[int, list[SceneObject]] = {}
    for i, obj in enumerate(objs):
        groups.setdefault(root(i), []).append(obj)
    return list(groups.values())


def gap_problems(scene: Scene) -> list[str]:
    """Gaps that are neither a contact nor a corridor the inflated planner can use.

    Touching pieces form one cluster; the rule applies between clusters and between a cluster
    and each wall (a cluster touching a wall through any member stands against it)."""
    problems = []
    groups = clusters(scene)
    for k, group in enumerate(groups):
        names = "+".join(o.name for o in group)
        for side in ("west", "east", "south", "north"):
            g = min(wall_gaps(scene, o)[side] for o in group)
            if not _ok_gap(g):
                problems.append(f"{names} is {g:.2f} m from the {side} wall")
        for other in groups[k + 1:]:
            g = min(gap(a, b) for a in group for b in other)
            if not _ok_gap(g):
                problems.append(f"{names} and {'+'.join(o.name for o in other)} are {g:.2f} m apart")
    return problems


# --------------------------------------------------------------------------- shipped scenes


def test_shipped_scenes_are_found_by_name():
    files = scene_files()
    for name in SCENES:
        assert name in files


@pytest.mark.parametrize("name", SCENES)
def test_scene_loads_with_enough_real_objects(name):
    scene = load_scene(name)
    assert scene.name == name
    assert 8 <= len(scene.objects) <= 12
    for obj in scene.objects:
        assert obj.category
        assert obj.size[2] >= MIN_HEIGHT, f"{obj.name} is flat ({obj.size[2]} m)"
        assert obj.name == obj.name.lower()
        if obj.shape == "cylinder":
            assert obj.size[0] == obj.size[1], f"{obj.name}: cylinder needs equal diameters"
    assert any(obj.uses for obj in scene.objects)


def test_load_scene_by_name_and_aliases():
    kitchen = load_scene("kitchen")
    assert kitchen.name == "kitchen"
    fridge = kitchen.find("refrigerator")
    assert fridge is not None and fridge.name == "fridge"
    assert kitchen.find("Fridge") is fridge
    table = kitchen.find("Dining_Table")
    assert table is not None and table.name == "dining table"
    assert kitchen.find("  DINING   table ") is table
    assert kitchen.find("spaceship") is None
    with pytest.raises(SceneError, match="no object 'spaceship' in scene 'kitchen'"):
        kitchen.object("spaceship")
    assert "drink" in fridge.uses
    living = load_scene("living_room")
    assert living.find("couch") is living.find("sofa") is not None
    assert living.find("couch").name == "sofa"
    bedroom = load_scene("bedroom")
    assert bedroom.find("bed") is not None
    assert "sleep" in bedroom.object("bed").uses


def test_required_objects_present():
    required = {
        "living_room": ["sofa", "tv stand", "coffee table", "armchair", "bookshelf", "floor lamp",
                        "plant", "side table", "cabinet"],
        "kitchen": ["fridge", "dining table", "counter", "stove", "sink", "dishwasher"],
        "bedroom": ["bed", "wardrobe", "nightstand", "desk", "chair", "dresser", "lamp"],
    }
    for name, words in required.items():
        scene = load_scene(name)
        for word in words:
            assert scene.find(word) is not None, f"{name}: no {word}"
    assert load_scene("living_room").object("floor lamp").shape == "cylinder"
    assert load_scene("living_room").object("plant").shape == "cylinder"


def test_living_room_is_largest():
    areas = {name: load_scene(name).width * load_scene(name).depth for name in SCENES}
    assert areas["living_room"] > areas["kitchen"] > areas["bedroom"]


@pytest.mark.parametrize("name", SCENES)
def test_gaps_are_contacts_or_corridors(name):
    scene = load_scene(name)
    objs = scene.objects
    for i, a in enumerate(objs):
        for b in objs[i + 1:]:
            assert not _overlap_sat(a.footprint(), b.footprint()), f"{name}: {a.name} overlaps {b.name}"
    assert gap_problems(scene) == []


@pytest.mark.parametrize("name", SCENES)
def test_robot_start_is_in_open_floor(name):
    scene = load_scene(name)
    x, y, _ = scene.robot_start
    xmin, ymin, xmax, ymax = scene.bounds
    assert min(x - xmin, xmax - x, y - ymin, ymax - y) >= START_CLEARANCE
    for obj in scene.objects:
        assert obj.distance_to(x, y) >= START_CLEARANCE, f"{name}: start {obj.distance_to(x, y):.2f} m from {obj.name}"


@pytest.mark.parametrize("name", SCENES)
def test_free_floor_is_one_region_reaching_every_object(name):
    res = analysis(name)
    assert res["start_free"], f"{name}: robot_start is inside inflated obstacles"
    assert res["components"] == 1, f"{name}: free floor splits into {res['components']} regions"
    assert res["free_ratio"] >= MIN_FREE_RATIO[name], f"{name}: free ratio {res['free_ratio']:.2f}"
    for obj_name, d in res["approach"].items():
        assert d <= APPROACH, f"{name}: closest reachable cell is {d:.2f} m from {obj_name}"


# --------------------------------------------------------------------------- geometry answers


def test_box_rotated_90_footprint_and_distance():
    box = SceneObject(name="box", aliases=(), category="test", shape="box", centre=(1.0, 2.0),
                      size=(2.0, 1.0, 0.5), yaw_deg=90.0)
    fp = box.footprint()
    assert len(fp) == 4
    xs, ys = [p[0] for p in fp], [p[1] for p in fp]
    assert min(xs) == pytest.approx(0.5) and max(xs) == pytest.approx(1.5)
    assert min(ys) == pytest.approx(1.0) and max(ys) == pytest.approx(3.0)
    area2 = sum(fp[k][0] * fp[(k + 1) % 4][1] - fp[(k + 1) % 4][0] * fp[k][1] for k in range(4))
    assert area2 / 2 == pytest.approx(2.0)  # counter-clockwise, 2 x 1 m
    assert box.distance_to(1.0, 2.0) == 0.0
    assert box.distance_to(1.0, 2.9) == 0.0  # inside: the long side now runs along y
    assert box.distance_to(1.0, 4.0) == pytest.approx(1.0)
    assert box.distance_to(3.0, 2.0) == pytest.approx(1.5)
    assert box.distance_to(2.0, 0.0) == pytest.approx(math.hypot(0.5, 1.0))  # corner (1.5, 1.0)
    assert box.contains(1.6, 2.0, margin=0.1 + 1e-9)
    assert not box.contains(1.6, 2.0)


def test_cylinder_footprint_and_distance():
    cyl = SceneObject(name="lamp", aliases=(), category="test", shape="cylinder", centre=(-1.0, 0.5),
                      size=(0.6, 0.6, 1.5))
    fp = cyl.footprint()
    assert len(fp) == 24
    for x, y in fp:
        assert math.hypot(x + 1.0, y - 0.5) == pytest.approx(0.3)
    area2 = sum(fp[k][0] * fp[(k + 1) % 24][1] - fp[(k + 1) % 24][0] * fp[k][1] for k in range(24))
    assert area2 > 0  # counter-clockwise
    assert cyl.distance_to(-1.0, 0.5) == 0.0
    assert cyl.distance_to(-1.0, 0.7) == 0.0
    assert cyl.distance_to(1.0, 0.5) == pytest.approx(1.7)
    assert cyl.distance_to(-1.0 + 3.0, 0.5 + 4.0) == pytest.approx(4.7)


# --------------------------------------------------------------------------- loader validation

VALID = """\
name = "test_room"
title = "Test room"
size_m = [4.0, 3.0]
robot_start = [0.0, 0.0, 0.0]

[[objects]]
name = "fridge"
aliases = ["refrigerator"]
category = "appliance"
shape = "box"
centre_m = [1.5, 1.0]
size_m = [0.8, 0.7, 1.8]
colour = [0.9, 0.9, 0.95]
uses = ["drink"]

[[objects]]
name = "dining table"
aliases = ["table"]
category = "table"
shape = "box"
centre_m = [-1.0, -0.5]
size_m = [1.2, 0.8, 0.75]
"""


def write(tmp_path: Path, text: str, name: str = "room.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def expect_error(path: Path, field_text: str) -> str:
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    assert field_text in msg, msg
    return msg


def test_valid_file_loads(tmp_path):
    path = write(tmp_path, VALID)
    scene = load_scene_file(path)
    assert scene.name == "test_room" and len(scene.objects) == 2
    assert scene.source == str(path)
    assert scene.wall_thickness == 0.15 and scene.wall_height == 1.0  # defaults
    assert scene.object("table").name == "dining table"
    assert scene.object("dining table").colour == (0.6, 0.6, 0.6)  # default colour
    assert load_scene(str(path)).name == "test_room"  # a path works as well as a name


def test_missing_required_field(tmp_path):
    expect_error(write(tmp_path, VALID.replace('category = "appliance"\n', "")),
                 "objects[0] (fridge).category: missing (required)")
    expect_error(write(tmp_path, VALID.replace("size_m = [4.0, 3.0]\n", ""), "b.toml"),
                 ": size_m: missing (required)")


def test_unknown_field(tmp_path):
    expect_error(write(tmp_path, 'colour_scheme = "warm"\n' + VALID),
                 ": colour_scheme: unknown field")
    expect_error(write(tmp_path, VALID.replace('uses = ["drink"]', 'weight_kg = 80.0'), "b.toml"),
                 "objects[0].weight_kg: unknown field")


def test_wrong_type(tmp_path):
    expect_error(write(tmp_path, VALID.replace("size_m = [0.8, 0.7, 1.8]", 'size_m = "big"')),
                 "objects[0] (fridge).size_m: expected a list of 3 numbers")
    expect_error(write(tmp_path, VALID.replace('shape = "box"\ncentre_m = [-1.0',
                                               'shape = "box"\nyaw_deg = "north"\ncentre_m = [-1.0'),
                       "b.toml"),
                 "objects[1] (dining table).yaw_deg: expected a number")
    expect_error(write(tmp_path, VALID.replace('size_m = [4.0, 3.0]', 'size_m = [4.0, true]'), "c.toml"),
                 ": size_m: expected a list of 2 numbers")
    expect_error(write(tmp_path, VALID.replace('colour = [0.9, 0.9, 0.95]', 'colour = [230, 230, 240]'),
                       "d.toml"),
                 "objects[0] (fridge).colour: every value must be in [0, 1]")


def test_footprint_outside_room(tmp_path):
    expect_error(write(tmp_path, VALID.replace("centre_m = [1.5, 1.0]", "centre_m = [1.8, 1.0]")),
                 "objects[0] (fridge).centre_m: footprint corner")
    expect_error(write(tmp_path, VALID.replace("robot_start = [0.0, 0.0, 0.0]",
                                               "robot_start = [5.0, 0.0, 0.0]"), "b.toml"),
                 ": robot_start: ")


def test_duplicate_alias(tmp_path):
    text = VALID.replace('aliases = ["table"]', 'aliases = ["table", "Refrigerator"]')
    expect_error(write(tmp_path, text), "objects[1] (dining table).aliases: 'refrigerator' already names 'fridge'")
    text = VALID.replace('name = "dining table"', 'name = "fridge"')
    expect_error(write(tmp_path, text, "b.toml"), "objects[1] (fridge).name: 'fridge' already names 'fridge'")


def test_an_object_named_like_a_reserved_word_is_refused(tmp_path):
    text = VALID.replace('name = "dining table"', 'name = "none of them"')
    expect_error(write(tmp_path, text), "objects[1] (none of them).name: 'none of them' is a reserved word")
    text = VALID.replace('aliases = ["table"]', 'aliases = ["table", "Point"]')
    expect_error(write(tmp_path, text, "b.toml"), "objects[1] (dining table).aliases: 'point' is a reserved word")


def test_invalid_toml(tmp_path):
    expect_error(write(tmp_path, VALID + "\n[[objects]\nname = \n"), "not valid TOML")


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nowhere.toml", "cannot read scene file")
    with pytest.raises(SceneError, match="unknown scene 'attic'; available: .*kitchen"):
        load_scene("attic")


# --------------------------------------------------------------------------- script


def _mean_pair_distance(res: dict, n: int = 4000, seed: int = 0) -> float:
    """Mean straight-line distance between random reachable free points (a trajectory-length hint)."""
    gx, gy = res["grid"]
    pts = np.stack([gx[res["reachable"]], gy[res["reachable"]]], axis=1)
    rng = np.random.default_rng(seed)
    a, b = pts[rng.integers(len(pts), size=n)], pts[rng.integers(len(pts), size=n)]
    return float(np.linalg.norm(a - b, axis=1).mean())


if __name__ == "__main__":
    for scene_name in SCENES:
        sc = load_scene(scene_name)
        r = analyse(sc)
        worst = max(r["approach"], key=r["approach"].get)
        min_gap = min((gap(a, b), a.name, b.name) for i, a in enumerate(sc.objects) for b in sc.objects[i + 1:])
        print(f"{scene_name}: {sc.width} x {sc.depth} m, {len(sc.objects)} objects, "
              f"free {r['free_ratio']:.3f}, reachable {r['reachable_ratio']:.3f}, "
              f"components {r['components']}, start free {r['start_free']}, "
              f"worst approach {r['approach'][worst]:.3f} m ({worst}), "
              f"mean pair distance {_mean_pair_distance(r):.2f} m, "
              f"min object gap {min_gap[0]:.2f} m ({min_gap[1]} / {min_gap[2]})")
        for obj in sc.objects:
            print(f"    {obj.name:16s} approach {r['approach'][obj.name]:.3f} m")
        for problem in gap_problems(sc):
            print(f"    BAD {problem}")
