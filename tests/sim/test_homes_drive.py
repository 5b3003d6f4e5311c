"""The robust drive through a home's doorways in PyBullet: the narrowest doorway a scene may have
(0.8 m for a 0.67 m wide Husky), met head on and after a turn, without touching the frame."""
import pytest

from llmnav_local.robotics.goals import Target
from llmnav_local.robotics.scene import load_scene, parse_scene
from llmnav_local.sim.navigate import Navigator

from tests.robotics.test_homes import two_rooms


@pytest.mark.parametrize("start, goal", [
    ((-2.5, 0.0, 0.0), (2.5, 0.0)),  # straight through
    ((-2.5, 1.2, -90.0), (2.0, 0.6)),  # facing away from the door: turn, cross, turn again
])
def test_the_husky_drives_through_a_0_8_m_doorway_without_touching_it(start, goal):
    with Navigator(parse_scene(two_rooms(door_width=0.8)), planner="robust") as nav:
        r = nav.go(Target(xy=goal), start=(start[0], start[1], start[2] * 3.14159265 / 180))
    assert r.drive.reason == "arrived" and r.success
    assert r.drive.collisions == 0
    assert r.final_dist_m <= 0.3


def test_navigate_in_the_flat_three_rooms_away():
    # from the main bedroom through the hall and the living room into the kitchen
    flat = load_scene("flat")
    fridge = flat.object("fridge")
    assert flat.room_at(*flat.robot_start[:2]).name == "main bedroom" and fridge.room == "kitchen"
    with Navigator(flat, planner="robust") as nav:
        r = nav.go(Target(obj=fridge))
    assert r.drive.reason == "arrived" and r.success and r.drive.collisions == 0
    rooms = {flat.room_at(*p).name for p in r.drive.trajectory[::10] if flat.room_at(*p)}
    assert rooms == {"main bedroom", "hall", "living room", "kitchen"}
