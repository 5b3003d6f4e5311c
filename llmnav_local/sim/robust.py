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

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as pb

from llmnav_local.robotics.control import (HUSKY_TRACK_M, MEASURED, ControllerParams, PathFollower, robust_params,
                                           wrap_angle)
from llmnav_local.robotics import footprint
from llmnav_local.robotics.costgrid import INSCRIBED, CostGrid, plan_on_cost, shorten_on_cost
from llmnav_local.robotics.shortcut import segment_cells
from llmnav_local.robotics.state import DriveResult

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
# turning in place sweeps ~1.0 m (quarter turn, control.MEASURED): with less clearance than this
# the robot first drives straight (forward or back, whichever gains clearance) before it turns
TURN_CLEARANCE_M = 0.75  # below this, make room first ...
ROOM_TARGET_M = 0.85  # ... until this much clearance (or no more gain)
MAKE_ROOM_M = 0.5  # [m] longest such straight move
MAKE_ROOM_PER_DRIVE = 4
MAKE_ROOM_STEPS = (0.1, 0.2, 0.3, 0.45)  # [m] straight moves tried on the motion model, shortest first
MAKE_ROOM_SPEED = 0.3  # [m/s]
MAKE_ROOM_BRAKE_TICKS = 4
PRUNE_M = 0.3  # [m] first waypoints closer than this to the robot are skipped
# the collision footprint in the base frame (robotics.footprint: the chassis box and the wheels'
# outer sides), sampled along the outline every ~0.1 m
FOOTPRINT_PTS = footprint.outline(0.1)
CAREFUL_TURNS_PER_DRIVE = 6
# the drive tries its manoeuvres in tight spots on a motion model first (MotionModel); off: the
# geometric checks alone (footprint swept about the base origin, map clearance), as in the first version
USE_MOTION_MODEL = True
# before a sharp turn near furniture, the follower's turn is tried on the motion model: kept when
# the footprint keeps TURN_SAFE_M of clearance, else a careful turn or making room first
TURN_SAFE_M = 0.03  # [m]
TURN_CHECK_S = 6.0  # [s] longest turn tried ...
TURN_CHECK_AFTER_S = 0.5  # [s] ... and how long after it the rollout goes on
# start escape: a start pose whose footprint is closer than ESCAPE_BELOW_M to furniture (a trapped
# start) first leaves along the most clearance, searched on the motion model (MotionModel)
ESCAPE_BELOW_M = 0.05  # [m] footprint clearance that triggers the escape ...
ESCAPE_TO_M = 0.12  # [m] ... and the clearance it searches for
ESCAPE_FAR_M = 0.25  # [m] a second escape, where the follower would still touch something from the first
ESCAPE_CHECK_S = 4.0  # [s] unless the follower's own first seconds, tried on the model, touch nothing
ESCAPE_DEPTH = 10  # primitives per escape at most
ESCAPE_BEAM = 4  # states kept per depth
ESCAPE_ATTEMPTS = 2  # searches per drive
ESCAPE_TOUCH_DEPTH = 16  # ... searched deeper and wider (a boxed-in start needs a long wriggle)
ESCAPE_TOUCH_BEAM = 6
ESCAPE_EXPLORE = 0.2  # rank bonus per metre moved from the start (up to 0.5 m): where the map's
# clearance is flat (a gap between two pieces of furniture) the search still moves along
ESCAPE_MAX_TOUCHES = 1  # a start with no contact-free way out: the way out with the fewest touches, up to this
PRIMITIVE_S = 0.3  # [s] wheels on ...
PRIMITIVE_BRAKE_S = 0.15  # [s] ... then stopped: every primitive ends at rest
# (left, right) wheel speeds [m/s]: straight, in-place spins, pivots on one wheel, gentle arcs
PRIMITIVES = {"forward": (0.25, 0.25), "back": (-0.25, -0.25), "spin left": (-0.3, 0.3), "spin right": (0.3, -0.3),
              "pivot left": (0.0, 0.3), "pivot right": (0.3, 0.0), "back pivot left": (-0.3, 0.0),
              "back pivot right": (0.0, -0.3), "arc left": (0.1, 0.3), "arc right": (0.3, 0.1),
              "back arc left": (-0.3, -0.1), "back arc right": (-0.1, -0.3)}


