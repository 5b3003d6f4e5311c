"""The Husky's measured kinematics (control.MEASURED) still match the simulator."""
import pytest

from llmnav_local.robotics.control import MEASURED
from llmnav_local.sim.kinematics import measure_straight, measure_turn


def test_turn_rate_and_swing_match_the_documented_measurement():
    m = measure_turn(0.7)
    assert m["turn_ratio"] == pytest.approx(MEASURED["turn_ratio"], abs=0.02)
    assert m["yaw_rate"] == pytest.approx(MEASURED["turn_rate_rad_s"], abs=0.03)
    assert m["static_radius_m"] == pytest.approx(MEASURED["footprint_radius_m"], abs=0.005)
    assert m["swing_quarter_m"] == pytest.approx(MEASURED["swing_quarter_turn_m"], abs=0.05)
    assert m["swing_half_m"] == pytest.approx(MEASURED["swing_half_turn_m"], abs=0.05)
    # the reason the robust drive makes room before turning: a quarter turn sweeps far past the
    # paper's 0.45 m inflation
    assert m["swing_quarter_m"] > 0.45 + 0.4


def test_straight_line_speed():
    assert measure_straight(1.0)["speed_ratio"] == pytest.approx(MEASURED["straight_speed_ratio"], abs=0.03)
