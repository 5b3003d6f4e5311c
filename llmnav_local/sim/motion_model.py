"""The robot's motion model: a second PyBullet world built from the map, into which the robust
drive (sim.drives.robust) copies its exact state, to try short motions before it makes them: the start
escape's beam search over wheel primitives (`plan_escape`), the follower's own turn (`follow`),
in-place turns (`spin`) and straight moves (`straight`).
"""
from __future__ import annotations

import math

import os
import weakref

from llmnav_local.robotics.control import wrap_angle
from llmnav_local.sim.drive_settings import RobustSettings
from llmnav_local.sim.escape_search import EscapeSearch
from llmnav_local.sim.profile import PROFILE, in_section
from llmnav_local.sim.quiet import quiet_fds
from llmnav_local.sim.scratch import scratch_dir
from llmnav_local.sim.settings import CONTROL_HZ, TICKS_PER_CONTROL

with quiet_fds():
    import pybullet as pb

# PyBullet keeps every .bullet file it restored from (about 56 KB each on the bundled bedroom) until
# its client disconnects: after this many the model's world is built afresh at the next sync
# (a bench soak grew 0.35 MB a trial without it: 156 -> 525 MB over 1,000 trials)
RECYCLE_FILES = 256
NEAR_M = 1.5  # [m] a tried motion checks the obstacles this close to where it starts
CLEARANCE_CAP_M = 0.3  # [m] clearances are measured up to this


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

    def __init__(self, world, settings: RobustSettings | None = None):
        self.w = world  # the model's own world (World.twin of the real one)
        self.settings = settings or RobustSettings()
        self.client, self.robot = self.w.client, self.w.robot
        self._near = None  # obstacles a search checks (those near its start)
        self._cache: dict = {}
        self._dir = scratch_dir()
        self._syncs = 0
        self.files = 0  # .bullet files this world's client has read (and PyBullet keeps)
        self.recycled = 0  # times the model's world was built afresh (_recycle)

    @classmethod
    def of(cls, world, settings: RobustSettings | None = None) -> "MotionModel | None":
        """The model of `world` (built once per world, from `world.twin()`); None for a world
        that has no twin (a test's fake: then the drive falls back on its geometric checks)."""
        if not hasattr(world, "twin"):
            return None
        m = world.__dict__.get("_motion_model")
        if m is None:
            m = cls(world.twin(), settings)
            world.__dict__["_motion_model"] = m
            weakref.finalize(world, m.close)
        elif settings is not None:
            m.settings = settings  # the drive's (the escape search's answers are kept per settings)
        return m

    def sync(self, real) -> None:
        """Copy the world's state into the model. The whole dynamics state goes through a .bullet
        file (World.save_state / restore_state), contact and solver caches included, so the
        model replays the world exactly (a hand copy of pose, velocities and joints does not:
        near a contact the first steps then differ by millimetres, and so does the outcome). A
        world with bodies the map does not have (tests add obstacles) gets the hand copy.
        After RECYCLE_FILES files read, the model's world is built afresh first (_recycle)."""
        with PROFILE.section("model_sync"):
            self._sync(real)

    def _sync(self, real) -> None:
        if self.files >= RECYCLE_FILES:
            self._recycle()
        if real.body_count() == self.w.body_count():
            # a new name every time: PyBullet keeps what it read from a file name and would
            # restore the first state again
            self._syncs += 1
            path = os.path.join(self._dir, f"sync-{id(self)}-{self._syncs}.bullet")
            real.save_state(path)
            self.w.restore_state(path)
            self.files += 1
            os.unlink(path)
            return
        self.w.set_robot_state(real.robot_state())

    def clearance(self, limit: float = CLEARANCE_CAP_M) -> float:
        """Least distance [m] between the robot's collision shapes and any wall or furniture
        (negative: overlapping), capped at `limit`."""
        prev = PROFILE.switch("model_clearance")
        best = self.w.clearance(limit, self._near)
        PROFILE.switch(prev)
        return best

    def touching(self) -> frozenset:
        """The walls and furniture the robot touches now (as World counts contacts)."""
        prev = PROFILE.switch("model_clearance")
        if not self.w.can_touch():
            PROFILE.switch(prev)
            return frozenset()
        out = frozenset(pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                        if pt[2] in self.w.obstacles)
        PROFILE.switch(prev)
        return out

    def _near_obstacles(self) -> list[int]:
        """The obstacles within NEAR_M of the robot now (what a tried motion checks)."""
        prev = PROFILE.switch("model_clearance")
        out = [b for b in self.w.obstacles
               if pb.getClosestPoints(self.robot, b, NEAR_M, physicsClientId=self.client)]
        PROFILE.switch(prev)
        return out

    def _tick(self) -> None:
        """One control tick of physics (the wheels as last set)."""
        prev = PROFILE.switch("model_physics")
        for _ in range(TICKS_PER_CONTROL):
            pb.stepSimulation(physicsClientId=self.client)
        PROFILE.switch(prev)

    @in_section("model_other")
    def rollout(self, left: float, right: float, touching: frozenset = frozenset(), on_s: float | None = None,
                brake_s: float | None = None) -> tuple[float, float, int, frozenset]:
        """Apply (left, right) for on_s, then stop for brake_s (None: the primitive's times).
        Returns the least and the final clearance on the way, the new touches (counted as World
        counts them, from `touching`, what was touched before) and what is touched at the end."""
        s = self.settings
        on_s = s.primitive_s if on_s is None else on_s
        brake_s = s.primitive_brake_s if brake_s is None else brake_s
        worst, new = math.inf, 0
        n_on = int(round(on_s * CONTROL_HZ))
        for k in range(int(round((on_s + brake_s) * CONTROL_HZ))):
            if k == 0 or k == n_on:
                self.w.set_wheels(*((left, right) if k == 0 else (0.0, 0.0)))
            self._tick()
            now = self.touching()
            new += len(now - touching)
            touching = now
            worst = min(worst, self.clearance())
        return worst, self.clearance(), new, touching

    def pose(self) -> tuple[float, float, float]:
        """The model robot's (x, y, yaw) (raw base frame)."""
        (x, y, _), orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        return x, y, pb.getEulerFromQuaternion(orn)[2]

    def _state_key(self):
        c = self.client
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        vel = pb.getBaseVelocity(self.robot, physicsClientId=c)
        return tuple(round(v, 9) for v in (*pos, *orn, *vel[0], *vel[1]))

    @in_section("model_other")
    def plan_escape(self, openness=None, target_m: float | None = None, depth: int | None = None,
                    beam: int | None = None, touching: frozenset = frozenset()) -> tuple[list[str], float, int]:
        """Beam search over PRIMITIVES from the synced state for a sequence that ends with at
        least target_m clearance (None: settings.escape_to_m). First without touching anything
        and without coming closer to anything than the start did (nor closer than 2 cm, where the
        start had that much); when no such sequence exists (a start boxed in tighter than the
        robot can turn), with as few touches as it takes (up to settings.escape_max_touches,
        counted as World counts collisions). States rank by clearance plus half of
        `openness(x, y)` (the map's free distance around the centre, capped at 1 m): the search
        leaves along the direction of most clearance. Returns (names, final clearance,
        touches): the best sequence found when none reaches target_m, [] when no primitive helps.

        The search is deterministic in the synced state, so its answer is kept per state (the
        bench starts many trials from one pose: a trapped start is searched once per process)."""
        s = self.settings
        target_m = s.escape_to_m if target_m is None else target_m
        depth = s.escape_depth if depth is None else depth
        beam = s.escape_beam if beam is None else beam
        self._near = None
        c0 = self.clearance()
        key = (self._state_key(), target_m, depth, beam, touching, s)
        if key in self._cache:
            return self._cache[key]
        self._near = self._near_obstacles()
        search = EscapeSearch(self, openness, target_m, touching, c0)
        try:
            result = search.run(depth, beam)
        finally:
            search.close()
            self._near = None
        self._cache[key] = result
        return result

    @in_section("model_other")
    def follow(self, follower, first, max_s: float, done) -> float:
        """Run `follower` (a copy: its PID state changes) in the model from the synced state,
        starting with the wheel speeds `first`, until `done(command)` or max_s; the least
        clearance [m] on the way."""
        dt = 1.0 / CONTROL_HZ
        self._near = self._near_obstacles()
        worst = self.clearance()
        left, right = first
        try:
            for _ in range(int(max_s * CONTROL_HZ)):
                self.w.set_wheels(left, right)
                self._tick()
                worst = min(worst, self.clearance())
                x, y, yaw = self.pose()
                lin, _ = pb.getBaseVelocity(self.robot, physicsClientId=self.client)
                cmd = follower.step(x, y, yaw, math.hypot(lin[0], lin[1]), dt)
                if cmd.done or done(cmd):
                    break
                left, right = cmd.left, cmd.right
        finally:
            self._near = None
        return worst

    @in_section("model_other")
    def straight(self, v: float, d: float) -> tuple[float, int]:
        """Wheels at (v, v) until d [m] driven (at most 2 d / |v| + 1 s), then
        settings.make_room_brake_ticks stopped, from the synced state: (least clearance,
        control ticks with the wheels on)."""
        s = self.settings
        self._near = self._near_obstacles()
        x0, y0, _ = self.pose()
        worst, n_on = self.clearance(), 0
        try:
            self.w.set_wheels(v, v)
            while n_on < (2 * d / abs(v) + 1.0) * CONTROL_HZ:
                self._tick()
                n_on += 1
                worst = min(worst, self.clearance())
                x, y, _ = self.pose()
                if math.hypot(x - x0, y - y0) >= d or worst < s.turn_safe_m:
                    break
            self.w.set_wheels(0.0, 0.0)
            for _ in range(s.make_room_brake_ticks):
                self._tick()
            worst = min(worst, self.clearance())
        finally:
            self._near = None
        return worst, n_on

    @in_section("model_other")
    def spin(self, angle: float, s: float, max_s: float) -> float:
        """In-place turn by `angle` [rad] at wheel speeds (-s, +s) (as the careful turn makes it:
        until settings.spin_stop_short_rad short of it, then one stopped tick) from the synced
        state; the least clearance [m] on the way."""
        short = self.settings.spin_stop_short_rad
        sgn = 1.0 if angle > 0 else -1.0
        self._near = self._near_obstacles()
        worst = self.clearance()
        turned, prev = 0.0, self.pose()[2]
        try:
            for k in range(int(max_s * CONTROL_HZ) + 1):
                stop = abs(turned) >= abs(angle) - short or k == int(max_s * CONTROL_HZ)
                self.w.set_wheels(*((0.0, 0.0) if stop else (-sgn * s, sgn * s)))
                self._tick()
                worst = min(worst, self.clearance())
                yaw = self.pose()[2]
                turned += wrap_angle(yaw - prev)
                prev = yaw
                if stop:
                    break
        finally:
            self._near = None
        return worst

    def _recycle(self) -> None:
        """A fresh world for the model (what PyBullet kept of the files it read goes with the old
        client). Every use starts with a full sync, so no answer depends on it; the search cache stays."""
        old = self.w
        self.w = old.twin()  # the same scene and robot, the paper drive (as MotionModel.of built it)
        old.close()
        self.client, self.robot = self.w.client, self.w.robot
        self._near, self.files = None, 0
        self.recycled += 1

    def close(self) -> None:
        self.w.close()
