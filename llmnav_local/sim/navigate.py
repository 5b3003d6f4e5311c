"""Conventional navigation: the paper's reference workflow called directly, no model.

scene info -> grid map -> A* plan -> shorten -> drive -> final pose. `Navigator` keeps one
world and one grid per scene so a benchmark can run many trials without rebuilding them.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from llmnav_local.robotics.astar import Plan, plan
from llmnav_local.robotics.control import ControllerParams
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, DEFAULT_RESOLUTION_M, OccupancyGrid, build_occupancy
from llmnav_local.robotics.goals import SUCCESS_MARGIN_M, Target
from llmnav_local.robotics.scene import Scene
from llmnav_local.robotics.shortcut import reduction, shorten_path
from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.world import World


@dataclass
class NavResult:
    scene: str
    target: str
    start: tuple[float, float, float]
    plan: Plan
    shortened: list[tuple[float, float]]
    reduction: float
    drive: DriveResult | None
    goal_xy: tuple[float, float]  # the point success is judged against
    final_dist_m: float
    success: bool
    plan_s: float
    wall_s: float
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        d = self.drive
        return {
            "scene": self.scene, "target": self.target,
            "goal": [round(v, 3) for v in self.goal_xy],
            "success": self.success, "final_dist_m": round(self.final_dist_m, 3),
            "trajectory_m": round(d.distance_m, 3) if d else 0.0,
            "planned_m": round(self.plan.length_m, 3),
            "waypoints": len(self.plan.cells), "waypoints_shortened": len(self.shortened),
            "waypoint_reduction": round(self.reduction, 3),
            "sim_time_s": round(d.sim_time_s, 2) if d else 0.0,
            "wall_s": round(self.wall_s, 3), "collisions": d.collisions if d else 0,
            "drive": d.reason if d else "not driven", "notes": self.notes,
        }


class Navigator:
    """One scene, one PyBullet world, one grid; `go` runs the reference workflow once."""

    def __init__(self, scene: Scene, resolution: float = DEFAULT_RESOLUTION_M,
                 inflation_m: float = DEFAULT_INFLATION_M, gui: bool = False,
                 params: ControllerParams | None = None):
        self.scene = scene
        self.grid: OccupancyGrid = build_occupancy(scene, resolution, inflation_m)
        self.world = World(scene, gui=gui)
        self.params = params or ControllerParams()

    def plan_to(self, target: Target, start_xy) -> tuple[Plan, tuple[float, float]]:
        """A* plan and the point success is judged against.

        An object goal is the reachable free cell nearest its footprint; a point goal is the
        point itself (a snapped plan still counts against the original point, as in the paper).
        """
        if target.obj is not None:
            p = plan(self.grid, start_xy, goal_distance=target.obj.distance_array)
            return p, p.goal_used
        return plan(self.grid, start_xy, target.xy), target.xy

    def go(self, target: Target, start=None) -> NavResult:
        t0 = time.perf_counter()
        if start is not None:
            self.world.reset_pose(*start)
        pose = self.world.get_husky_position()
        p, goal_xy = self.plan_to(target, (pose.x, pose.y))
        plan_s = time.perf_counter() - t0
        notes = list(p.notes)
        if not p.ok:
            dist = math.dist((pose.x, pose.y), goal_xy) if not math.isnan(goal_xy[0]) else math.inf
            return NavResult(self.scene.name, target.label, (pose.x, pose.y, pose.yaw), p, [], 0.0, None,
                             goal_xy, dist, False, plan_s, time.perf_counter() - t0, notes + [p.reason])
        short_cells = shorten_path(p.cells, self.grid.cells)
        waypoints = [(pose.x, pose.y)] + [self.grid.to_world(c) for c in short_cells[1:]]
        drive = self.world.drive(waypoints, self.params, goal=goal_xy)
        final = math.dist((drive.final.x, drive.final.y), goal_xy)
        if drive.reason != "arrived":
            notes.append(f"drive ended: {drive.reason}")
        return NavResult(self.scene.name, target.label, (pose.x, pose.y, pose.yaw), p, waypoints,
                         reduction(p.cells, short_cells), drive, goal_xy, final,
                         final <= SUCCESS_MARGIN_M, plan_s, time.perf_counter() - t0, notes)

    def close(self) -> None:
        self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