def _polyline_distance(p, pts) -> float:
    if len(pts) == 1:
        return math.dist(p, pts[0])
    best = math.inf
    for a, b in zip(pts, pts[1:]):
        ax, ay = a
        dx, dy = b[0] - ax, b[1] - ay
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
        best = min(best, math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy))
    return best


class MotionModel:
    """The robot's model of itself in the mapped room: a second PyBullet world built from the
    map (the scene the planner uses), holding the same Husky. The drive copies its measured state
    into it (pose, velocities, wheel joints) and tries short motions there before making them.

    Why a physics model and not a kinematic one: a skid-steered Husky's in-place turn in PyBullet
    depends on its heading in the world (friction acts along the world's axes): from rest at
    yaw 0 a quarter turn at 0.39 m/s per wheel slides the base ~0.3 m backward, at yaw 0.7 it
    drifts sideways instead (sim.kinematics.measure_turn_by_heading). No body-frame model of the
    turn predicts the swept footprint to the few centimetres a trapped start needs.
    """

    def __init__(self, scene):
        from llmnav_local.sim.world import World

        self.w = World(scene, planner="paper")
        self.client, self.robot = self.w.client, self.w.robot
        self._near = None  # obstacles a search checks (those near its start)
        self._cache: dict = {}
        import os
        import tempfile

        fd, self._file = tempfile.mkstemp(prefix="llmnav-model-", suffix=".bullet")
        os.close(fd)
        self._syncs = 0

    @classmethod
    def of(cls, world) -> "MotionModel | None":
        """The model of `world` (built once per world); None for a world without a map or physics,
        or with USE_MOTION_MODEL off (then the drive falls back on its geometric checks)."""
        if not USE_MOTION_MODEL or not hasattr(world, "client") or not hasattr(world, "scene"):
            return None
        m = world.__dict__.get("_motion_model")
        if m is None:
            import weakref

            m = cls(world.scene)
            world.__dict__["_motion_model"] = m
            weakref.finalize(world, m.close)
        return m

    def sync(self, real) -> None:
        """Copy the world's state into the model. The whole dynamics state goes through a .bullet
        file (saveBullet / restoreState), contact and solver caches included, so the model
        replays the world exactly (a hand copy of pose, velocities and joints does not: near a
        contact the first steps then differ by millimetres, and so does the outcome). A world
        with bodies the map does not have (tests add obstacles) gets the hand copy."""
        from llmnav_local.sim.world import WHEEL_JOINTS

        c, rc = self.client, real.client
        if pb.getNumBodies(physicsClientId=rc) == pb.getNumBodies(physicsClientId=c):
            # a new name every time: PyBullet keeps what it read from a file name and would
            # restore the first state again
            import os

            self._syncs += 1
            path = f"{self._file}.{self._syncs}"
            pb.saveBullet(path, physicsClientId=rc)
            pb.restoreState(fileName=path, physicsClientId=c)
            os.unlink(path)
            return
        pos, orn = pb.getBasePositionAndOrientation(real.robot, physicsClientId=rc)
        lin, ang = pb.getBaseVelocity(real.robot, physicsClientId=rc)
        pb.restoreState(stateId=self.w._initial_state, physicsClientId=c)
        pb.resetBasePositionAndOrientation(self.robot, pos, orn, physicsClientId=c)
        pb.resetBaseVelocity(self.robot, lin, ang, physicsClientId=c)
        for j in WHEEL_JOINTS:
            q, dq = pb.getJointState(real.robot, j, physicsClientId=rc)[:2]
            pb.resetJointState(self.robot, j, q, dq, physicsClientId=c)

    def clearance(self, limit: float = 0.3) -> float:
        """Least distance [m] between the robot's collision shapes and any wall or furniture
        (negative: overlapping), capped at `limit`."""
        best = limit
        for b in self._near if self._near is not None else self.w.obstacles:
            for pt in pb.getClosestPoints(self.robot, b, limit, physicsClientId=self.client):
                best = min(best, pt[8])
        return best

    def touching(self) -> frozenset:
        """The walls and furniture the robot touches now (as World counts contacts)."""
        return frozenset(pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                         if pt[2] in self.w.obstacles)

    def rollout(self, left: float, right: float, touching: frozenset = frozenset(), on_s: float = PRIMITIVE_S,
                brake_s: float = PRIMITIVE_BRAKE_S) -> tuple[float, float, int, frozenset]:
        """Apply (left, right) for on_s, then stop for brake_s. Returns the least and the final
        clearance on the way, the new touches (counted as World counts them, from `touching`,
        what was touched before) and what is touched at the end."""
        from llmnav_local.sim.world import CONTROL_HZ, PHYSICS_HZ

        ticks = PHYSICS_HZ // CONTROL_HZ
        worst, new = math.inf, 0
        n_on = int(round(on_s * CONTROL_HZ))
        for k in range(int(round((on_s + brake_s) * CONTROL_HZ))):
            if k == 0 or k == n_on:
                self.w.set_wheels(*((left, right) if k == 0 else (0.0, 0.0)))
            for _ in range(ticks):
                pb.stepSimulation(physicsClientId=self.client)
            now = self.touching()
            new += len(now - touching)
            touching = now
            worst = min(worst, self.clearance())
        return worst, self.clearance(), new, touching

    def _pose(self):
        (x, y, _), orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        return x, y, pb.getEulerFromQuaternion(orn)[2]

    def _state_key(self):
        c = self.client
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        vel = pb.getBaseVelocity(self.robot, physicsClientId=c)
        return tuple(round(v, 9) for v in (*pos, *orn, *vel[0], *vel[1]))

    def plan_escape(self, openness=None, target_m: float = ESCAPE_TO_M, depth: int = ESCAPE_DEPTH,
                    beam: int = ESCAPE_BEAM, touching: frozenset = frozenset()) -> tuple[list[str], float, int]:
        """Beam search over PRIMITIVES from the synced state for a sequence that ends with at
        least target_m clearance. First without touching anything and without coming closer to
        anything than the start did (nor closer than 2 cm, where the start had that much); when
        no such sequence exists (a start boxed in tighter than the robot can turn), with as few
        touches as it takes (up to ESCAPE_MAX_TOUCHES, counted as World counts collisions).
        States rank by clearance plus half of `openness(x, y)` (the map's free distance around
        the centre, capped at 1 m): the search leaves along the direction of most clearance.
        Returns (names, final clearance, touches): the best sequence found when none reaches
        target_m, [] when no primitive helps.

        The search is deterministic in the synced state, so its answer is kept per state (the
        bench starts many trials from one pose: a trapped start is searched once per process)."""
        c = self.client
        self._near = None
        c0 = self.clearance()
        key = (self._state_key(), target_m, depth, beam, touching)
        if key in self._cache:
            return self._cache[key]
        self._near = [b for b in self.w.obstacles if pb.getClosestPoints(self.robot, b, 1.5, physicsClientId=c)]
        # search states as .bullet files: an in-memory saveState restored later does not replay
        # a contact exactly as the uninterrupted motion does (the world makes the latter)
        import os
        import tempfile

        folder = tempfile.mkdtemp(prefix="llmnav-escape-")
        states = []

        def save() -> str:
            path = os.path.join(folder, f"{len(states)}.bullet")
            pb.saveBullet(path, physicsClientId=c)
            states.append(path)
            return path

        root = save()

        x0, y0, _ = self._pose()

        def rank(end):
            x, y, _ = self._pose()
            return (end + 0.5 * min(1.0, openness(x, y) if openness else 0.0)
                    + ESCAPE_EXPLORE * min(0.5, math.hypot(x - x0, y - y0)))

        def search(allowed: int, floor: float, depth: int = depth, beam: int = beam):
            frontier = [(0, rank(c0), c0, [], root, touching)]
            best = (0, rank(c0) + 1e-3, c0, [])
            x, y, yaw = self._pose()
            seen = {(round(x / 0.02), round(y / 0.02), round(yaw / math.radians(4)) % 90)}
            for _ in range(depth):
                cand = []
                for n0, _r, _cl, seq, st, tch in frontier:
                    for name, (left, right) in PRIMITIVES.items():
                        pb.restoreState(fileName=st, physicsClientId=c)
                        worst, end, new, tch_end = self.rollout(left, right, tch)
                        n = n0 + new
                        if n > allowed or (allowed == 0 and worst < floor):
                            continue  # touched, or came closer to something than the start did
                        x, y, yaw = self._pose()
                        k = (round(x / 0.02), round(y / 0.02), round(yaw / math.radians(4)) % 90, n)
                        if k in seen:
                            continue
                        seen.add(k)
                        if end >= target_m and not tch_end:
                            return seq + [name], end, n
                        cand.append((n, rank(end), end, seq + [name], save(), tch_end))
                if not cand:
                    break
                cand.sort(key=lambda t: (t[0], -t[1]))
                frontier = cand[:beam]
                for n, r, end, seq, _st, tch in cand:
                    # the best way out that ends touching nothing; with touches allowed, one
                    # that touches counts only when it gains at least 2 cm more
                    gain = 0.0 if n <= best[0] else 0.02 * (n - best[0])
                    if not tch and r > best[1] + gain:
                        best = (n, r, end, seq)
            return best[3], best[2], best[0]

        try:
            result = search(0, min(c0, 0.02) - 0.002)
            for allowed in range(1, ESCAPE_MAX_TOUCHES + 1):
                if result[1] >= target_m:
                    break
                other = search(allowed, -math.inf, ESCAPE_TOUCH_DEPTH, ESCAPE_TOUCH_BEAM)
                if other[1] > result[1] + 0.02 * (other[2] - result[2]):
                    result = other
        finally:
            import shutil

            shutil.rmtree(folder, ignore_errors=True)
            self._near = None
        self._cache[key] = result
        return result

    def follow(self, follower, first, max_s: float, done) -> float:
        """Run `follower` (a copy: its PID state changes) in the model from the synced state,
        starting with the wheel speeds `first`, until `done(command)` or max_s; the least
        clearance [m] on the way."""
        from llmnav_local.sim.world import CONTROL_HZ, PHYSICS_HZ

        ticks, dt = PHYSICS_HZ // CONTROL_HZ, 1.0 / CONTROL_HZ
        self._near = [b for b in self.w.obstacles if pb.getClosestPoints(self.robot, b, 1.5, physicsClientId=self.client)]
        worst = self.clearance()
        left, right = first
        try:
            for _ in range(int(max_s * CONTROL_HZ)):
                self.w.set_wheels(left, right)
                for _ in range(ticks):
                    pb.stepSimulation(physicsClientId=self.client)
                worst = min(worst, self.clearance())
                x, y, yaw = self._pose()
                lin, _ = pb.getBaseVelocity(self.robot, physicsClientId=self.client)
                cmd = follower.step(x, y, yaw, math.hypot(lin[0], lin[1]), dt)
                if cmd.done or done(cmd):
                    break
                left, right = cmd.left, cmd.right
        finally:
            self._near = None
        return worst

    def straight(self, v: float, d: float) -> tuple[float, int]:
        """Wheels at (v, v) until d [m] driven (at most 2 d / |v| + 1 s), then MAKE_ROOM_BRAKE_TICKS
        stopped, from the synced state: (least clearance, control ticks with the wheels on)."""
        from llmnav_local.sim.world import CONTROL_HZ, PHYSICS_HZ

        ticks = PHYSICS_HZ // CONTROL_HZ
        self._near = [b for b in self.w.obstacles if pb.getClosestPoints(self.robot, b, 1.5, physicsClientId=self.client)]
        x0, y0, _ = self._pose()
        worst, n_on = self.clearance(), 0
        try:
            self.w.set_wheels(v, v)
            while n_on < (2 * d / abs(v) + 1.0) * CONTROL_HZ:
                for _ in range(ticks):
                    pb.stepSimulation(physicsClientId=self.client)
                n_on += 1
                worst = min(worst, self.clearance())
                x, y, _ = self._pose()
                if math.hypot(x - x0, y - y0) >= d or worst < TURN_SAFE_M:
                    break
            self.w.set_wheels(0.0, 0.0)
            for _ in range(MAKE_ROOM_BRAKE_TICKS * ticks):
                pb.stepSimulation(physicsClientId=self.client)
            worst = min(worst, self.clearance())
        finally:
            self._near = None
        return worst, n_on

    def spin(self, angle: float, s: float, max_s: float) -> float:
        """In-place turn by `angle` [rad] at wheel speeds (-s, +s) (as RobustDrive.careful_turn
        makes it: until 0.3 rad short of it, then one stopped tick) from the synced state; the
        least clearance [m] on the way."""
        from llmnav_local.sim.world import CONTROL_HZ, PHYSICS_HZ

        ticks = PHYSICS_HZ // CONTROL_HZ
        sgn = 1.0 if angle > 0 else -1.0
        self._near = [b for b in self.w.obstacles if pb.getClosestPoints(self.robot, b, 1.5, physicsClientId=self.client)]
        worst = self.clearance()
        turned, prev = 0.0, self._pose()[2]
        try:
            for k in range(int(max_s * CONTROL_HZ) + 1):
                stop = abs(turned) >= abs(angle) - 0.3 or k == int(max_s * CONTROL_HZ)
                self.w.set_wheels(*((0.0, 0.0) if stop else (-sgn * s, sgn * s)))
                for _ in range(ticks):
                    pb.stepSimulation(physicsClientId=self.client)
                worst = min(worst, self.clearance())
                yaw = self._pose()[2]
                turned += wrap_angle(yaw - prev)
                prev = yaw
                if stop:
                    break
        finally:
            self._near = None
        return worst

    def close(self) -> None:
        import os

        self.w.close()
        try:
            os.unlink(self._file)
        except OSError:
            pass


