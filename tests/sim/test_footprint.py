"""robotics.footprint's numbers are the simulator's (the links' boxes at rest), and its outline
clearance agrees with PyBullet's own distance between the robot and a box."""
import math

import pytest

from llmnav_local.robotics import footprint
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.sim.kinematics import _empty_world, footprint_corners
from llmnav_local.sim.world import World, pb


def test_the_footprint_constants_are_the_simulators():
    w = _empty_world()
    try:
        pts = footprint_corners(w)
    finally:
        w.close()
    chassis, wheels = pts[:4], pts[4:]
    xs, ys = [p[0] for p in chassis], [p[1] for p in chassis]
    assert min(xs) == pytest.approx(footprint.CHASSIS_X[0], abs=0.006)
    assert max(xs) == pytest.approx(footprint.CHASSIS_X[1], abs=0.006)
    assert max(abs(y) for y in ys) == pytest.approx(footprint.CHASSIS_HALF_Y, abs=0.006)
    assert max(abs(p[1]) for p in wheels) == pytest.approx(footprint.WHEEL_Y[1], abs=0.006)
    assert max(p[0] for p in wheels) == pytest.approx(footprint.WHEELS_X[1][1], abs=0.006)
    assert min(p[0] for p in wheels) == pytest.approx(footprint.WHEELS_X[0][0], abs=0.006)
    # the chassis is centred on the base origin (it was once read 0.087 m forward of it)
    assert abs(min(xs) + max(xs)) < 0.01
    assert footprint.RADIUS_M == pytest.approx(math.hypot(max(xs), max(ys)), abs=0.006)


@pytest.mark.parametrize("yaw", [0.0, 0.6, math.pi / 2, 2.5])
def test_outline_clearance_matches_pybullets_distance(yaw):
    scene = parse_scene({"name": "one_box", "size_m": [8, 8], "objects": [
        {"name": "box", "category": "x", "centre_m": [1.2, 0.3], "size_m": [0.6, 0.8, 0.5]}]})
    w = World(scene, start=(0.0, 0.0, yaw))
    try:
        p = w.get_husky_position()
        box = next(b for b, name in w.obstacles.items() if name == "box")
        sim = min(pt[8] for pt in pb.getClosestPoints(w.robot, box, 2.0, physicsClientId=w.client))
        ours = min(float(o.distance_array(*footprint.place(footprint.outline(0.01), p.x, p.y, p.yaw)).min())
                   for o in scene.objects)
    finally:
        w.close()
    assert ours == pytest.approx(sim, abs=0.015)
