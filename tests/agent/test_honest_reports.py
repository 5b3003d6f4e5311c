"""Reports say what the simulator saw (a fake world here: this is about the report's logic):
a point goal inside furniture is moved to the nearest free point, and the report says so, with
the distance from the point that was asked; such a run is not an arrival."""
import math

from conftest import fake_session

from llmnav_local.agent.navtools import registry


def _go(session, goal):
    registry.call(session, "create_grid_map", {})
    path = registry.call(session, "plan_global_path", {"map_id": "map1", "goal": goal})
    registry.call(session, "motion_control", {"path_id": path["path_id"]})


def test_a_point_inside_furniture_is_reported_as_moved_and_not_as_arrived():
    session = fake_session("kitchen")
    fridge = session.scene.object("fridge")
    x, y = fridge.centre
    session.begin_instruction()
    _go(session, f"{x}, {y}")
    drive = session.drives[-1]
    assert drive["goal_moved"] and drive["arrived"]  # the drive reached the moved point ...
    report = session.report()
    assert report.startswith(f"({x:.2f}, {y:.2f}) is inside furniture or out of reach; stopped at the nearest free point")
    assert f"{drive['from_asked_m']:.2f} m from it" in report
    final = session.world.get_husky_position()
    assert math.isclose(drive["from_asked_m"], math.dist((final.x, final.y), (x, y)), abs_tol=0.01)
    assert drive["from_asked_m"] > 0.5
    assert not session.arrived()  # ... but not the point that was asked: `run` exits 2


def test_a_free_point_and_an_object_are_arrivals_as_before():
    session = fake_session("kitchen")
    session.begin_instruction()
    _go(session, "0.5, 0.0")
    assert session.report().startswith("Arrived at (0.50, 0.00) (") and session.arrived()
    session.begin_instruction()
    _go(session, "fridge")
    assert session.report().startswith("Arrived at the fridge (") and session.arrived()
