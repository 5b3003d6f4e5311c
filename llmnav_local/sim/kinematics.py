"""Measure the Husky's real kinematics in PyBullet: achieved turn rate and footprint swing.

    .venv/bin/python -m llmnav_local.sim.kinematics

A skid-steered Husky does not turn like an ideal differential drive: its four wheels scrub
sideways, so an in-place turn at wheel speeds (-s, +s) yields less than the ideal 2 s / track.
And while it turns, its body (0.99 m x 0.67 m plus bumpers) sweeps a disc around a centre that
itself drifts. Both numbers come from running the simulator, never from the datasheet:

* turn rate: wheels at (-s, +s) for 4 s in an empty room; the yaw rate over the last 3 s over
  the ideal rate gives the ratio (`turn_ratio`).
* swing: during the same spin, every 1/30 s, the farthest corner of the robot's collision
  footprint (chassis box and wheels, `footprint_corners`) from the spin's start position; its
  maximum over the spin is `swing_radius_m`. This is the radius the robot needs
  free around it to turn in place, centre drift included.
* straight line: wheels at (v, v); achieved speed over commanded (`speed_ratio`).

`robotics.control.MEASURED` holds the numbers this printed (see its docstring); the robust
planner and controller use them, and tests/sim/test_kinematics.py re-measures and compares.
"""
from __future__ import annotations

import math

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as pb

from llmnav_local.robotics.control import HUSKY_TRACK_M
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.sim.settings import CONTROL_HZ, PHYSICS_HZ
from llmnav_local.sim.world import World


def _empty_world() -> World:
    return World(parse_scene({"name": "empty", "size_m": [8, 8], "objects": [
        {"name": "box", "category": "x", "centre_m": [3.5, 3.5], "size_m": [0.2, 0.2, 0.2]}]}), start=(0.0, 0.0, 0.0))


def footprint_corners(w: World) -> list[tuple[float, float]]:
    """Corners of the robot's collision footprint in the base frame [m], from the simulator.

    Each link's axis-aligned box with the robot at rest at the origin facing +x: exact for the
    chassis box and for a wheel whose axle lies along y. (The chassis' collision shape is offset
    forward of its link's inertial frame, and that frame sits behind the base origin by the
    same amount; the box in the world is what counts.) robotics.footprint holds these numbers.
    """
    c = w.client
    pts = []
    base = w.get_husky_position()
    for link in (0, 2, 3, 4, 5):  # chassis, then the four wheels
        lo, hi = pb.getAABB(w.robot, link, physicsClientId=c)
        for x in (lo[0], hi[0]):
            for y in (lo[1], hi[1]):
                pts.append((x - base.x, y - base.y))
    return pts


