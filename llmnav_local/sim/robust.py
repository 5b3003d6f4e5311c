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

from llmnav_local.robotics.control import ControllerParams, PathFollower, robust_params, wrap_angle
from llmnav_local.robotics.costgrid import INSCRIBED, CostGrid, plan_on_cost, shorten_on_cost
from llmnav_local.robotics.polyline import point_to_polyline
from llmnav_local.robotics.shortcut import segment_cells
from llmnav_local.robotics.state import DriveResult
# the motion model's primitives and the trigger of the start escape, re-exported for the tests
from llmnav_local.sim.motion_model import PRIMITIVE_BRAKE_S, PRIMITIVE_S, PRIMITIVES, MotionModel  # noqa: F401
from llmnav_local.sim.tight_spots import ESCAPE_BELOW_M, TURN_CLEARANCE_M, TightSpots  # noqa: F401

PROGRESS_M = 0.05  # [m] remaining path length must drop by this ...
PROGRESS_WINDOW_S = 5.0  # [s] ... within this
OFF_PATH_M = 0.6  # [m] farther than this from the path: replan
SCAN_EVERY = 10  # control ticks between range scans (3 Hz)
MAX_ROUNDS = 3  # recovery rounds per drive
MAX_REPLANS = 10  # replans per drive (recoveries included)
BACKUP_M = 0.4  # [m] back-up distance along the driven path
BACKUP_S = 3.0  # [s]
BACKUP_SPEED = 0.3  # [m/s]
TURN_S = 3.0  # [s] longest in-place turn of a recovery
TURN_TOL = 0.2  # [rad]
NEW_OBSTACLE_M = 0.12  # a scan hit this far from every mapped obstacle is a new obstacle
PRUNE_M = 0.3  # [m] first waypoints closer than this to the robot are skipped
# the drive tries its manoeuvres in tight spots on a motion model first (MotionModel); off: the
# geometric checks alone (footprint swept about the base origin, map clearance), as in the first version
USE_MOTION_MODEL = True


