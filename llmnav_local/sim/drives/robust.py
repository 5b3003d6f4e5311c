"""The `robust` drive: the paper's controller under a supervisor that checks progress, replans
and runs bounded behaviours (after Nav2's behaviour tree: progress checker, recovery sequence).
Its numbers are RobustSettings (sim.drive_settings); its behaviours are classes registered by
name (sim.drives.behaviours, sim.drives.tight_spots).

Per control tick (30 Hz):
* progress: the remaining path length (robot -> tracked waypoint -> ... -> goal) must drop by
  progress_m within progress_window_s (5 s: longer than the measured ~3.7 s half turn in place,
  which makes no distance progress). Failing that, or on contact with an obstacle, a recovery
  round runs.
* replanning (Replan): when the robot is more than off_path_m from the path it follows, or a cell
  of the path ahead became non-traversable (a simulated 2-D range scan, every scan_every ticks,
  marks obstacles that are not on the map), it plans again from where it is (cost-aware A*).
* a recovery round: BackUp along the last driven path (up to backup_m, backup_s), TurnToFree
  (the heading with most clearance, up to turn_s), Replan from the current pose. At most
  max_rounds rounds and max_replans replans; then the fallback behaviours (any registered
  besides these), and only after them does the drive end "stuck". Every step is bounded in time
  and the whole drive by its time-out, so no sequence can loop forever; every behaviour's run is
  logged in DriveResult.recoveries.
* tight spots, on a motion model (MotionModel: a second PyBullet world built from the map, into
  which the drive copies its exact state): a start whose footprint is within escape_below_m of
  furniture first escapes (Escape: a beam search over short wheel primitives for a way out that
  touches nothing, or, where none exists, the fewest touches); before a sharp turn near
  furniture the follower's own turn is tried there (TurnCheck) and kept only if it keeps
  turn_safe_m of clearance, else a CarefulTurn (the other direction, or reversing) or MakeRoom (a
  straight move), each also tried there first. Kinematic models cannot do this here: the
  Husky's in-place turn depends on its world heading (sim.kinematics.measure_turn_by_heading).
"""
from __future__ import annotations

import copy
import math
import zlib

import numpy as np

from llmnav_local.robotics.control import ControllerParams, PathFollower, robust_params, wrap_angle
from llmnav_local.robotics.costgrid import INSCRIBED, CostGrid
from llmnav_local.robotics.doorway_lines import DOORWAY_ENTRY_TOL_M, doorway_entries
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.planners import cost_grid_of
from llmnav_local.robotics.polyline import point_to_polyline
from llmnav_local.robotics.shortcut import segment_cells
from llmnav_local.robotics.state import DriveResult
from llmnav_local.sim.drive_settings import DriveSettings, RobustSettings
from llmnav_local.sim.drives import tight_spots  # noqa: F401  (registers Escape, TurnCheck, CarefulTurn, MakeRoom)
from llmnav_local.sim.drives.behaviours import BEHAVIOURS
from llmnav_local.sim.drives.recorder import DriveRecorder
from llmnav_local.sim.drives.registry import register_drive
from llmnav_local.sim.motion_model import MotionModel
from llmnav_local.sim.profile import PROFILE
from llmnav_local.sim.settings import CONTROL_HZ

# [m] PyBullet's ray hits lie within 1 mm of the shape they hit (measured on the bundled scenes:
# at most 0.00099 m outside the footprint, over 21,000 hits): ten times that
SCAN_HIT_SLACK_M = 0.01


