"""The controller in PyBullet: robot id, reaching goals, collisions, every object of every scene."""
import math
import subprocess
import sys

import numpy as np
import pytest

from llmnav_local.robotics.astar import reachable_mask
from llmnav_local.robotics.goals import Target, parse_target
from llmnav_local.sim.navigate import Navigator
from llmnav_local.robotics.scene import load_scene, parse_scene
from llmnav_local.sim.world import World


@pytest.fixture(scope="module", params=["living_room", "kitchen", "bedroom"])
def nav(request):
    n = Navigator(load_scene(request.param))
    yield n
    n.close()


def test_husky_is_body_1():
    scene = parse_scene({"name": "t", "size_m": [4, 4], "objects": [
        {"name": "box", "category": "x", "centre_m": [1.2, 1.2], "size_m": [0.5, 0.5, 0.5]}]})
    with World(scene, start=(0.0, 0.0, 0.5)) as w:
        assert w.robot == 1
        pose = w.get_husky_position()
        assert pose.yaw == pytest.approx(0.5, abs=0.02)
        assert math.hypot(pose.x, pose.y) < 0.02
        assert len(pose.quaternion) == 4


def test_driving_into_a_wall_counts_a_collision_and_gets_stuck():
    scene = parse_scene({"name": "t", "size_m": [4, 4], "objects": [
        {"name": "box", "category": "x", "centre_m": [1.5, 1.5], "size_m": [0.4, 0.4, 0.5]}]})
    with World(scene, start=(0.0, 0.0, 0.0), planner="paper") as w:  # the paper's drive: no recoveries
        r = w.drive([(0.0, 0.0), (3.0, 0.0)], timeout_s=20)  # the goal is past the wall at x = 2
        assert not r.arrived and r.reason == "stuck"
        assert r.collisions >= 1


def free_points(nav, n, rng):
    reach = reachable_mask(nav.grid.cells, nav.grid.to_cell(nav.scene.robot_start[:2]))
    ij = np.argwhere(reach)
    pick = ij[rng.choice(len(ij), n, replace=False)]
    return [nav.grid.to_world(tuple(int(v) for v in c)) for c in pick]


def test_reaches_goals_from_eight_headings(nav):
    """>= 8 start headings x >= 5 reachable goals per scene, in the physics simulator."""
    rng = np.random.default_rng(7)
    sx, sy = nav.scene.robot_start[:2]
    goals = [g for g in free_points(nav, 40, rng) if math.dist(g, (sx, sy)) > 1.5][:5]
    misses = []
    for k in range(8):
        for g in goals:
            res = nav.go(Target(xy=g), start=(sx, sy, k * math.pi / 4))
            assert res.drive.max_wheel_speed <= 1.0 + 1e-9
            if not res.success:
                misses.append((k, g, res.final_dist_m, res.drive.reason))
    assert not misses, misses


def test_every_object_reached(nav):
    failures = []
    for obj in nav.scene.objects:
        res = nav.go(Target(obj=obj), start=(*nav.scene.robot_start[:2], 0.0))
        if not res.success:
            failures.append((obj.name, res.final_dist_m, res.notes))
        assert obj.distance_to(*res.goal_xy) < 0.6  # the goal is next to the object
    assert not failures, failures


def test_parse_target(nav):
    assert parse_target(nav.scene, "1.0, -0.5").xy == (1.0, -0.5)
    obj = nav.scene.objects[0]
    assert parse_target(nav.scene, f"the {obj.aliases[0] if obj.aliases else obj.name}").obj == obj


def cli(*args):
    return subprocess.run([sys.executable, "-m", "llmnav_local.cli", *args], capture_output=True, text=True)


def test_cli_navigate_prints_metrics_and_png(tmp_path):
    r = cli("navigate", "--scene", "kitchen", "--to", "refrigerator", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "Kitchen: to fridge  SUCCESS" in r.stdout
    for field in ("trajectory length", "final distance", "collisions", "time"):
        assert field in r.stdout
    (png,) = tmp_path.glob("navigate_kitchen_fridge_*.png")  # a unique name per run (never overwritten)
    assert f"picture             {png}" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args,message", [
    (("--scene", "kitchen", "--to", "toaster"), "error: no object 'toaster' in scene 'kitchen'; objects: fridge"),
    (("--scene", "kitchen", "--to", "20,3"), "error: goal (20.0, 3.0) is off the map"),
    (("--scene", "attic", "--to", "car"), "error: unknown scene 'attic'; available: bathroom, bedroom, dining_room"),
])
def test_cli_navigate_bad_goal_is_a_clear_error(args, message, tmp_path):
    r = cli("navigate", *args, "--out", str(tmp_path))
    assert r.returncode == 1
    assert message in r.stderr
    assert "Traceback" not in r.stderr


def test_trials_are_deterministic_whatever_ran_before(nav):
    """A resumed benchmark must equal an uninterrupted one: reset_pose restores the physics."""
    sx, sy = nav.scene.robot_start[:2]
    target = Target(obj=nav.scene.objects[-1])
    first = nav.go(target, start=(sx, sy, 0.3)).summary()
    nav.go(Target(obj=nav.scene.objects[0]), start=(sx, sy, 2.0))
    again = nav.go(target, start=(sx, sy, 0.3)).summary()
    first.pop("wall_s"), again.pop("wall_s")
    assert first == again
