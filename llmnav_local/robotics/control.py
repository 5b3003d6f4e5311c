"""The paper's waypoint-tracking controller (Motion_control section), pure and simulator-free.

Per control tick, toward the current waypoint q_t from the robot pose (p_k, theta):
  e_d = |p_k - q_t|,  e_theta = wrap(atan2(dy, dx) - theta)
  delta = clamp(PID(e_theta), -pi/5, pi/5)            Kp = 3.2, Ki = 0.1, Kd = 0.3
  v = v0 * min(e_d / 1.2, 1) * max(0, 1 - |e_theta| / (pi/3)) * 1.2
  |e_theta| > pi/2  =>  v <- -0.6 v, delta <- -delta   (reverse mode)
  V_L = v (1 - tanh delta),  V_R = v (1 + tanh delta)
  waypoint reached when e_d < 0.4 m and |e_theta| < pi/3 and |v| < 1 m/s; the last one when
  e_d is within the goal tolerance.

Two things the paper leaves open, settled here and tested:
- Reverse mode needs a heading error measured from the robot's rear (wrap(e_theta - pi)):
  that is the error the braking term, the PID and the arrival rule see while reversing. With
  it, "delta <- -delta" is what makes the rear turn toward the target, since a negative v flips
  the sign of the yaw rate.
- The braking term is 0 for |e_theta| >= pi/3, and V_L, V_R are proportional to v, so a robot
  facing away would never turn. DiffDrive adds an in-place turn: V_L = v - s tanh(delta),
  V_R = v + s tanh(delta) with s = max(|v|, turn_speed). Whenever |v| >= turn_speed this is
  exactly the paper's law (forward: s = v; reverse with mirrored delta: s = -v).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# Husky A200 (Clearpath datasheet): top speed 1.0 m/s. The paper's "<= 40 m/s" is clamped to it.
HUSKY_MAX_SPEED_MPS = 1.0
HUSKY_WHEEL_RADIUS_M = 0.1651
HUSKY_TRACK_M = 0.5708  # wheel separation, from husky.urdf


# Measured in PyBullet by `python -m llmnav_local.sim.kinematics` (husky.urdf of pybullet_data,
# lateral friction 1.0, 60 N m per wheel) in the default `fast` simulator (sim.world.SimSettings:
# 30 Hz physics, 50 solver iterations); tests/sim/test_kinematics.py re-measures. The `faithful`
# simulator (240 Hz) gave turn ratio 0.34 (0.84 rad/s), swing 1.09 m
# (quarter turn) and 1.29 m (half turn), centre drift 0.70 m; the straight line and footprint are the same.
MEASURED = {
    # in-place turn at wheel speeds (-s, +s): achieved yaw rate / ideal 2 s / track
    "turn_ratio": 0.36,  # at s = 0.7 m/s: 0.87 rad/s of an ideal 2.45 rad/s (0.34 at 0.4, 0.40 at 1.0)
    "turn_rate_rad_s": 0.87,  # at s = 0.7 m/s
    # collision footprint (chassis box and wheels, robotics.footprint): farthest corner 0.58 m
    # from the base origin at rest; while it spins the turning centre drifts (0.53-0.74 m over a
    # full turn), so the footprint sweeps ~1.0 m (quarter turn) to ~1.1 m (half turn) from where
    # the turn began. (With the chassis box read 0.087 m too far forward, as a first reading
    # of the URDF did, these were 0.657 m, 1.04 m and 1.19 m.)
    "footprint_radius_m": 0.584,
    "swing_quarter_turn_m": 0.96,
    "swing_half_turn_m": 1.08,
    "straight_speed_ratio": 0.82,  # at 1.0 m/s commanded (1.08 at 0.5 m/s)
}


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


@dataclass
class ControllerParams:
    kp: float = 3.2
    ki: float = 0.1
    kd: float = 0.3
    delta_max: float = math.pi / 5  # [rad] steering output clamp
    max_speed: float = HUSKY_MAX_SPEED_MPS  # [m/s] robot limit, also caps each wheel
    v0: float = HUSKY_MAX_SPEED_MPS / 1.2  # [m/s] so that v0 * 1.2 equals the top speed
    turn_speed: float = 0.7  # [m/s] wheel speed used to turn in place when braking stops v;
    # a skid-steered Husky turns at ~30 % of the ideal rate in PyBullet, so this must not be small
    waypoint_tol: float = 0.4  # [m] e_d for an intermediate waypoint
    heading_tol: float = math.pi / 3  # [rad]
    speed_tol: float = 1.0  # [m/s]
    goal_tol: float = 0.25  # [m] e_d for the last waypoint (success is judged at 0.5 m)
    reverse: bool = True  # the paper's reverse mode
    reverse_hysteresis: float = 0.15  # [rad] leave reverse below pi/2 - this, enter above pi/2 + this


def robust_params(**overrides) -> ControllerParams:
    """The `robust` drive's controller: the paper's PID with limits set from MEASURED.

    The heading loop's derivative gain assumes the ideal turn rate; at the measured 34 % the
    same error decays three times slower, so Kp and Kd stay, and the in-place turn speed stays
    at 0.7 m/s (0.84 rad/s achieved: a half turn takes ~3.7 s, which sets the progress window).
    An intermediate waypoint counts as reached closer (0.3 m) so the robot cuts fewer corners.
    """
    p = ControllerParams(waypoint_tol=0.3)
    for k, v in overrides.items():
        setattr(p, k, v)
    return p


class HeadingPID:
    """Discrete PID on heading error with output clamp and integral anti-windup."""

    def __init__(self, kp: float, ki: float, kd: float, limit: float):
        self.kp, self.ki, self.kd, self.limit = kp, ki, kd, limit
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.prev: float | None = None

    def step(self, error: float, dt: float) -> float:
        deriv = 0.0 if self.prev is None else wrap_angle(error - self.prev) / dt
        self.prev = error
        integral = self.integral + error * dt
        out = self.kp * error + self.ki * integral + self.kd * deriv
        if abs(out) < self.limit or (out > 0) != (error > 0):
            self.integral = integral  # anti-windup: stop integrating while saturated
        return max(-self.limit, min(self.limit, out))


def speed_law(e_d: float, e_theta: float, v0: float) -> float:
    """The paper's v: distance decay times braking (never negative) times 1.2."""
    return v0 * min(e_d / 1.2, 1.0) * max(0.0, 1.0 - abs(e_theta) / (math.pi / 3)) * 1.2