def scan_can_mark(world, cg: CostGrid, new_obstacle_m: float) -> bool:
    """Could a range scan of `world` mark anything on `cg`? RobustDrive._sense marks a hit only
    where the map's distance to its nearest obstacle cell exceeds new_obstacle_m, and every hit
    lies on an obstacle (within SCAN_HIT_SLACK_M of its footprint). So when, for every obstacle
    of the world, every cell whose centre lies within SCAN_HIT_SLACK_M plus half a cell diagonal
    of its footprint is within new_obstacle_m of a mapped obstacle (or off the map), no scan can
    mark anything: its answer is 0 without casting a ray. The map's distances only shrink as
    cells are marked, so the answer holds for the rest of the drive. A world with furniture the
    map lacks (tests add boxes), or a thin object the map's cells miss, answers True.
    The answer is kept per world, obstacle set and distance field."""
    fps = world.footprints() if hasattr(world, "footprints") else None
    if fps is None:
        return True  # a fake world: scan as always
    key = (len(fps), cg.shape, cg.resolution, tuple(cg.base.origin), new_obstacle_m,
           zlib.crc32(np.ascontiguousarray(cg.dist).tobytes()))
    kept = world.__dict__.get("_scan_can_mark")
    if kept is not None and kept[0] == key:
        return kept[1]
    res, (ox, oy) = cg.resolution, cg.base.origin
    rows, cols = cg.shape
    reach = SCAN_HIT_SLACK_M + res * math.sqrt(2) / 2
    answer = False
    for kind, x, y, yaw, hx, hy in fps.values():
        r = (hx if kind == "cylinder" else math.hypot(hx, hy)) + reach
        j0, j1 = max(0, math.floor((x - r - ox) / res)), min(cols, math.ceil((x + r - ox) / res) + 1)
        i0, i1 = max(0, math.floor((y - r - oy) / res)), min(rows, math.ceil((y + r - oy) / res) + 1)
        if i0 >= i1 or j0 >= j1:
            continue  # off the map: its hits are never marked
        X = ox + (np.arange(j0, j1) + 0.5) * res - x
        Y = (oy + (np.arange(i0, i1) + 0.5) * res - y)[:, None]
        if kind == "cylinder":
            d = np.maximum(np.hypot(X, Y) - hx, 0.0)
        else:
            c, s = math.cos(yaw), math.sin(yaw)
            u, v = np.abs(c * X + s * Y) - hx, np.abs(-s * X + c * Y) - hy
            d = np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))
        if (cg.dist[i0:i1, j0:j1][d <= reach] > new_obstacle_m).any():
            answer = True
            break
    world.__dict__["_scan_can_mark"] = (key, answer)
    return answer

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


