"""The robot's motion model: a second PyBullet world built from the map, into which the robust
drive (sim.robust) copies its exact state, to try short motions before it makes them: the start
escape's beam search over wheel primitives (`plan_escape`), the follower's own turn (`follow`),
in-place turns (`spin`) and straight moves (`straight`).
"""
from __future__ import annotations

import math

from llmnav_local.robotics.control import wrap_angle
from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as pb

# PyBullet keeps every .bullet file it restored from (about 56 KB each on the bundled bedroom) until
# its client disconnects: after this many the model's client is built afresh at the next sync
# (a bench soak grew 0.35 MB a trial without it: 156 -> 525 MB over 1,000 trials)
RECYCLE_FILES = 256
MAKE_ROOM_BRAKE_TICKS = 4  # control ticks stopped after a straight move
TURN_SAFE_M = 0.03  # [m] a tried motion that keeps this clearance is safe to make
# the start escape's search (plan_escape; sim.robust decides when a start needs one)
ESCAPE_TO_M = 0.12  # [m] the clearance it searches for
ESCAPE_DEPTH = 10  # primitives per escape at most
ESCAPE_BEAM = 4  # states kept per depth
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


SCRATCH_PREFIX = "llmnav-local-scratch-"


def scratch_dir() -> str:
    """This process's folder for the model's .bullet state files, `<tmp>/llmnav-local-scratch-<pid>`
    (files in it are removed as soon as they are read, the folder when the process exits).

    A process killed by a signal leaves its folder behind, so making the folder also removes
    those of processes that no longer run (the bench's workers are stopped that way)."""
    import atexit
    import multiprocessing.util
    import os
    import shutil
    import tempfile

    global _SCRATCH
    if _SCRATCH is not None and _SCRATCH[0] == os.getpid() and os.path.isdir(_SCRATCH[1]):
        return _SCRATCH[1]
    tmp = tempfile.gettempdir()
    for name in os.listdir(tmp):
        if name.startswith(SCRATCH_PREFIX) and name[len(SCRATCH_PREFIX):].isdigit():
            pid = int(name[len(SCRATCH_PREFIX):])
            if pid != os.getpid() and not _alive(pid):
                shutil.rmtree(os.path.join(tmp, name), ignore_errors=True)
    path = os.path.join(tmp, f"{SCRATCH_PREFIX}{os.getpid()}")
    os.makedirs(path, mode=0o700, exist_ok=True)
    if os.stat(path).st_uid != os.getuid():  # another user's (the same pid on a shared /tmp)
        path = tempfile.mkdtemp(prefix=SCRATCH_PREFIX)
    _SCRATCH = (os.getpid(), path)
    atexit.register(shutil.rmtree, path, True)
    # a multiprocessing worker ends with os._exit, which skips atexit: its own finalizers run
    multiprocessing.util.Finalize(None, shutil.rmtree, args=(path, True), exitpriority=0)
    return path


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # someone else's process: alive
        return True
    return True


_SCRATCH: tuple[int, str] | None = None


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
        self._dir = scratch_dir()
        self._syncs = 0
        self._files = 0  # .bullet files this client has read (and PyBullet keeps)
        self.recycled = 0

    @classmethod
    def of(cls, world) -> "MotionModel | None":
        """The model of `world` (built once per world); None for a world without a map or physics
        (then the drive falls back on its geometric checks)."""
        if not hasattr(world, "client") or not hasattr(world, "scene"):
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

        if self._files >= RECYCLE_FILES:
            self._recycle()
        c, rc = self.client, real.client
        if pb.getNumBodies(physicsClientId=rc) == pb.getNumBodies(physicsClientId=c):
            # a new name every time: PyBullet keeps what it read from a file name and would
            # restore the first state again
            import os

            self._syncs += 1
            path = os.path.join(self._dir, f"sync-{id(self)}-{self._syncs}.bullet")
            pb.saveBullet(path, physicsClientId=rc)
            pb.restoreState(fileName=path, physicsClientId=c)
            self._files += 1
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

        folder = tempfile.mkdtemp(prefix="escape-", dir=scratch_dir())
        states = []

        def save() -> str:
            path = os.path.join(folder, f"{len(states)}.bullet")
            pb.saveBullet(path, physicsClientId=c)
            states.append(path)
            self._files += 1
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

    def _recycle(self) -> None:
        """A fresh client for the model (what PyBullet kept of the files it read goes with the old
        one). Every use starts with a full sync, so no answer depends on it; the search cache stays."""
        from llmnav_local.sim.world import World

        scene = self.w.scene
        self.w.close()
        self.w = World(scene, planner="paper")
        self.client, self.robot = self.w.client, self.w.robot
        self._near, self._files = None, 0
        self.recycled += 1

    def close(self) -> None:
        self.w.close()
