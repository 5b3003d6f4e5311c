"""The drives' and the planner's settings: passed in, parsed from `bench --set`, in force
everywhere they are used, and recorded in bench.json and in the records."""
import ast
import json
from dataclasses import fields
from pathlib import Path

import pytest

from llmnav_local.errors import UserError
from llmnav_local.robotics.costgrid import PlannerSettings
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.planners import cost_grid_of
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.sim.drive_settings import DriveSettings, PaperSettings, RobustSettings, parse_sets
from llmnav_local.sim.drives.robust import RobustDrive
from llmnav_local.sim.world import World

PACKAGE = Path(__file__).resolve().parents[2] / "llmnav_local"


def room():
    return parse_scene({"name": "t", "size_m": [6.0, 4.0], "objects": [
        {"name": "box", "category": "x", "centre_m": [2.8, 1.8], "size_m": [0.2, 0.2, 0.3]}]})


def test_set_parses_each_prefix_and_type():
    s = parse_sets(["ROBUST.turn_clearance_m=0.3", "ROBUST.max_rounds=5", "ROBUST.use_motion_model=false",
                    "ROBUST.make_room_steps_m=0.1,0.2", "PAPER.stuck_window_s=6", "PLANNER.shortening=lookahead"])
    assert s.robust.turn_clearance_m == 0.3 and s.robust.max_rounds == 5 and s.robust.use_motion_model is False
    assert s.robust.make_room_steps_m == (0.1, 0.2) and s.paper.stuck_window_s == 6.0
    assert s.planner.shortening == "lookahead"
    assert s.overrides() == {"PAPER.stuck_window_s": 6.0, "PLANNER.shortening": "lookahead",
                             "ROBUST.make_room_steps_m": (0.1, 0.2), "ROBUST.max_rounds": 5,
                             "ROBUST.turn_clearance_m": 0.3, "ROBUST.use_motion_model": False}
    assert DriveSettings().overrides() == {} and parse_sets([]) == DriveSettings()


@pytest.mark.parametrize("item, message", [
    ("turn_clearance_m=0.3", "write PREFIX.name=value, PREFIX one of ROBUST, PAPER, PLANNER"),
    ("ROBUST.turn_clearance=0.3", "ROBUST has no setting 'turn_clearance'"),
    ("ROBUST.max_rounds=two", "--set ROBUST.max_rounds: 'two' is not a int"),
    ("ROBUST.use_motion_model=maybe", "'maybe' is not a bool"),
    ("PLANNER.shortening=theta", "shortening must be any-angle or lookahead"),
])
def test_a_bad_set_says_what_is_wrong(item, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_sets([item])


def test_no_setting_is_also_a_module_constant():
    # a module-level copy of a setting (TURN_CLEARANCE_M, COST_PENALTY, ...) would be a number
    # that --set does not change: there is none in the package
    names = {f.name.upper() for cls in (RobustSettings, PaperSettings, PlannerSettings) for f in fields(cls)}
    found = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
            found += [f"{path.name}: {t.id}" for t in targets if isinstance(t, ast.Name) and t.id in names]
    assert found == []


def test_turn_clearance_set_reaches_both_of_its_uses():
    # the robot 0.59 m from the wall at x = 3 (its front 9 cm), facing it: a sharp turn there is "near furniture"
    # with the default 0.75 m, not with 0.3 m; and making room is needed there only with 0.75 m
    settings = parse_sets(["ROBUST.turn_clearance_m=0.3", "ROBUST.use_motion_model=false"])
    geometric = parse_sets(["ROBUST.use_motion_model=false"])
    with World(room(), start=(2.41, -0.6, 0.0), planner="robust", settings=settings) as w:
        assert w.driver.settings.turn_clearance_m == 0.3
        cg = cost_grid_of(build_occupancy(w.scene))
        made = {}
        for name, s in (("set", settings), ("default", geometric)):
            w.reset_pose(2.41, -0.6, 0.0)
            d = RobustDrive(w, cg, [(2.41, -0.6), (2.25, 1.0)], (2.25, 1.0), settings=s.robust, scan=False)
            here = d.clearance(d.pose.x, d.pose.y)
            assert 0.3 < here < 0.75, here
            cmd = d.follower.step(d.pose.x, d.pose.y, d.pose.yaw, 0.0, 1 / 30)
            assert abs(cmd.e_theta) > s.robust.sharp_turn_rad  # a quarter turn to the left
            handled = d._sharp_turn_handled(cmd, d.pose.x, d.pose.y)
            made[name] = (handled, d.b["make_room"].count + d.b["careful_turn"].count, [e["kind"] for e in d.log])
            if name == "set":
                assert d.b["make_room"].run("test", cmd) is False and d.b["make_room"].count == 0  # make_room's own test of the clearance
        assert made["set"] == (False, 0, []), made  # 0.3 m: neither the turn check nor making room
        assert made["default"][0] and made["default"][1] == 1, made


def test_bench_records_its_settings_and_keeps_one_setting_per_folder(tmp_path):
    from llmnav_local.bench.runner import run_bench

    settings = parse_sets(["ROBUST.turn_clearance_m=0.3"])
    run = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=1, progress=False, settings=settings)
    manifest = json.loads((tmp_path / "bench.json").read_text())
    assert manifest["settings"]["ROBUST"]["turn_clearance_m"] == 0.3
    assert manifest["settings"]["PLANNER"] == {f.name: getattr(PlannerSettings(), f.name) for f in fields(PlannerSettings)}
    assert [r["settings"] for r in run.records] == [{"ROBUST.turn_clearance_m": 0.3}]
    with pytest.raises(UserError, match="other --set settings"):
        run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=2, progress=False)
