"""The paper's drive: its PID follower on the waypoints until arrival, time-out or stuck, and
nothing else (the body of the old `World.drive`, unchanged in what it does)."""
from __future__ import annotations

import math

from llmnav_local.robotics.control import ControllerParams, PathFollower, wrap_angle
from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.drives.recorder import DriveRecorder
from llmnav_local.sim.drives.registry import register_drive
from llmnav_local.sim.drive_settings import DriveSettings
from llmnav_local.sim.settings import CONTROL_HZ


@register_drive("paper")
class PaperDriver:
    planner = "paper"  # robotics.planners: binary grid, 8-direction A*, 5-step look-ahead shortening

    def __init__(self, settings: DriveSettings):
        self.settings = settings.paper

    def reset(self) -> None:
        pass  # nothing carries over between trials

    def use_map(self, grid) -> None:
        pass  # drives on its waypoints alone

    def default_params(self) -> ControllerParams:
        return ControllerParams()

    def run(self, world, waypoints, params: ControllerParams | None, timeout_s: float | None, goal) -> DriveResult:
        s = self.settings
        params = params or ControllerParams()
        follower = PathFollower(list(waypoints), params)
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        if timeout_s is None:
            timeout_s = s.timeout_base_s + s.timeout_per_path * length / params.max_speed
        rec = DriveRecorder(world, goal or waypoints[-1])
        dt = 1.0 / CONTROL_HZ
        history: list[tuple[float, float, float, float]] = [(0.0, rec.pose.x, rec.pose.y, rec.pose.yaw)]
        reason = "timeout"
        while rec.t() < timeout_s:
            pose = rec.pose
            cmd = follower.step(pose.x, pose.y, pose.yaw, world.speed(), dt)
            if cmd.done:
                reason = "arrived"
                break
            rec.tick(cmd.left, cmd.right)
            pose, t = rec.pose, rec.t()
            history.append((t, pose.x, pose.y, pose.yaw))
            if history[0][0] < t - s.stuck_window_s:
                # no progress over the window: neither moved nor turned (turning in place is progress)
                old = history.pop(0)
                if (math.dist(old[1:3], (pose.x, pose.y)) < s.stuck_min_m
                        and abs(wrap_angle(pose.yaw - old[3])) < s.stuck_min_turn_rad):
                    reason = "stuck"
                    break
        rec.stop()
        return rec.result(reason)