@dataclass
class DiffDrive:
    """tanh differential drive with an in-place turn floor and per-wheel speed limit [m/s]."""

    max_speed: float = HUSKY_MAX_SPEED_MPS
    turn_speed: float = 0.7

    def wheel_speeds(self, v: float, delta: float, reverse: bool = False) -> tuple[float, float]:
        s = v if abs(v) >= self.turn_speed else (-self.turn_speed if reverse else self.turn_speed)
        left, right = v - s * math.tanh(delta), v + s * math.tanh(delta)
        peak = max(abs(left), abs(right))
        if peak > self.max_speed:  # keep the ratio (the curvature), lower the speed
            left, right = left * self.max_speed / peak, right * self.max_speed / peak
        return left, right


@dataclass
class Command:
    left: float  # [m/s] left wheel surface speed
    right: float  # [m/s]
    v: float  # [m/s] commanded base speed (negative in reverse)
    delta: float  # [rad] steering output
    target: int  # index of the waypoint tracked
    e_d: float
    e_theta: float
    reverse: bool
    done: bool = False


@dataclass
class PathFollower:
    """Tracks waypoints one after another with the paper's law; `step` is one control tick."""

    waypoints: list[tuple[float, float]]
    params: ControllerParams = field(default_factory=ControllerParams)
    # [m] per waypoint, instead of params.waypoint_tol (None: that one for all)
    tolerances: list[float] | None = None

    def __post_init__(self):
        p = self.params
        self.pid = HeadingPID(p.kp, p.ki, p.kd, p.delta_max)
        self.drive = DiffDrive(p.max_speed, p.turn_speed)
        self.index = 1 if len(self.waypoints) > 1 else 0
        self.reversing = False

    @property
    def finished(self) -> bool:
        return self.index >= len(self.waypoints)

    def errors(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        tx, ty = self.waypoints[self.index]
        return math.hypot(tx - x, ty - y), wrap_angle(math.atan2(ty - y, tx - x) - yaw)

    def step(self, x: float, y: float, yaw: float, speed: float, dt: float) -> Command:
        p = self.params
        while not self.finished:
            e_d, e_theta = self.errors(x, y, yaw)
            # the paper's |e_theta| > pi/2, with a small hysteresis band so the mode cannot chatter
            band = p.reverse_hysteresis if self.reversing else -p.reverse_hysteresis
            reverse = p.reverse and abs(e_theta) > math.pi / 2 - band
            active = wrap_angle(e_theta - math.pi) if reverse else e_theta
            last = self.index == len(self.waypoints) - 1
            if last:
                reached = e_d < p.goal_tol
            else:
                tol = p.waypoint_tol if self.tolerances is None else self.tolerances[self.index]
                reached = e_d < tol and abs(active) < p.heading_tol and abs(speed) < p.speed_tol
            if not reached:
                break
            self.index += 1
            self.pid.reset()
        if self.finished:
            return Command(0.0, 0.0, 0.0, 0.0, self.index, 0.0, 0.0, self.reversing, done=True)
        if reverse != self.reversing:  # the error jumps by pi when the mode flips
            self.pid.reset()
            self.reversing = reverse
        delta = self.pid.step(active, dt)
        v = speed_law(e_d, active, p.v0)
        if reverse:
            v, delta = -0.6 * v, -delta
        left, right = self.drive.wheel_speeds(v, delta, reverse)
        return Command(left, right, v, delta, self.index, e_d, e_theta, reverse)


def unicycle_step(x: float, y: float, yaw: float, left: float, right: float, dt: float,
                  track: float = HUSKY_TRACK_M) -> tuple[float, float, float]:
    """Ideal differential-drive kinematics, for tests and quick studies without PyBullet."""
    v, w = (left + right) / 2, (right - left) / track
    return x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, wrap_angle(yaw + w * dt)