class RobustDrive:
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
        new = [p for p in self.w.scan() if self.cg.in_bounds(self.cg.to_cell(p))
               and self.cg.dist[self.cg.to_cell(p)] > NEW_OBSTACLE_M]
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

    def _escape_move(self, min_gain: float = 0.02):
        """Wheel speeds (left, right) of the short straight or gently curved move that gains the
        most clearance, predicted with the measured turn ratio (control.MEASURED); None if none gains."""
        x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
        here = self._clearance(x, y)
        best, best_move = here + min_gain, None
        for v in (0.3, -0.3):
            for d in (0.0, 0.12, -0.12):
                left, right = v - d, v + d
                w = MEASURED["turn_ratio"] * (right - left) / HUSKY_TRACK_M
                px, py, pyaw, worst = x, y, yaw, math.inf
                for _ in range(15):  # 1.5 s at 0.1 s
                    px += v * math.cos(pyaw) * 0.1
                    py += v * math.sin(pyaw) * 0.1
                    pyaw += w * 0.1
                    worst = min(worst, self._clearance(px, py))
                end = self._clearance(px, py)
                if worst >= here - 0.03 and end > best:
                    best, best_move = end, (left, right)
        return best_move

    def _sweep_clearance(self, angle: float) -> tuple[int, float]:
        """Over an in-place turn by `angle` [rad] about the base origin (the measured drift of the
        turning centre is not modelled): how many footprint samples come within 0.05 m of an
        obstacle cell, and the least clearance [m]."""
        x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
        n = max(2, int(abs(angle) / 0.1) + 1)
        worst, hits = math.inf, 0
        for k in range(n + 1):
            a = yaw + angle * k / n
            c, s_ = math.cos(a), math.sin(a)
            for fx, fy in FOOTPRINT_PTS:
                d = self._clearance(x + c * fx - s_ * fy, y + s_ * fx + c * fy)
                hits += d < 0.05
                worst = min(worst, d)
        return hits, worst

    @staticmethod
    def _turn_done():
        """For MotionModel.follow: done TURN_CHECK_AFTER_S after the heading error fell below 0.3 rad."""
        state = {"after": None}

        def done(c):
            active = wrap_angle(c.e_theta - math.pi) if c.reverse else c.e_theta
            if state["after"] is None and abs(active) < 0.3:
                state["after"] = 0
            if state["after"] is not None:
                state["after"] += 1
                return state["after"] > TURN_CHECK_AFTER_S * 30
            return False

        return done

    def turn_is_safe(self, cmd) -> bool:
        """Would the follower's own turn (from this command until the heading error is below
        0.3 rad, then TURN_CHECK_AFTER_S more) keep TURN_SAFE_M of clearance? Tried on the motion
        model; one answer per tracked waypoint and path (a turn is not re-tried every tick)."""
        key = (self.path_no, self.follower.index, cmd.reverse)
        if key in self._turn_checked:
            return self._turn_checked[key]
        model = MotionModel.of(self.w)
        if model is None:
            return False  # no model: the drive's geometric checks decide
        import copy

        model.sync(self.w)
        worst = model.follow(copy.deepcopy(self.follower), (cmd.left, cmd.right), TURN_CHECK_S, self._turn_done())
        ok = worst >= TURN_SAFE_M
        self._turn_checked[key] = ok
        self.turn_checks.append(round(worst, 3))
        return ok

    def careful_turn(self, e_theta: float) -> bool:
        """Near furniture, turn in place the way whose swept footprint keeps the most clearance:
        face the waypoint (forward) or put the rear to it (reverse), turning left or right. With a
        motion model each way is tried there first (and none is taken that comes within
        TURN_SAFE_M of anything); without one, the footprint is swept about the base origin."""
        if self.careful_turns >= CAREFUL_TURNS_PER_DRIVE:
            return False
        s = self.params.turn_speed
        model = MotionModel.of(self.w)
        options = []
        for mode, e in (("forward", e_theta), ("reverse", wrap_angle(e_theta - math.pi))):
            for angle in (e, e - 2 * math.pi if e > 0 else e + 2 * math.pi):
                if model is not None:
                    model.sync(self.w)
                    worst = model.spin(angle, s, abs(angle) / MEASURED["turn_rate_rad_s"] + 2.0)
                    options.append(((-round(worst, 2), abs(angle)), angle, mode, worst))
                else:
                    hits, worst = self._sweep_clearance(angle)
                    options.append(((hits, -round(worst, 2), abs(angle)), angle, mode, worst))
        default = min(options, key=lambda o: abs(o[1]))  # what the follower would do (about)
        best = min(options, key=lambda o: o[0])
        if model is not None:
            if best[3] < TURN_SAFE_M:
                return False  # every way touches or nearly: make room first
        elif best is default or best[0][:2] >= default[0][:2]:
            return False  # the usual turn is as good as any
        self.careful_turns += 1
        angle = best[1]
        sgn = 1.0 if angle > 0 else -1.0
        t_end = self._t() + abs(angle) / MEASURED["turn_rate_rad_s"] + 2.0
        turned, prev = 0.0, self.pose.yaw
        while self._t() < t_end and abs(turned) < abs(angle) - 0.3:
            self._tick(-sgn * s, sgn * s)
            turned += wrap_angle(self.pose.yaw - prev)
            prev = self.pose.yaw
        self._tick(0.0, 0.0)
        self._event("careful_turn", "turn near furniture", mode=best[2], planned_deg=round(math.degrees(angle), 1),
                    turned_deg=round(math.degrees(turned), 1), swept_clearance_m=round(best[3], 3),
                    usual_clearance_m=round(default[3], 3), checked_on="model" if model else "footprint sweep")
        self.follower.pid.reset()
        return True

    def make_room(self) -> bool:
        """Before an in-place turn near furniture: drive (straight or gently curved) to where there is room to turn.

        With a motion model: the shortest straight move (MAKE_ROOM_STEPS, forward or back) after
        which the follower's own turn keeps TURN_SAFE_M of clearance, both tried on the model;
        the path is kept (the model tried the turn on it). Without one: the move that gains the
        most map clearance, then a replan."""
        if self.made_room >= MAKE_ROOM_PER_DRIVE:
            return False
        x, y = self.pose.x, self.pose.y
        here = self._clearance(x, y)
        if here >= TURN_CLEARANCE_M:
            return False
        model = MotionModel.of(self.w)
        if model is not None:
            return self._make_room_on_model(model, here)
        move = self._escape_move()
        if move is None:
            return False  # no short move gains clearance here
        self.made_room += 1
        moved, best = self._drive_for_clearance(move, MAKE_ROOM_M)
        self._event("make_room", "in-place turn with %.2f m clearance" % here,
                    direction="forward" if move[0] + move[1] > 0 else "back", moved_m=moved,
                    clearance_m=round(self._clearance(self.pose.x, self.pose.y), 3))
        self.replan("made room to turn")  # the old waypoints may now lie behind the robot
        return True

    def _make_room_on_model(self, model, here: float) -> bool:
        import copy

        for d in MAKE_ROOM_STEPS:
            for v in (MAKE_ROOM_SPEED, -MAKE_ROOM_SPEED):
                model.sync(self.w)
                worst, n_on = model.straight(v, d)
                if worst < TURN_SAFE_M:
                    continue
                f = copy.deepcopy(self.follower)
                f.pid.reset()
                mx, my, myaw = model._pose()
                c = f.step(mx, my, myaw, 0.0, 1.0 / 30)
                if c.done:
                    continue
                if model.follow(f, (c.left, c.right), TURN_CHECK_S, self._turn_done()) < TURN_SAFE_M:
                    continue
                self.made_room += 1
                start, c0 = (self.pose.x, self.pose.y), self.w.collisions
                for k in range(n_on + MAKE_ROOM_BRAKE_TICKS):  # the move the model made, tick for tick
                    self._tick(v, v) if k < n_on else self._tick(0.0, 0.0)
                self._event("make_room", "in-place turn with %.2f m clearance" % here,
                            direction="forward" if v > 0 else "back",
                            moved_m=round(math.dist(start, (self.pose.x, self.pose.y)), 3),
                            clearance_m=round(self._clearance(self.pose.x, self.pose.y), 3),
                            checked_on="model", new_contacts=self.w.collisions - c0)
                self.follower.pid.reset()
                return True
        return False

    def _drive_for_clearance(self, move, max_m: float):
        """Apply `move` until ROOM_TARGET_M clearance, max_m driven, clearance falling, or time out."""
        start, t_end = (self.pose.x, self.pose.y), self._t() + max_m / 0.3 + 1.0
        best = self._clearance(*start)
        touching0 = set(getattr(self.w, "_touching", ()))
        while self._t() < t_end and math.dist(start, (self.pose.x, self.pose.y)) < max_m:
            c = self._clearance(self.pose.x, self.pose.y)
            if c >= ROOM_TARGET_M or c < best - 0.03:
                break
            best = max(best, c)
            self._tick(*move)
            if set(getattr(self.w, "_touching", ())) - touching0:
                break
        self._tick(0.0, 0.0)
        return round(math.dist(start, (self.pose.x, self.pose.y)), 3), best

    def _clearance(self, x, y) -> float:
        c = self.cg.to_cell((x, y))
        return float(self.cg.dist[c]) if self.cg.in_bounds(c) else 0.0

    def escape(self, why: str) -> bool:
        """Leave a tight spot (the footprint closer than ESCAPE_BELOW_M to furniture) before any
        turn: the primitive sequence the motion model finds (MotionModel.plan_escape), made in
        the world, then a replan from where it ends. False when not needed or not possible."""
        from llmnav_local.sim.world import CONTROL_HZ

        if self.escapes >= ESCAPE_ATTEMPTS:
            return False
        model = MotionModel.of(self.w)
        if model is None:
            return False
        model.sync(self.w)
        c0 = model.clearance()
        # the first escape leaves a tight spot (ESCAPE_TO_M); a second one, where the follower
        # would still touch something from there, goes farther (ESCAPE_FAR_M)
        target = ESCAPE_TO_M if self.escapes == 0 else ESCAPE_FAR_M
        if c0 >= (ESCAPE_BELOW_M if self.escapes == 0 else ESCAPE_FAR_M):
            return False
        if self._follower_clears(model):
            return False  # tight, but the follower's own first ESCAPE_CHECK_S touch nothing: no detour
        model.sync(self.w)  # the check moved the model
        self.escapes += 1
        touching0 = set(getattr(self.w, "_touching", ()))
        seq, predicted, touches = model.plan_escape(self._clearance, target_m=target, touching=frozenset(touching0))
        if not seq:
            self._event("escape", why, ok=False, clearance_m=round(c0, 3), detail="no move gains clearance")
            return False
        c_prev = self.w.collisions
        n_on = int(round(PRIMITIVE_S * CONTROL_HZ))
        n_all = int(round((PRIMITIVE_S + PRIMITIVE_BRAKE_S) * CONTROL_HZ))
        done = []
        for name in seq:
            left, right = PRIMITIVES[name]
            for k in range(n_all):
                self._tick(left, right) if k < n_on else self._tick(0.0, 0.0)
            done.append(name)
            if self.w.collisions - c_prev > touches:
                break  # the world differs from the model: stop, the drive's checks take over
        model.sync(self.w)
        self._event("escape", why, ok=True, moves=done, clearance_m=[round(c0, 3), round(model.clearance(), 3)],
                    predicted_m=round(predicted, 3), predicted_contacts=touches, new_contacts=self.w.collisions - c_prev)
        self.follower.pid.reset()
        self.replan("left a tight spot")
        return True

    def _follower_clears(self, model) -> bool:
        """Do the follower's next ESCAPE_CHECK_S (from the synced state) keep TURN_SAFE_M clear?"""
        import copy

        f = copy.deepcopy(self.follower)
        cmd = f.step(self.pose.x, self.pose.y, self.pose.yaw, self.w.speed(), 1.0 / 30)
        if cmd.done:
            return True
        return model.follow(f, (cmd.left, cmd.right), ESCAPE_CHECK_S, lambda c: False) >= TURN_SAFE_M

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
                off = _polyline_distance((self.pose.x, self.pose.y), pts)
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