class RobustDrive(TightSpots):
    """One drive of `world` toward `goal` on `cg`, starting from `waypoints` (world [m])."""

    def __init__(self, world, cg: CostGrid, waypoints, goal, params: ControllerParams | None = None,
                 timeout_s: float | None = None, max_rounds: int = MAX_ROUNDS, max_replans: int = MAX_REPLANS,
                 scan: bool = True):
        self.w, self.cg = world, cg
        self.params = params or robust_params()
        self.goal = tuple(goal)  # what min_goal_dist_m is measured to (the caller's judged point)
        # where the path ends: replans go there, arrival is judged there (for a point inside
        # furniture the planner moved it; the caller's point may be unreachable)
        self.target = tuple(waypoints[-1])
        self.max_rounds, self.max_replans, self.scan = max_rounds, max_replans, scan
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        # the paper drive's time-out plus room for the recoveries
        self.timeout_s = timeout_s if timeout_s is not None else 25.0 + 3.0 * length / self.params.max_speed
        self.log: list[dict] = []
        self.made_room = 0
        self.careful_turns = 0
        self.escapes = 0
        self._turn_checked: dict = {}
        self._no_better_turn: set = set()
        self.turn_checks: list[float] = []  # least clearance the model predicted for each checked turn
        self.rounds = 0
        self.replans = 0
        self._set_path(list(waypoints))

    # --- helpers --------------------------------------------------------------------------
    def _model(self) -> MotionModel | None:
        """The world's motion model, or None with USE_MOTION_MODEL off or no model for this world."""
        return MotionModel.of(self.w) if USE_MOTION_MODEL else None

    def _t(self) -> float:
        return self.w.sim_time - self.t0

    def _set_path(self, waypoints) -> None:
        # waypoints within PRUNE_M of the robot would make it turn on the spot toward a point it
        # is already at: skip them while the straight line past them stays traversable
        while len(waypoints) > 2 and math.dist(waypoints[0], waypoints[1]) < PRUNE_M and self._line_ok(waypoints[0], waypoints[2]):
            waypoints = [waypoints[0]] + waypoints[2:]
        self.waypoints = waypoints
        self.follower = PathFollower(waypoints, self.params)
        self.path_no = getattr(self, "path_no", 0) + 1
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

    def _tick(self, left: float, right: float) -> None:
        w = self.w
        self.max_wheel = max(self.max_wheel, abs(left), abs(right))
        w.set_wheels(left, right)
        w.step(self.ticks)
        self.pose = w.get_husky_position()
        p = (self.pose.x, self.pose.y)
        self.dist += math.dist(self.traj[-1], p)
        self.traj.append(p)
        self.min_goal = min(self.min_goal, math.dist(p, self.goal))
        self.n_ticks += 1

    def _event(self, kind: str, why: str, **extra) -> dict:
        e = {"t": round(self._t(), 2), "kind": kind, "why": why,
             "at": [round(self.pose.x, 3), round(self.pose.y, 3)], **extra}
        self.log.append(e)
        return e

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
        if not self.scan or not hasattr(self.w, "scan"):
            return 0
        pts = self.w.scan()
        if not pts:
            return 0
        i, j = self.cg.base.to_cells(pts)
        rows, cols = self.cg.shape
        ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        ok[ok] = self.cg.dist[i[ok], j[ok]] > NEW_OBSTACLE_M
        new = [pts[k] for k in np.flatnonzero(ok)]
        return self.cg.mark_lethal(new) if new else 0

    def replan(self, why: str) -> bool:
        if self.replans >= self.max_replans:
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
    def back_up(self, why: str) -> None:
        """Reverse along the driven trajectory, up to BACKUP_M or BACKUP_S."""
        start = (self.pose.x, self.pose.y)
        target, acc = self.traj[0], 0.0
        for a, b in zip(reversed(self.traj[:-1]), reversed(self.traj[1:])):
            acc += math.dist(a, b)
            target = a
            if acc >= BACKUP_M:
                break
        if math.dist(target, start) < 0.1:  # nothing driven to back along: the move that gains clearance
            move = self._escape_move(min_gain=0.0) or (-BACKUP_SPEED, -BACKUP_SPEED)
            c0 = self.w.collisions
            moved, _ = self._drive_for_clearance(move, BACKUP_M)
            self._event("back_up", why, moved_m=moved, new_contacts=self.w.collisions - c0,
                        direction="forward" if move[0] + move[1] > 0 else "back")
            return
        t_end = self._t() + BACKUP_S
        c0 = self.w.collisions
        touching0 = set(getattr(self.w, "_touching", ()))
        while self._t() < t_end:
            x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
            if math.dist((x, y), target) < 0.08 or math.dist((x, y), start) >= BACKUP_M:
                break
            # heading error seen from the rear
            e = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw - math.pi)
            turn = max(-0.3, min(0.3, 1.5 * e))
            self._tick(-BACKUP_SPEED + turn, -BACKUP_SPEED - turn)
            touching = set(getattr(self.w, "_touching", ()))
            if touching - touching0:  # the rear touched something new
                break
        self._tick(0.0, 0.0)
        self._event("back_up", why, moved_m=round(math.dist(start, (self.pose.x, self.pose.y)), 3),
                    new_contacts=self.w.collisions - c0)

    def free_heading(self) -> float:
        """Heading [rad] whose ray over 0.3-1.0 m keeps the most clearance (sum of distances)."""
        best, best_h = -1.0, self.pose.yaw
        for k in range(16):
            h = self.pose.yaw + k * math.pi / 8
            score = 0.0
            for r in (0.3, 0.6, 1.0):
                c = self.cg.to_cell((self.pose.x + r * math.cos(h), self.pose.y + r * math.sin(h)))
                score += float(self.cg.dist[c]) if self.cg.in_bounds(c) else 0.0
            score -= 0.01 * abs(wrap_angle(h - self.pose.yaw))  # prefer the smaller turn on ties
            if score > best:
                best, best_h = score, h
        return wrap_angle(best_h)

    def turn_to_free(self, why: str) -> None:
        target = self.free_heading()
        t_end = self._t() + TURN_S
        yaw0 = self.pose.yaw
        s = self.params.turn_speed
        while self._t() < t_end:
            e = wrap_angle(target - self.pose.yaw)
            if abs(e) < TURN_TOL:
                break
            self._tick(-s if e > 0 else s, s if e > 0 else -s)
        self._tick(0.0, 0.0)
        self._event("turn", why, toward_deg=round(math.degrees(target), 1),
                    turned_deg=round(math.degrees(wrap_angle(self.pose.yaw - yaw0)), 1))

    def recover(self, why: str) -> bool:
        """One recovery round; False once the rounds have run out."""
        if self.rounds >= self.max_rounds:
            return False
        self.rounds += 1
        self.back_up(why)
        self.turn_to_free(why)
        return self.replan(f"recovery {self.rounds}: {why}")

    # --- the drive ------------------------------------------------------------------------
    def run(self) -> DriveResult:
        from llmnav_local.sim.world import CONTROL_HZ, PHYSICS_HZ

        w, p = self.w, self.params
        self.ticks = PHYSICS_HZ // CONTROL_HZ
        dt = 1.0 / CONTROL_HZ
        t0_wall, self.t0, c0 = time.perf_counter(), w.sim_time, w.collisions
        self.pose = w.get_husky_position()
        self.traj = [(self.pose.x, self.pose.y)]
        self.dist, self.max_wheel, self.n_ticks = 0.0, 0.0, 0
        self.min_goal = math.dist(self.traj[0], self.goal)
        reason = "timeout"
        # a contact present before the drive starts (a start pose against furniture) is not new
        touching_prev: set = set(getattr(w, "_touching", ()))
        if hasattr(w, "prime_contacts"):
            touching_prev = w.prime_contacts()
        self.start_contact = bool(touching_prev)
        # a trapped start (footprint against furniture): leave it before following the path
        while self.escape("start pose close to furniture"):
            touching_prev = set(getattr(w, "_touching", ()))
        while self._t() < self.timeout_s:
            x, y = self.pose.x, self.pose.y
            cmd = self.follower.step(x, y, self.pose.yaw, w.speed(), dt)
            if cmd.done:
                if math.dist((x, y), self.target) <= p.goal_tol + 0.05:
                    reason = "arrived"
                    break
                if not self.replan("path ended away from the goal"):
                    reason = "stuck"
                    break
                continue
            active = wrap_angle(cmd.e_theta - math.pi) if cmd.reverse else cmd.e_theta
            if abs(active) > 0.3 and self._clearance(x, y) < TURN_CLEARANCE_M:  # a sharp turn near furniture
                key = (self.path_no, self.follower.index, cmd.reverse)
                if key not in self._no_better_turn and not self.turn_is_safe(cmd):
                    if self.careful_turn(cmd.e_theta) or self.make_room():
                        continue
                    self._no_better_turn.add(key)  # nothing better than the follower's own turn here
            self._tick(cmd.left, cmd.right)
            t = self._t()
            # contact with an obstacle: recover at once
            touching = set(getattr(w, "_touching", ()))
            trigger = None
            if touching - touching_prev:
                trigger = "contact with " + ", ".join(sorted(w.obstacles.get(b, "?") for b in touching - touching_prev)) \
                    if hasattr(w, "obstacles") else "contact"
            touching_prev = touching
            rem = self._remaining(self.pose.x, self.pose.y)
            if self.t_best is None or rem < self.best_remaining - PROGRESS_M:
                self.best_remaining, self.t_best = rem, t
            elif t - self.t_best > PROGRESS_WINDOW_S:
                trigger = f"no progress for {PROGRESS_WINDOW_S:g} s"
            if trigger is not None:
                if not self.recover(trigger):
                    reason = "stuck"
                    break
                touching_prev = set(getattr(w, "_touching", ()))
                continue
            # replanning: off the path, or the path ahead blocked by something newly seen
            if self.n_ticks % SCAN_EVERY == 0 and self._sense() and self._path_ahead_blocked():
                if not self.replan("path ahead blocked"):
                    if not self.recover("path ahead blocked, no route around"):
                        reason = "stuck"
                        break
                continue
            if not self.follower.finished:
                pts = self.waypoints[max(0, self.follower.index - 1):]
                off = point_to_polyline((self.pose.x, self.pose.y), pts)
                if off > OFF_PATH_M:
                    if not self.replan(f"{off:.2f} m off the path"):
                        if not self.recover("off the path, replan failed"):
                            reason = "stuck"
                            break
        w.set_wheels(0, 0)
        w.step(PHYSICS_HZ // 10)  # brake
        self.pose = w.get_husky_position()
        end = (self.pose.x, self.pose.y)
        self.dist += math.dist(self.traj[-1], end)
        self.traj.append(end)
        if reason == "stuck" and self.log:
            self.log.append({"t": round(self._t(), 2), "kind": "gave_up",
                             "why": f"{self.rounds} recovery rounds, {self.replans} replans tried"})
        return DriveResult(reason == "arrived", reason, self.pose, self.dist, self._t(),
                           time.perf_counter() - t0_wall, w.collisions - c0, self.traj, self.max_wheel,
                           min(self.min_goal, math.dist(end, self.goal)), planner="robust",
                           recoveries=self.log, replans=self.replans)
