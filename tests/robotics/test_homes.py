"""Homes: scenes with rooms, doorways and objects that belong to a room (robotics.rooms)."""
import copy

import numpy as np
import pytest

from llmnav_local.errors import SceneError
from llmnav_local.robotics.astar import cell_centres, reachable_mask
from llmnav_local.robotics.costgrid import INSCRIBED, CostGrid, plan_on_cost
from llmnav_local.robotics.grid import DOORWAY_INFLATION_M, OccupancyGrid, build_occupancy
from llmnav_local.robotics.rooms import MIN_DOORWAY_M, polygon_overlap_m, wall_rects
from llmnav_local.robotics.scene import load_scene, parse_scene

HOMES = ("flat", "house")


def two_rooms(door_width=0.9, **extra):
    """An 8 x 4 m home: a west and an east room, a 0.1 m wall at x = 0 with a doorway at y = 0."""
    data = {
        "name": "two", "size_m": [8.0, 4.0], "robot_start": [-2.5, 0.0, 0.0],
        "rooms": [{"name": "west room", "bounds_m": [-4.0, -2.0, -0.05, 2.0]},
                  {"name": "east room", "bounds_m": [0.05, -2.0, 4.0, 2.0]}],
        "doorways": [{"between": ["west room", "east room"], "centre_m": [0.0, 0.0], "width_m": door_width}],
        "objects": [
            {"name": "lamp", "room": "west room", "category": "light", "shape": "cylinder",
             "centre_m": [-3.6, 1.6], "size_m": [0.4, 0.4, 1.5]},
            {"name": "lamp", "room": "east room", "category": "light", "shape": "cylinder",
             "centre_m": [3.6, 1.6], "size_m": [0.4, 0.4, 1.5]},
            {"name": "sofa", "aliases": ["couch"], "room": "east room", "category": "seating",
             "centre_m": [2.0, -1.5], "size_m": [2.0, 0.9, 0.8]},
        ],
    }
    data.update(extra)
    return data


def fails(data, source="<scene>"):
    with pytest.raises(SceneError) as e:
        parse_scene(data, source)
    return str(e.value)


# --- the format and its validation ----------------------------------------------------------------

def test_a_home_has_its_rooms_doorway_and_each_objects_room():
    s = parse_scene(two_rooms())
    assert [r.name for r in s.rooms] == ["west room", "east room"]
    (d,) = s.doorways
    assert d.axis == "x" and d.width == 0.9
    assert d.opening == (-0.05, -0.45, 0.05, 0.45)
    assert [o.room for o in s.objects] == ["west room", "east room", "east room"]


def test_the_wall_between_two_rooms_is_two_boxes_beside_the_doorway():
    s = parse_scene(two_rooms())
    assert sorted(wall_rects((-4, -2, 4, 2), s.rooms, s.doorways)) == [
        (-0.05, -2.0, 0.05, -0.45), (-0.05, 0.45, 0.05, 2.0)]
    assert [w.name for w in s.walls] == ["wall", "wall"]
    assert s.obstacles == s.objects + s.walls


def test_single_room_objects_have_no_room():
    s = load_scene("kitchen")
    assert {o.room for o in s.objects} == {None}
    assert s.rooms == () and s.walls == () and s.room_at(0.0, 0.0) is None


def test_a_doorway_narrower_than_the_minimum_is_an_error():
    msg = fails(two_rooms(door_width=0.75), "home.toml")
    assert msg == ("home.toml: doorways[0] (west room - east room).width_m: a doorway must be at least 0.8 m wide "
                   "(the robot is 0.67 m wide), got 0.75")
    assert MIN_DOORWAY_M == 0.8


def test_a_room_without_a_door_is_an_error_unless_it_is_closed():
    msg = fails(two_rooms(doorways=[]), "home.toml")
    assert msg == ("home.toml: rooms[1] (east room): no doorway leads to it from the 'west room' (where the robot "
                   "starts); add a [[doorways]] table or mark it closed = true")
    data = two_rooms(doorways=[])
    data["rooms"][1]["closed"] = True
    data["objects"] = data["objects"][:1]
    assert parse_scene(data).rooms[1].closed


def test_a_closed_room_with_a_doorway_is_an_error():
    data = two_rooms()
    data["rooms"][1]["closed"] = True
    assert fails(data, "h") == "h: rooms[1] (east room).closed: marked closed, but doorways[0] leads into it"


def test_an_object_outside_its_room_is_an_error():
    data = two_rooms()
    data["objects"][2]["centre_m"] = [0.5, -1.5]  # the sofa's west end in the wall
    assert fails(data, "h") == ("h: objects[2] (sofa).centre_m: footprint corner (-0.50, -1.95) is outside "
                                "room 'east room' [0.05, 4] x [-2, 2]")


