"""The robot's state as the tools report it: a pose, and the outcome of a drive."""
from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Pose:
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    quaternion: tuple[float, float, float, float]

    def as_dict(self) -> dict:
        return {"x": round(self.x, 3), "y": round(self.y, 3), "yaw_rad": round(self.yaw, 3),
                "yaw_deg": round(math.degrees(self.yaw), 1),
                "quaternion": [round(q, 4) for q in self.quaternion]}


@dataclass
class DriveResult:
    arrived: bool
    reason: str  # "arrived", "timeout", "stuck" (robust: only after its recoveries ran out)
    final: Pose
    distance_m: float  # driven trajectory length
    sim_time_s: float
    wall_time_s: float
    collisions: int  # new contacts with furniture or walls during the drive
    trajectory: list[tuple[float, float]] = field(default_factory=list)
    max_wheel_speed: float = 0.0  # [m/s] largest commanded wheel surface speed
    min_goal_dist_m: float = math.inf
    planner: str = "paper"  # which drive ran: "paper" (follow the waypoints) or "robust"
    recoveries: list[dict] = field(default_factory=list)  # robust: every recovery and replan, in order
    replans: int = 0  # robust: how many times it planned again from the current pose
