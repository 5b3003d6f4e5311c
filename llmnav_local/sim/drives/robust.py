"""The `robust` drive: the paper's controller under a supervisor that checks progress, replans
and runs bounded recoveries (after Nav2's behaviour tree: progress checker, recovery sequence).

Per control tick (30 Hz):
* progress: the remaining path length (robot -> tracked waypoint -> ... -> goal) must drop by
  PROGRESS_M within PROGRESS_WINDOW_S (5 s: longer than the measured ~3.7 s half turn in place,
  which makes no distance progress). Failing that, or on contact with an obstacle, a recovery
  round runs.
* replanning: when the robot is more than OFF_PATH_M from the path it follows, or a cell of the
  path ahead became non-traversable (a simulated 2-D range scan, every SCAN_EVERY ticks, marks
  obstacles that are not on the map), it plans again from where it is (cost-aware A*).
* a recovery round: back up along the last driven path (up to BACKUP_M, BACKUP_S), turn in place
  toward free space (the heading with most clearance, up to TURN_S), replan from the current
  pose. At most MAX_ROUNDS rounds and MAX_REPLANS replans; every step is bounded in time and the
  whole drive by its time-out, so no sequence can loop forever. Only after the rounds have run
  out does the drive end "stuck"; every recovery and replan is logged in DriveResult.recoveries.
* tight spots, on a motion model (MotionModel: a second PyBullet world built from the map, into
  which the drive copies its exact state): a start whose footprint is within ESCAPE_BELOW_M of
  furniture first escapes (a beam search over short wheel primitives for a way out that touches
  nothing, or, where none exists, the fewest touches); before a sharp turn near furniture the
  follower's own turn is tried there and kept only if it keeps TURN_SAFE_M of clearance, else a
  careful turn (the other direction, or reversing) or a straight move to make room, each also
  tried there first. Kinematic models cannot do this here: the Husky's in-place turn depends on
  its world heading (sim.kinematics.measure_turn_by_heading).
"""
from __future__ import annotations

import math
import time

import numpy as np

import copy

from llmnav_local.robotics.control import ControllerParams, PathFollower, robust_params, wrap_angle
from llmnav_local.robotics.costgrid import INSCRIBED, CostGrid, plan_on_cost, shorten_on_cost
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.planners import cost_grid_of
from llmnav_local.robotics.polyline import point_to_polyline
from llmnav_local.robotics.shortcut import segment_cells
from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.drive_settings import DriveSettings, RobustSettings
from llmnav_local.sim.drives.recorder import DriveRecorder
from llmnav_local.sim.drives.registry import register_drive
from llmnav_local.sim.drives.tight_spots import TightSpots
from llmnav_local.sim.motion_model import MotionModel
from llmnav_local.sim.settings import CONTROL_HZ

BACKUP_DONE_M = 0.08  # [m] a back-up ends this close to its target point
BACKUP_NOTHING_M = 0.1  # [m] a driven path shorter than this has nothing to back along
BACKUP_STEER_GAIN = 1.5  # [m/s per rad] steering toward the target point while reversing ...
BACKUP_STEER_MAX = 0.3  # [m/s] ... at most this difference between the wheels
FREE_HEADINGS = 16  # headings a recovery turn considers (every 22.5 degrees)
FREE_RAY_M = (0.3, 0.6, 1.0)  # [m] points along a heading whose map clearance is summed
FREE_TURN_COST = 0.01  # [m per rad] prefer the smaller turn on ties


@register_drive("robust")
class RobustDriver:
    """The robust drive of one world: its settings, the map's cost grid and this trial's copy of
    it (obstacles the range scan marked are forgotten at World.reset_pose)."""

    planner = "robust"  # robotics.planners: cost-aware A*, any-angle shortening

    def __init__(self, settings: DriveSettings):
        self.settings = settings.robust
        self.planner_settings = settings.planner  # the cost grid's
        self._pristine: CostGrid | None = None
        self._cost: CostGrid | None = None

    def reset(self) -> None:
        self._cost = None

    def use_map(self, grid) -> None:
        """Plan on `grid`'s cost grid (a Navigator's, built once per scene) from now on."""
        self._pristine = cost_grid_of(grid, self.planner_settings)
        self._cost = copy.deepcopy(self._pristine)

    def cost_grid(self, world) -> CostGrid:
        """This trial's cost grid (the map's, plus what the range scan marked since reset_pose)."""
        if self._cost is None:
            if self._pristine is None:
                self._pristine = cost_grid_of(build_occupancy(world.scene), self.planner_settings)
            self._cost = copy.deepcopy(self._pristine)
        return self._cost

    def default_params(self) -> ControllerParams:
        return robust_params()

    def run(self, world, waypoints, params: ControllerParams | None, timeout_s: float | None, goal) -> DriveResult:
        return RobustDrive(world, self.cost_grid(world), list(waypoints), goal or waypoints[-1], params, timeout_s,
                           settings=self.settings).run()