def test_objects_standing_inside_each_other_are_an_error():
    data = two_rooms()
    data["objects"].append({"name": "table", "room": "east room", "category": "table",
                            "centre_m": [2.5, -1.2], "size_m": [1.0, 0.6, 0.7]})
    assert fails(data, "h") == "h: objects[3] (table).centre_m: the footprint overlaps 'sofa' in the east room"


def test_a_name_twice_in_one_room_is_an_error_but_across_rooms_it_is_not():
    data = two_rooms()
    data["objects"][1]["room"] = "west room"
    data["objects"][1]["centre_m"] = [-3.6, -1.6]
    assert fails(data, "h") == "h: objects[1] (lamp).name: 'lamp' already names 'lamp' in the west room"


def test_reserved_words_are_errors_in_a_home_too():
    data = two_rooms()
    data["objects"][2]["aliases"] = ["nothing"]
    assert fails(data, "h").startswith("h: objects[2] (sofa).aliases: 'nothing' is a reserved word of the goal decision")


@pytest.mark.parametrize("change, message", [
    (lambda d: d["objects"][0].update(room="attic"),
     "h: objects[0] (lamp).room: no room 'attic'; rooms: west room, east room"),
    (lambda d: d["objects"][0].pop("room"), "h: objects[0] (lamp).room: missing (required)"),
    (lambda d: d["doorways"][0].update(centre_m=[0.0, 1.8]),
     "h: doorways[0] (west room - east room).centre_m: a 0.9 m doorway at y = 1.8 does not fit the wall the rooms "
     "share (y = -2 .. 2)"),
    (lambda d: d["doorways"][0].update(centre_m=[1.0, 0.0]),
     "h: doorways[0] (west room - east room).centre_m: [1.0, 0.0] is not on the wall between 'west room' and "
     "'east room' (x = -0.05 .. 0.05)"),
    (lambda d: d["doorways"][0].update(between=["west room", "loft"]),
     "h: doorways[0].between: no room 'loft'; rooms: west room, east room"),
    (lambda d: d["rooms"][1].update(bounds_m=[-1.0, -2.0, 4.0, 2.0]),
     "h: rooms[1] (east room).bounds_m: overlaps room 'west room' [-4.0, -2.0, -0.05, 2.0]"),
    (lambda d: d.update(robot_start=[0.0, 1.0, 0.0]),
     "h: robot_start: [0.0, 1.0] is in no room (inside a wall or a doorway)"),
])
def test_validation_names_the_file_the_table_and_the_field(change, message):
    data = copy.deepcopy(two_rooms())
    change(data)
    assert fails(data, "h") == message


def test_a_room_field_in_a_single_room_scene_is_an_error():
    data = {"name": "r", "size_m": [4.0, 4.0],
            "objects": [{"name": "box", "room": "kitchen", "category": "x", "centre_m": [0, 1], "size_m": [1, 1, 1]}]}
    assert fails(data, "r") == "r: objects[0] (box).room: only objects of a scene with [[rooms]] name a room"


