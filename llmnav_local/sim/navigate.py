"""Conventional navigation: the paper's reference workflow called directly, no model.

scene info -> grid map -> A* plan -> shorten -> drive -> final pose. `Navigator` keeps one
world and one grid per scene so a benchmark can run many trials without rebuilding them.
"""
from __future__ import annotations

import math
import time

import numpy as np
from dataclasses import dataclass, field

from llmnav_local.robotics.astar import Plan
from llmnav_local.robotics.control import ControllerParams
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, DEFAULT_RESOLUTION_M, OccupancyGrid, build_occupancy
from llmnav_local.robotics.goals import SUCCESS_MARGIN_M, Target
from llmnav_local.robotics.planners import DEFAULT_PLANNER, planner_named
from llmnav_local.robotics.scene import Scene
from llmnav_local.robotics.shortcut import reduction
from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.drive_settings import DriveSettings
from llmnav_local.sim.profile import PROFILE
from llmnav_local.sim.world import World

OBJECT_APPROACH_SLACK_M = 0.15  # an object goal farther than inflation + this from the object: moved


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
    planner: str = "paper"
    goal_moved: dict | None = None  # where the goal was moved to, and why (None: not moved)

    @property
    def target_reachable(self) -> bool:
        """False when the target lies inside furniture (or its inflation) or cannot be reached."""
        return self.goal_moved is None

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
            "planner": self.planner, "target_reachable": self.target_reachable, "goal_moved": self.goal_moved,
            "recoveries": d.recoveries if d else [], "replans": d.replans if d else 0,
        }


class Navigator:
    """One scene, one PyBullet world, one grid; `go` runs the reference workflow once."""

    def __init__(self, scene: Scene, resolution: float = DEFAULT_RESOLUTION_M,
                 inflation_m: float = DEFAULT_INFLATION_M, gui: bool = False,
                 params: ControllerParams | None = None, planner: str = DEFAULT_PLANNER,
                 settings: DriveSettings | None = None):
        prev = PROFILE.switch("setup")
        self.scene = scene
        self.settings = settings or DriveSettings()
        self.grid: OccupancyGrid = build_occupancy(scene, resolution, inflation_m)
        self.world = World(scene, gui=gui, planner=planner, settings=self.settings)
        self.planner = self.world.planner  # the drive's registered name
        # the search and shortening the drive drives on (robotics.planners), with their settings
        self.search = planner_named(self.world.path_planner, self.settings.planner)
        self.world.driver.use_map(self.grid)
        self.params = params or self.world.driver.default_params()
        # called as on_plan(start (x, y, yaw), plan, shortened waypoints, goal xy) once the plan is
        # made, before the drive: a live view shows the plan the robot is about to follow
        self.on_plan = None
        PROFILE.switch(prev)

    def plan_to(self, target: Target, start_xy) -> tuple[Plan, tuple[float, float]]:
        """A* plan and the point success is judged against.

        An object goal is the reachable free cell nearest its footprint; a point goal is the
        point itself (a snapped plan still counts against the original point, as in the paper).
        """
        if target.obj is not None:
            p = self.search.plan(self.grid, start_xy, goal_distance=target.obj.distance_array)
            return p, p.goal_used
        return self.search.plan(self.grid, start_xy, target.xy), target.xy

    def goal_moved(self, target: Target, p: Plan) -> dict | None:
        """Where the goal was moved, when it was: a point inside furniture or unreachable, or an
        object whose nearest reachable point is farther than the inflation from it (walled in)."""
        if not p.ok:
            return None
        if target.obj is None:
            if not p.goal_snapped:
                return None
            d = math.dist(p.goal_requested, p.goal_used)
            return {"to": [round(v, 3) for v in p.goal_used], "by_m": round(d, 3),
                    "why": "the point is inside furniture or its inflation, or cannot be reached"}
        gap = float(target.obj.distance_array(*[np.array([v]) for v in p.goal_used])[0])
        if gap <= self.grid.inflation_m + OBJECT_APPROACH_SLACK_M:
            return None
        return {"to": [round(v, 3) for v in p.goal_used], "by_m": round(gap, 3),
                "why": f"the {target.obj.name} is walled in: the nearest reachable point is {gap:.2f} m from it"}

    def go(self, target: Target, start=None) -> NavResult:
        t0 = time.perf_counter()
        if start is not None:
            self.world.reset_pose(*start)
        pose = self.world.get_husky_position()
        prev = PROFILE.switch("planning")
        p, goal_xy = self.plan_to(target, (pose.x, pose.y))
        PROFILE.switch(prev)
        plan_s = time.perf_counter() - t0
        notes = list(p.notes)
        moved = self.goal_moved(target, p)
        if moved is not None and target.obj is not None:
            notes.append(f"goal moved: {moved['why']}; driving to ({moved['to'][0]:.2f}, {moved['to'][1]:.2f})")
        if not p.ok:
            if self.on_plan is not None:
                self.on_plan((pose.x, pose.y, pose.yaw), p, [], goal_xy)
            dist = math.dist((pose.x, pose.y), goal_xy) if not math.isnan(goal_xy[0]) else math.inf
            return NavResult(self.scene.name, target.label, (pose.x, pose.y, pose.yaw), p, [], 0.0, None,
                             goal_xy, dist, False, plan_s, time.perf_counter() - t0, notes + [p.reason],
                             self.planner, moved)
        prev = PROFILE.switch("planning")
        short_cells = self.search.shorten(p.cells, self.grid)
        PROFILE.switch(prev)
        waypoints = [(pose.x, pose.y)] + [self.grid.to_world(c) for c in short_cells[1:]]
        if self.on_plan is not None:
            self.on_plan((pose.x, pose.y, pose.yaw), p, waypoints, goal_xy)
        drive = self.world.drive(waypoints, self.params, goal=goal_xy)
        final = math.dist((drive.final.x, drive.final.y), goal_xy)
        if drive.reason != "arrived":
            notes.append(f"drive ended: {drive.reason}")
        for e in drive.recoveries:
            notes.append(f"{e['kind']} at {e['t']:.1f} s: {e['why']}")
        return NavResult(self.scene.name, target.label, (pose.x, pose.y, pose.yaw), p, waypoints,
                         reduction(p.cells, short_cells), drive, goal_xy, final,
                         final <= SUCCESS_MARGIN_M, plan_s, time.perf_counter() - t0, notes, self.planner, moved)

    def close(self) -> None:
        self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
