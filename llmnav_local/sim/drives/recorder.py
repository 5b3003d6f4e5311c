"""The record of one drive, the same for every drive: trajectory, distance, the widest wheel
command, the closest approach to the goal, contacts and the manoeuvres' events; it makes the
control ticks (wheels on, physics stepped, pose read) and ends the drive in a DriveResult."""
from __future__ import annotations

import math
import time

from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.settings import TICKS_PER_CONTROL


class DriveRecorder:
    """Starts recording at construction: the world's clock, collision count and pose now."""

    def __init__(self, world, goal):
        self.world, self.goal = world, tuple(goal)
        self.t0_wall, self.t0, self.c0 = time.perf_counter(), world.sim_time, world.collisions
        self.pose = world.get_husky_position()
        self.traj = [(self.pose.x, self.pose.y)]
        self.dist, self.max_wheel, self.n_ticks = 0.0, 0.0, 0
        self.min_goal = math.dist(self.traj[0], self.goal)
        self.events: list[dict] = []

    def t(self) -> float:
        """Simulated seconds since the drive started."""
        return self.world.sim_time - self.t0

    def tick(self, left: float, right: float) -> None:
        """One control tick at wheel speeds (left, right) [m/s]."""
        self.max_wheel = max(self.max_wheel, abs(left), abs(right))
        self.world.set_wheels(left, right)
        self.world.step(TICKS_PER_CONTROL)
        self._observe()
        self.n_ticks += 1

    def _observe(self) -> None:
        self.pose = self.world.get_husky_position()
        p = (self.pose.x, self.pose.y)
        self.dist += math.dist(self.traj[-1], p)
        self.traj.append(p)
        self.min_goal = min(self.min_goal, math.dist(p, self.goal))

    def event(self, kind: str, why: str, **extra) -> dict:
        """Log a manoeuvre (time, kind, why, where, and what it says of itself)."""
        e = {"t": round(self.t(), 2), "kind": kind, "why": why,
             "at": [round(self.pose.x, 3), round(self.pose.y, 3)], **extra}
        self.events.append(e)
        return e

    def stop(self) -> None:
        """Brake and read the final pose (the end of every drive)."""
        self.world.brake()
        self._observe()

    def result(self, reason: str, **extra) -> DriveResult:
        """The drive's result, after `stop`."""
        w, end = self.world, self.traj[-1]
        return DriveResult(reason == "arrived", reason, self.pose, self.dist, self.t(),
                           time.perf_counter() - self.t0_wall, w.collisions - self.c0, self.traj, self.max_wheel,
                           min(self.min_goal, math.dist(end, self.goal)), **extra)
