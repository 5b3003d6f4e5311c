"""The paper's controller on ideal differential-drive kinematics (PythonRobotics-style properties)."""
import math

import pytest

from llmnav_local.robotics.control import (ControllerParams, DiffDrive, HeadingPID, PathFollower, speed_law,
                                  unicycle_step, wrap_angle)

DT = 1 / 30


def run(waypoints, yaw, params=None, max_ticks=4000):
    x, y = waypoints[0]
    f = PathFollower(list(waypoints), params or ControllerParams())
    peak, reversed_ever = 0.0, False
    for _ in range(max_ticks):
        c = f.step(x, y, yaw, 0.0, DT)
        if c.done:
            break
        peak = max(peak, abs(c.left), abs(c.right))
        reversed_ever |= c.reverse
        x, y, yaw = unicycle_step(x, y, yaw, c.left, c.right, DT)
    return (x, y, yaw), f.finished, peak, reversed_ever


@pytest.mark.parametrize("heading", range(8))
@pytest.mark.parametrize("goal", [(3, 0), (0, 3), (-2, -2), (4, 1.5), (-3, 2)])
def test_reaches_goal_from_any_heading(heading, goal):
    (x, y, _), finished, peak, _ = run([(0, 0), goal], heading * math.pi / 4)
    assert finished
    assert math.dist((x, y), goal) < ControllerParams().goal_tol + 0.02
    assert peak <= ControllerParams().max_speed + 1e-9


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_speed_law_known_values():
    assert speed_law(2.4, 0.0, 0.5) == pytest.approx(0.6)  # min(2, 1) * 1 * 1.2 * 0.5
    assert speed_law(0.6, math.pi / 6, 1.0) == pytest.approx(0.5 * 0.5 * 1.2)
    assert speed_law(1.0, math.pi / 2, 1.0) == 0.0  # braking never goes negative


def test_pid_clamped_to_pi_over_5():
    pid = HeadingPID(3.2, 0.1, 0.3, math.pi / 5)
    assert pid.step(1.0, DT) == pytest.approx(math.pi / 5)
    pid.reset()
    assert pid.step(-0.05, DT) == pytest.approx(3.2 * -0.05 + 0.1 * -0.05 * DT)


def test_diff_drive_is_the_papers_tanh_law_above_turn_speed():
    d = DiffDrive(max_speed=10.0, turn_speed=0.35)
    left, right = d.wheel_speeds(0.8, 0.3)
    assert left == pytest.approx(0.8 * (1 - math.tanh(0.3)))
    assert right == pytest.approx(0.8 * (1 + math.tanh(0.3)))
    # reverse, delta already mirrored by the follower: still V = v (1 -/+ tanh delta)
    left, right = d.wheel_speeds(-0.6, -0.3, reverse=True)
    assert left == pytest.approx(-0.6 * (1 - math.tanh(-0.3)))


def test_diff_drive_turns_in_place_when_braked():
    left, right = DiffDrive(turn_speed=0.35).wheel_speeds(0.0, math.pi / 5)
    assert left == pytest.approx(-right) and right > 0  # positive delta turns left (CCW)


def test_wheel_limit_keeps_curvature():
    left, right = DiffDrive(max_speed=1.0).wheel_speeds(1.0, math.pi / 5)
    assert max(abs(left), abs(right)) == pytest.approx(1.0)
    assert right / left == pytest.approx((1 + math.tanh(math.pi / 5)) / (1 - math.tanh(math.pi / 5)))


def test_reverse_mode_when_goal_is_behind():
    (x, y, yaw), finished, _, reversed_ever = run([(0, 0), (-2.0, 0.0)], 0.0)
    assert finished and reversed_ever
    assert abs(wrap_angle(yaw)) < math.pi / 3  # it backed up instead of turning round


def test_no_reverse_when_disabled():
    (_, _, yaw), finished, _, reversed_ever = run([(0, 0), (-2.0, 0.0)], 0.0, ControllerParams(reverse=False))
    assert finished and not reversed_ever
    assert abs(wrap_angle(yaw)) > math.pi / 2


def test_intermediate_waypoints_visited_in_order():
    path = [(0, 0), (1, 0), (2, 1), (2, 3), (0, 3)]
    x, y, yaw = 0.0, 0.0, 0.0
    f = PathFollower(path)
    order = []
    for _ in range(5000):
        c = f.step(x, y, yaw, 0.0, DT)
        if c.done:
            break
        if not order or order[-1] != c.target:
            order.append(c.target)
        x, y, yaw = unicycle_step(x, y, yaw, c.left, c.right, DT)
    assert order == [1, 2, 3, 4]
    assert math.dist((x, y), path[-1]) < 0.27