class RobustDrive(TightSpots):
    """One drive of `world` toward `goal` on `cg`, starting from `waypoints` (world [m])."""

    def __init__(self, world, cg: CostGrid, waypoints, goal, params: ControllerParams | None = None,
                 timeout_s: float | None = None, settings: RobustSettings | None = None, scan: bool = True):
        self.w, self.cg = world, cg
        self.s = s = settings or RobustSettings()
        self.params = params or robust_params()
        self.rec = DriveRecorder(world, goal)  # what min_goal_dist_m is measured to: the caller's judged point
        # where the path ends: replans go there, arrival is judged there (for a point inside
        # furniture the planner moved it; the caller's point may be unreachable)
        self.target = tuple(waypoints[-1])
        self.scan = scan
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        # the paper drive's time-out plus room for the recoveries
        self.timeout_s = timeout_s if timeout_s is not None else \
            s.timeout_base_s + s.timeout_per_path * length / self.params.max_speed
        self.made_room = 0
        self.careful_turns = 0
        self.escapes = 0
        self._turn_checked: dict = {}
        self._no_better_turn: set = set()
        self.turn_checks: list[float] = []  # least clearance the model predicted for each checked turn
        self.rounds = 0
        self.replans = 0
        self.path_no = 0
        self._set_path(list(waypoints))

    # --- helpers --------------------------------------------------------------------------
    @property
    def pose(self):
        return self.rec.pose

    @property
    def log(self) -> list[dict]:
        return self.rec.events

    def _model(self) -> MotionModel | None:
        """The world's motion model, or None with use_motion_model off or no model for this world."""
        return MotionModel.of(self.w, self.s) if self.s.use_motion_model else None

    def _t(self) -> float:
        return self.rec.t()

    def _tick(self, left: float, right: float) -> None:
        self.rec.tick(left, right)

    def _event(self, kind: str, why: str, **extra) -> dict:
        return self.rec.event(kind, why, **extra)

    def _set_path(self, waypoints) -> None:
        # waypoints within prune_m of the robot would make it turn on the spot toward a point it
        # is already at: skip them while the straight line past them stays traversable
        while len(waypoints) > 2 and math.dist(waypoints[0], waypoints[1]) < self.s.prune_m \
                and self._line_ok(waypoints[0], waypoints[2]):
            waypoints = [waypoints[0]] + waypoints[2:]
        self.waypoints = waypoints
        self.follower = PathFollower(waypoints, self.params)
        self.path_no += 1
        self.best_remaining = math.inf
        self.t_best = None

    def _line_ok(self, a, b) -> bool:
        here = self.cg.to_cell(a)
        for c in segment_cells(here, self.cg.to_cell(b)):
            if c != here and (not self.cg.in_bounds(c) or self.cg.cost[c] >= INSCRIBED):
                return False
        return True

    def _remaining(self, x, y) -> float:
        f = self.follower
        if f.finished:
            return math.dist((x, y), self.target)
        pts = self.waypoints[f.index:]
        return math.dist((x, y), pts[0]) + sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))

    def _path_ahead_blocked(self) -> bool:
        f = self.follower
        if f.finished:
            return False
        cells = [self.cg.to_cell(self.waypoints[max(0, f.index - 1)])] + [self.cg.to_cell(p) for p in self.waypoints[f.index:]]
        here = self.cg.to_cell((self.pose.x, self.pose.y))
        cost = self.cg.cost
        for a, b in zip(cells, cells[1:]):
            for c in segment_cells(a, b):
                if c != here and self.cg.in_bounds(c) and cost[c] >= INSCRIBED and math.dist(c, here) > 2:
                    return True
        return False

    def _sense(self) -> int:
        """Range scan; hits far from every mapped obstacle are marked lethal. Returns new cells."""
        if not self.scan:
            return 0
        pts = self.w.scan()
        if not pts:
            return 0
        i, j = self.cg.base.to_cells(pts)
        rows, cols = self.cg.shape
        ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        ok[ok] = self.cg.dist[i[ok], j[ok]] > self.s.new_obstacle_m
        new = [pts[k] for k in np.flatnonzero(ok)]
        return self.cg.mark_lethal(new) if new else 0

    def replan(self, why: str) -> bool:
        if self.replans >= self.s.max_replans:
            self._event("replan", why, ok=False, detail="replan limit reached")
            return False
        self.replans += 1
        p = plan_on_cost(self.cg, (self.pose.x, self.pose.y), self.target)
        if not p.ok:
            self._event("replan", why, ok=False, detail=p.reason)
            return False
        cells = shorten_on_cost(p.cells, self.cg)
        wps = [(self.pose.x, self.pose.y)] + [self.cg.to_world(c) for c in cells[1:]]
        if len(wps) == 1:
            wps.append(self.cg.to_world(cells[0]))
        self._set_path(wps)
        self._event("replan", why, ok=True, waypoints=len(wps))
        return True

    # --- recoveries -----------------------------------------------------------------------
    def _backup_target(self):
        """The point of the driven trajectory backup_m back along it (its start, if shorter)."""
        traj = self.rec.traj
        target, acc = traj[0], 0.0
        for a, b in zip(reversed(traj[:-1]), reversed(traj[1:])):
            acc += math.dist(a, b)
            target = a
            if acc >= self.s.backup_m:
                break
        return target

    def back_up(self, why: str) -> None:
        """Reverse along the driven trajectory, up to backup_m or backup_s."""
        s = self.s
        start = (self.pose.x, self.pose.y)
        target = self._backup_target()
        if math.dist(target, start) < BACKUP_NOTHING_M:  # nothing driven to back along: the move that gains clearance
            move = self._escape_move(min_gain=0.0) or (-s.backup_speed, -s.backup_speed)
            c0 = self.w.collisions
            moved, _ = self._drive_for_clearance(move, s.backup_m)
            self._event("back_up", why, moved_m=moved, new_contacts=self.w.collisions - c0,
                        direction="forward" if move[0] + move[1] > 0 else "back")
            return
        t_end = self._t() + s.backup_s
        c0 = self.w.collisions
        touching0 = self.w.touching()
        while self._t() < t_end:
            x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
            if math.dist((x, y), target) < BACKUP_DONE_M or math.dist((x, y), start) >= s.backup_m:
                break
            # heading error seen from the rear
            e = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw - math.pi)
            turn = max(-BACKUP_STEER_MAX, min(BACKUP_STEER_MAX, BACKUP_STEER_GAIN * e))
            self._tick(-s.backup_speed + turn, -s.backup_speed - turn)
            if self.w.touching() - touching0:  # the rear touched something new
                break
        self._tick(0.0, 0.0)
        self._event("back_up", why, moved_m=round(math.dist(start, (self.pose.x, self.pose.y)), 3),
                    new_contacts=self.w.collisions - c0)

    def free_heading(self) -> float:
        """Heading [rad] whose ray over 0.3-1.0 m keeps the most clearance (sum of distances)."""
        best, best_h = -1.0, self.pose.yaw
        for k in range(FREE_HEADINGS):
            h = self.pose.yaw + k * math.pi / (FREE_HEADINGS / 2)
            score = 0.0
            for r in FREE_RAY_M:
                c = self.cg.to_cell((self.pose.x + r * math.cos(h), self.pose.y + r * math.sin(h)))
                score += float(self.cg.dist[c]) if self.cg.in_bounds(c) else 0.0
            score -= FREE_TURN_COST * abs(wrap_angle(h - self.pose.yaw))  # prefer the smaller turn on ties
            if score > best:
                best, best_h = score, h
        return wrap_angle(best_h)

    def turn_to_free(self, why: str) -> None:
        target = self.free_heading()
        t_end = self._t() + self.s.turn_s
        yaw0 = self.pose.yaw
        s = self.params.turn_speed
        while self._t() < t_end:
            e = wrap_angle(target - self.pose.yaw)
            if abs(e) < self.s.turn_tol_rad:
                break
            self._tick(-s if e > 0 else s, s if e > 0 else -s)
        self._tick(0.0, 0.0)
        self._event("turn", why, toward_deg=round(math.degrees(target), 1),
                    turned_deg=round(math.degrees(wrap_angle(self.pose.yaw - yaw0)), 1))

    def recover(self, why: str) -> bool:
        """One recovery round; False once the rounds have run out."""
        if self.rounds >= self.s.max_rounds:
            return False
        self.rounds += 1
        self.back_up(why)
        self.turn_to_free(why)
        return self.replan(f"recovery {self.rounds}: {why}")

    # --- the drive ------------------------------------------------------------------------
    def run(self) -> DriveResult:
        reason = self._drive()
        rec = self.rec
        rec.stop()
        if reason == "stuck" and rec.events:
            rec.events.append({"t": round(rec.t(), 2), "kind": "gave_up",
                               "why": f"{self.rounds} recovery rounds, {self.replans} replans tried"})
        return rec.result(reason, planner="robust", recoveries=rec.events, replans=self.replans)

    def _sharp_turn_handled(self, cmd, x: float, y: float) -> bool:
        """Before a sharp turn near furniture: True when a careful turn or a make-room move ran
        instead of the follower's own turn (which the motion model found unsafe)."""
        active = wrap_angle(cmd.e_theta - math.pi) if cmd.reverse else cmd.e_theta
        if abs(active) > self.s.sharp_turn_rad and self._clearance(x, y) < self.s.turn_clearance_m:
            key = (self.path_no, self.follower.index, cmd.reverse)
            if key not in self._no_better_turn and not self.turn_is_safe(cmd):
                if self.careful_turn(cmd.e_theta) or self.make_room():
                    return True
                self._no_better_turn.add(key)  # nothing better than the follower's own turn here
        return False

    def _trigger(self, touching_prev) -> str | None:
        """Why a recovery round must run now (a new contact, no progress), or None."""
        t, w = self._t(), self.w
        trigger = None
        new = w.touching() - touching_prev
        if new:
            trigger = "contact with " + ", ".join(w.obstacle_names(new))
        rem = self._remaining(self.pose.x, self.pose.y)
        if self.t_best is None or rem < self.best_remaining - self.s.progress_m:
            self.best_remaining, self.t_best = rem, t
        elif t - self.t_best > self.s.progress_window_s:
            trigger = f"no progress for {self.s.progress_window_s:g} s"
        return trigger

    def _replan_if_needed(self) -> bool:
        """Replan when the path ahead is blocked by something newly seen or the robot is off the
        path (a recovery round when that fails); False when the drive is stuck."""
        if self.rec.n_ticks % self.s.scan_every == 0 and self._sense() and self._path_ahead_blocked():
            if not self.replan("path ahead blocked"):
                return self.recover("path ahead blocked, no route around")
            return True
        if not self.follower.finished:
            pts = self.waypoints[max(0, self.follower.index - 1):]
            off = point_to_polyline((self.pose.x, self.pose.y), pts)
            if off > self.s.off_path_m:
                if not self.replan(f"{off:.2f} m off the path"):
                    return self.recover("off the path, replan failed")
        return True

    def _drive(self) -> str:
        """The supervisor's loop: follow, check, recover; returns why the drive ended."""
        w, dt = self.w, 1.0 / CONTROL_HZ
        # a contact present before the drive starts (a start pose against furniture) is not new
        touching_prev = w.prime_contacts()
        self.start_contact = bool(touching_prev)
        # a trapped start (footprint against furniture): leave it before following the path
        while self.escape("start pose close to furniture"):
            touching_prev = w.touching()
        while self._t() < self.timeout_s:
            x, y = self.pose.x, self.pose.y
            cmd = self.follower.step(x, y, self.pose.yaw, w.speed(), dt)
            if cmd.done:
                if math.dist((x, y), self.target) <= self.params.goal_tol + self.s.arrive_slack_m:
                    return "arrived"
                if not self.replan("path ended away from the goal"):
                    return "stuck"
                continue
            if self._sharp_turn_handled(cmd, x, y):
                continue
            self._tick(cmd.left, cmd.right)
            trigger = self._trigger(touching_prev)
            touching_prev = w.touching()
            if trigger is not None:
                if not self.recover(trigger):
                    return "stuck"
                touching_prev = w.touching()
                continue
            if not self._replan_if_needed():
                return "stuck"
        return "timeout"
