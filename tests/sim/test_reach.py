"""Issue #23's shortcuts in the simulator give the answers of the queries they skip: the reach map
(contacts and clearances asked only of obstacles within reach), the range scan skipped where it
cannot mark anything, and the world's own clearance standing in for the synced model's."""
import math

import numpy as np
import pybullet as pb
import pytest

from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.planners import cost_grid_of
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.drive_settings import DriveSettings, RobustSettings
from llmnav_local.sim.drives.robust import scan_can_mark
from llmnav_local.sim.motion_model import CLEARANCE_CAP_M, MotionModel
from llmnav_local.sim.world import World


def _full_clearance(w, limit):
    """The clearance asked of every obstacle (no reach map)."""
    best = limit
    for b in w.obstacles:
        for pt in pb.getClosestPoints(w.robot, b, limit, physicsClientId=w.client):
            best = min(best, pt[8])
    return best


def _full_touching(w):
    return {pt[2] for pt in pb.getContactPoints(bodyA=w.robot, physicsClientId=w.client) if pt[2] in w.obstacles}


@pytest.fixture(scope="module", params=["kitchen", "bedroom"])
def world(request):
    with World(load_scene(request.param), planner="robust") as w:
        yield w


def _poses(w, n, rng):
    xmin, ymin, xmax, ymax = w.scene.bounds
    return [(rng.uniform(xmin + 0.3, xmax - 0.3), rng.uniform(ymin + 0.3, ymax - 0.3), rng.uniform(-math.pi, math.pi))
            for _ in range(n)]


def test_the_reach_map_never_leaves_out_an_obstacle_a_query_would_find(world):
    rng = np.random.default_rng(23)
    near, touched = 0, 0
    for x, y, yaw in _poses(world, 150, rng):
        world.reset_pose(x, y, yaw)  # settles: against or inside furniture, contacts appear
        world.set_wheels(0.6, -0.6)
        world.step(3)
        full = _full_touching(world)
        touched += bool(full)
        assert world.can_touch() or not full
        assert set(world._touching) == full  # _count_contacts after the step, through the map
        for limit in (CLEARANCE_CAP_M, 0.0, 1.5):
            c = world.clearance(limit)
            assert c == _full_clearance(world, limit)
            near += c < limit
    assert touched >= 5 and near >= 30  # the poses include contacts and near misses


def test_the_worlds_clearance_is_the_synced_models(world):
    m = MotionModel.of(world)
    rng = np.random.default_rng(5)
    for x, y, yaw in _poses(world, 40, rng):
        world.reset_pose(x, y, yaw)
        world.set_wheels(0.3, 0.5)
        world.step(4)
        m.sync(world)
        assert world.clearance(CLEARANCE_CAP_M) == m.clearance()


def test_scan_is_skipped_only_where_no_hit_could_mark(world):
    s = RobustSettings()
    cg = cost_grid_of(build_occupancy(world.scene), DriveSettings().planner)
    assert not scan_can_mark(world, cg, s.new_obstacle_m)  # the map holds every body of the world
    # no hit of the real scan, anywhere, would have been marked
    rng = np.random.default_rng(1)
    for x, y, yaw in _poses(world, 60, rng):
        world.reset_pose(x, y, yaw)
        pts = world.scan()
        if pts:
            i, j = cg.base.to_cells(pts)
            ok = (i >= 0) & (i < cg.shape[0]) & (j >= 0) & (j < cg.shape[1])
            assert not (cg.dist[i[ok], j[ok]] > s.new_obstacle_m).any()
    # a thinner threshold than the map's cells can answer, and an unmapped box, bring the scan back
    assert scan_can_mark(world, cg, 0.0)


def test_an_unmapped_box_brings_the_scan_back():
    scene = load_scene("kitchen")
    cg = cost_grid_of(build_occupancy(scene), DriveSettings().planner)
    with World(scene, planner="robust") as w:
        assert not scan_can_mark(w, cg, RobustSettings().new_obstacle_m)
        w.add_box((scene.robot_start[0] + 1.0, scene.robot_start[1]), (0.3, 0.3, 0.5))
        assert scan_can_mark(w, cg, RobustSettings().new_obstacle_m)