def test_overlap_depth_of_two_squares():
    a = [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert polygon_overlap_m(a, [(0.8, 0), (2, 0), (2, 1), (0.8, 1)]) == pytest.approx(0.2)
    assert polygon_overlap_m(a, [(1, 0), (2, 0), (2, 1), (1, 1)]) <= 0  # touching


# --- words, rooms and goal points -----------------------------------------------------------------

def test_a_name_repeated_across_rooms_is_ambiguous_until_a_room_is_said():
    s = parse_scene(two_rooms())
    assert s.find("lamp") is None
    assert [o.room for o in s.matches("lamp")] == ["west room", "east room"]
    assert s.find("east room lamp").centre == (3.6, 1.6)
    assert s.find("lamp in the west room").centre == (-3.6, 1.6)
    assert s.find("couch").name == "sofa"  # a word used once needs no room
    assert [s.label(o) for o in s.objects] == ["west room lamp", "east room lamp", "sofa"]
    with pytest.raises(SceneError, match="'lamp' names 2 objects in scene 'two': west room lamp, east room lamp; say which room"):
        s.object("lamp")


def test_room_at_and_the_doorways_of_a_room():
    s = parse_scene(two_rooms())
    assert s.room_at(-1.0, 0.5).name == "west room"
    assert s.room_at(1.0, 0.5).name == "east room"
    assert s.room_at(0.0, 0.0) is None  # in the doorway
    assert s.room_at(0.0, 1.0) is None  # in the wall
    assert s.doorways_of("east room") == s.doorways


def test_room_goal_is_the_centre_or_else_the_inside_of_a_doorway():
    s = parse_scene(two_rooms())
    assert s.room_goal("west room") == (-2.025, 0.0)
    data = two_rooms()
    data["objects"].append({"name": "table", "room": "west room", "category": "table",
                            "centre_m": [-2.0, 0.0], "size_m": [1.2, 1.2, 0.7]})
    s = parse_scene(data)
    assert s.room_goal("west room") == (-0.65, 0.0)  # 0.6 m in from the opening at x = -0.05
    assert s.doorways[0].inside(s.room("east room")) == (0.65, 0.0)


# --- the map of a home -----------------------------------------------------------------------------

def test_the_doorway_is_open_on_the_map_with_its_narrower_inflation():
    s = parse_scene(two_rooms(door_width=0.8))
    g = build_occupancy(s)
    assert g.doorway is not None and g.doorway[g.to_cell((0.0, 0.0))]
    assert g.lethal[g.to_cell((0.0, 0.5))] == 1  # the wall beside the opening
    assert g.cells[g.to_cell((0.0, 0.0))] == 0  # 0.4 m from both jambs > DOORWAY_INFLATION_M
    assert g.cells[g.to_cell((0.0, 0.3))] == 1
    assert reachable_mask(g.cells, g.to_cell((-2.5, 0.0)))[g.to_cell((2.5, 0.0))]
    back = OccupancyGrid.from_json(g.to_json())
    assert (back.doorway == g.doorway).all() and back.doorway_inflation_m == DOORWAY_INFLATION_M


def test_the_robust_planner_goes_through_a_0_8_m_doorway_on_its_centre_line():
    s = parse_scene(two_rooms(door_width=0.8))
    cg = CostGrid.from_grid(build_occupancy(s))
    p = plan_on_cost(cg, (-2.5, 1.0), (2.5, -1.0))
    assert p.ok
    pts = [cg.to_world(c) for c in p.cells]
    crossing = [y for x, y in pts if -0.05 <= x <= 0.05]
    assert crossing and max(abs(y) for y in crossing) <= 0.05  # within a cell of the centre line
    assert max(int(cg.cost[c]) for c in p.cells) < INSCRIBED


def test_a_full_inflation_would_close_a_0_9_m_doorway():
    # why doorways have their own inflation: 0.45 m from both jambs leaves no cell of a 0.9 m opening
    s = parse_scene(two_rooms(door_width=0.9))
    g = build_occupancy(s)
    g.doorway = None
    cg = CostGrid.from_grid(g)
    assert cg.cost[cg.to_cell((0.0, 0.0))] >= INSCRIBED


@pytest.fixture(scope="module", params=HOMES)
def home(request):
    return load_scene(request.param)


def test_the_shipped_homes_are_homes(home):
    rooms = {r.name for r in home.rooms}
    assert all(o.room in rooms for o in home.objects)
    names = [o.name for o in home.objects]
    assert names.count("lamp") >= 2 and names.count("sink") >= 2 and names.count("chair") >= 3
    assert all(d.width >= 0.9 for d in home.doorways)
    if home.name == "flat":
        assert (home.width, home.depth) == (12.0, 9.0) and len(home.rooms) == 6 and len(home.objects) >= 60
    else:
        assert len(home.objects) >= 120 and len(home.rooms) > 6


def test_every_object_of_a_shipped_home_has_a_reachable_approach_point(home):
    g = build_occupancy(home)
    reach = reachable_mask(g.cells, g.to_cell(home.robot_start[:2]))
    X, Y = cell_centres(g)
    far = {home.label(o): round(float(np.where(reach, o.distance_array(X, Y), np.inf).min()), 2)
           for o in home.objects}
    assert {k: v for k, v in far.items() if v > g.inflation_m + 0.15} == {}
    for room in home.rooms:  # every room's goal point too
        assert reach[g.to_cell(home.room_goal(room.name))], room.name


def test_no_two_objects_of_a_shipped_home_overlap(home):
    for k, a in enumerate(home.objects):
        for b in home.objects[k + 1:]:
            if a.room == b.room:
                assert polygon_overlap_m(a.footprint(), b.footprint()) <= 0.01, (a.name, b.name)


def test_plan_scaling_prints_a_row_per_scene_with_its_cell_count():
    from typer.testing import CliRunner

    from llmnav_local.cli.app import app

    r = CliRunner().invoke(app, ["plan-scaling", "--scene", "bedroom", "--repeats", "1"])
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert lines[0].startswith("| scene | rooms | objects | grid cells |") and len(lines) == 3
    assert lines[2].startswith("| bedroom | 1 | 9 | 12,444 |")