class RobustDrive:
    """One drive of `world` toward `goal` on `cg`, starting from `waypoints` (world [m]): the
    follower under a supervisor that runs the registered behaviours (sim.drives.behaviours)."""

    def __init__(self, world, cg: CostGrid, waypoints, goal, params: ControllerParams | None = None,
                 timeout_s: float | None = None, settings: RobustSettings | None = None, scan: bool = True):
        self.w, self.cg = world, cg
        self.s = s = settings or RobustSettings()
        self.params = params or robust_params()
        self.rec = DriveRecorder(world, goal)  # what min_goal_dist_m is measured to: the caller's judged point
        # where the path ends: replans go there, arrival is judged there (for a point inside
        # furniture the planner moved it; the caller's point may be unreachable)
        self.target = tuple(waypoints[-1])
        # the range scan runs only where it could see something the map lacks (scan_can_mark)
        self.scan = scan and scan_can_mark(world, cg, s.new_obstacle_m)
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        # the paper drive's time-out plus room for the recoveries
        self.timeout_s = timeout_s if timeout_s is not None else \
            s.timeout_base_s + s.timeout_per_path * length / self.params.max_speed
        self.b = {name: cls(self) for name, cls in BEHAVIOURS.items()}  # this drive's behaviours, by name
        self.fallbacks = [b for b in self.b.values() if b.fallback]  # run when the others have failed
        self._no_better_turn: set = set()
        self.rounds = 0
        self.path_no = 0
        self.set_path(list(waypoints))

    # --- what the behaviours use -----------------------------------------------------------
    @property
    def pose(self):
        return self.rec.pose

    @property
    def log(self) -> list[dict]:
        return self.rec.events

    @property
    def replans(self) -> int:
        return self.b["replan"].count

    def model(self) -> MotionModel | None:
        """The world's motion model, or None with use_motion_model off or no model for this world."""
        return MotionModel.of(self.w, self.s) if self.s.use_motion_model else None

    def t(self) -> float:
        return self.rec.t()

    def tick(self, left: float, right: float) -> None:
        self.rec.tick(left, right)

    def event(self, kind: str, why: str, **extra) -> dict:
        return self.rec.event(kind, why, **extra)

    def clearance(self, x, y) -> float:
        """The map's distance [m] from (x, y) to the nearest obstacle cell (0 off the map)."""
        c = self.cg.to_cell((x, y))
        return float(self.cg.dist[c]) if self.cg.in_bounds(c) else 0.0

    def replan(self, why: str) -> bool:
        prev = PROFILE.switch("planning")
        try:
            return self.b["replan"].run(why)
        finally:
            PROFILE.switch(prev)

    def set_path(self, waypoints) -> None:
        # waypoints within prune_m of the robot would make it turn on the spot toward a point it
        # is already at: skip them while the straight line past them stays traversable
        while len(waypoints) > 2 and math.dist(waypoints[0], waypoints[1]) < self.s.prune_m \
                and self._line_ok(waypoints[0], waypoints[2]):
            waypoints = [waypoints[0]] + waypoints[2:]
        self.waypoints = waypoints
        self._ahead: dict[int, float] = {}  # follower index -> path length from that waypoint on
        tols = None
        if self.cg.base.doorways:  # a home: where the path turns onto a doorway's line, on it
            tols = [DOORWAY_ENTRY_TOL_M if entry else self.params.waypoint_tol
                    for entry in doorway_entries(self.cg, waypoints)]
        self.follower = PathFollower(waypoints, self.params, tols)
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
        ahead = self._ahead.get(f.index)
        if ahead is None:  # summed once per tracked waypoint, as it was summed every tick
            pts = self.waypoints[f.index:]
            ahead = self._ahead[f.index] = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
        return math.dist((x, y), self.waypoints[f.index]) + ahead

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
        with PROFILE.section("scan"):
            return self._mark_scan()

    def _mark_scan(self) -> int:
        pts = self.w.scan()
        if not pts:
            return 0
        i, j = self.cg.base.to_cells(pts)
        rows, cols = self.cg.shape
        ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        ok[ok] = self.cg.dist[i[ok], j[ok]] > self.s.new_obstacle_m
        new = [pts[k] for k in np.flatnonzero(ok)]
        return self.cg.mark_lethal(new) if new else 0

    def recover(self, why: str) -> bool:
        """One recovery round (back up, turn toward free space, replan); once the rounds have run
        out, the fallback behaviours in turn until one succeeds. False: nothing helped."""
        if self.rounds < self.s.max_rounds:
            self.rounds += 1
            self.b["back_up"].run(why)
            self.b["turn"].run(why)
            return self.replan(f"recovery {self.rounds}: {why}")
        return any(b.run(why) for b in self.fallbacks)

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
        if abs(active) > self.s.sharp_turn_rad and self.clearance(x, y) < self.s.turn_clearance_m:
            key = (self.path_no, self.follower.index, cmd.reverse)
            if key not in self._no_better_turn and not self.b["turn_check"].run("sharp turn", cmd):
                if self.b["careful_turn"].run("turn near furniture", cmd) or self.b["make_room"].run("no room", cmd):
                    return True
                self._no_better_turn.add(key)  # nothing better than the follower's own turn here
        return False

    def _trigger(self, touching_prev) -> str | None:
        """Why a recovery round must run now (a new contact, no progress), or None."""
        t, w = self.t(), self.w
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
        while self.b["escape"].run("start pose close to furniture"):
            touching_prev = w.touching()
        while self.t() < self.timeout_s:
            x, y = self.pose.x, self.pose.y
            speed = w.speed()
            prev = PROFILE.switch("controller")
            cmd = self.follower.step(x, y, self.pose.yaw, speed, dt)
            PROFILE.switch(prev)
            if cmd.done:
                if math.dist((x, y), self.target) <= self.params.goal_tol + self.s.arrive_slack_m:
                    return "arrived"
                if not self.replan("path ended away from the goal"):
                    return "stuck"
                continue
            if self._sharp_turn_handled(cmd, x, y):
                continue
            self.tick(cmd.left, cmd.right)
            prev = PROFILE.switch("checks")
            trigger = self._trigger(touching_prev)
            PROFILE.switch(prev)
            touching_prev = w.touching()
            if trigger is not None:
                if not self.recover(trigger):
                    return "stuck"
                touching_prev = w.touching()
                continue
            prev = PROFILE.switch("checks")
            ok = self._replan_if_needed()
            PROFILE.switch(prev)
            if not ok:
                return "stuck"
        return "timeout"