def _footprint_radius(corners, pose, cx: float, cy: float) -> float:
    """Largest distance from (cx, cy) to a footprint corner with the base at `pose`."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return max(math.hypot(pose.x + c * x - s * y - cx, pose.y + s * x + c * y - cy) for x, y in corners)


def measure_turn(wheel_speed: float = 0.7, seconds: float = 8.0) -> dict:
    """Spin in place at wheel speeds (-s, +s); yaw-rate ratio and swept radius."""
    with _empty_world() as w:
        p0 = w.get_husky_position()
        corners = footprint_corners(w)
        static_r = _footprint_radius(corners, p0, p0.x, p0.y)
        w.set_wheels(-wheel_speed, wheel_speed)
        ticks = PHYSICS_HZ // CONTROL_HZ
        yaw_unwrapped, prev, samples, swing, drift = 0.0, p0.yaw, [], 0.0, 0.0
        swing_quarter = swing_half = None
        for k in range(int(seconds * CONTROL_HZ)):
            w.step(ticks)
            p = w.get_husky_position()
            d = math.remainder(p.yaw - prev, 2 * math.pi)
            yaw_unwrapped += d
            prev = p.yaw
            samples.append(((k + 1) / CONTROL_HZ, yaw_unwrapped))
            swing = max(swing, _footprint_radius(corners, p, p0.x, p0.y))
            drift = max(drift, math.hypot(p.x - p0.x, p.y - p0.y))
            if swing_quarter is None and abs(yaw_unwrapped) >= math.pi / 2:
                swing_quarter = swing
            if swing_half is None and abs(yaw_unwrapped) >= math.pi:
                swing_half = swing
        t1, y1 = samples[CONTROL_HZ - 1]
        t2, y2 = samples[-1]
        rate = (y2 - y1) / (t2 - t1)
    ideal = 2 * wheel_speed / HUSKY_TRACK_M
    return {"wheel_speed": wheel_speed, "yaw_rate": rate, "ideal_rate": ideal, "turn_ratio": rate / ideal,
            "swing_radius_m": swing, "swing_quarter_m": swing_quarter,
            "swing_half_m": swing_half, "static_radius_m": static_r, "centre_drift_m": drift}


def measure_straight(speed: float = 0.8, seconds: float = 4.0) -> dict:
    with _empty_world() as w:
        w.set_wheels(speed, speed)
        w.step(PHYSICS_HZ)  # accelerate for 1 s
        a = w.get_husky_position()
        w.step(int((seconds - 1) * PHYSICS_HZ))
        b = w.get_husky_position()
    v = math.hypot(b.x - a.x, b.y - a.y) / (seconds - 1)
    return {"speed": speed, "achieved": v, "speed_ratio": v / speed}


def measure_turn_by_heading(yaws=(0.0, 0.7, 1.9), wheel_speed: float = 0.39, seconds: float = 1.5) -> list[dict]:
    """The same in-place turn from rest at different world headings: how far it turned and where
    the base went, in the start's body frame (x forward, y left).

    A skid-steered turn in PyBullet depends on the heading in the world, not only on the wheel
    speeds: from yaw 0 the base slides backward as it turns, from yaw 0.7 it drifts to the side,
    and the turn rate differs too. No body-frame model of the turn predicts the swept footprint
    to the centimetres a tight spot needs, which is why sim.drives.robust tries manoeuvres on a physics
    model of the room (MotionModel) instead.
    """
    out = []
    for yaw0 in yaws:
        with World(parse_scene({"name": "empty", "size_m": [8, 8], "objects": [
                {"name": "box", "category": "x", "centre_m": [3.5, 3.5], "size_m": [0.2, 0.2, 0.2]}]}),
                start=(0.0, 0.0, yaw0)) as w:
            w.reset_pose(0.0, 0.0, yaw0)
            p0 = w.get_husky_position()
            w.set_wheels(-wheel_speed, wheel_speed)
            turned, prev = 0.0, p0.yaw
            for _ in range(int(seconds * CONTROL_HZ)):
                w.step(PHYSICS_HZ // CONTROL_HZ)
                p = w.get_husky_position()
                turned += math.remainder(p.yaw - prev, 2 * math.pi)
                prev = p.yaw
            c, s = math.cos(p0.yaw), math.sin(p0.yaw)
            dx, dy = p.x - p0.x, p.y - p0.y
            out.append({"yaw0": yaw0, "turned_deg": math.degrees(turned),
                        "forward_m": c * dx + s * dy, "left_m": -s * dx + c * dy})
    return out


def main() -> None:
    for s in (0.4, 0.7, 1.0):
        m = measure_turn(s)
        print(f"turn  s={s:.1f} m/s: {m['yaw_rate']:.3f} rad/s of ideal {m['ideal_rate']:.3f} "
              f"(ratio {m['turn_ratio']:.3f}); swept radius {m['swing_radius_m']:.3f} m "
              f"(quarter turn {m['swing_quarter_m']:.3f} m, half turn {m['swing_half_m']:.3f} m; "
              f"at rest {m['static_radius_m']:.3f} m, centre drift {m['centre_drift_m']:.3f} m)")
    for v in (0.5, 1.0):
        m = measure_straight(v)
        print(f"line  v={v:.1f} m/s: {m['achieved']:.3f} m/s (ratio {m['speed_ratio']:.3f})")
    for m in measure_turn_by_heading():
        print(f"turn from rest at yaw {m['yaw0']:.1f} rad, 1.5 s at 0.39 m/s per wheel: {m['turned_deg']:.1f} deg, "
              f"base moved {m['forward_m']:+.3f} m forward, {m['left_m']:+.3f} m left")


if __name__ == "__main__":
    main()
