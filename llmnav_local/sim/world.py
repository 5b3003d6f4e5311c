"""PyBullet adapter: the scene as rigid bodies, a Husky (body id 1) driven by wheel velocities.

The robotics code (grid, A*, shortening, PID) never imports this module; `World.drive` is the
only place where the controller meets the physics.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace

from llmnav_local.errors import UserError
from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():  # pybullet prints its build time on import, straight to fd 1
    import pybullet as pb
    import pybullet_data

from llmnav_local.robotics.control import HUSKY_WHEEL_RADIUS_M, ControllerParams, PathFollower, wrap_angle
from llmnav_local.robotics.planners import DEFAULT_PLANNER, check_planner
from llmnav_local.robotics.scene import Scene
from llmnav_local.robotics.state import DriveResult, Pose

CONTROL_HZ = 30  # controller rate


@dataclass(frozen=True)
class SimSettings:
    """How the physics is stepped; one setting per process (`LLMNAV_SIM`, read at import).

    * `faithful`: the simulator as it was through issue #12 (240 Hz, PyBullet's 50 solver
      iterations, plane.urdf's 200 m x 200 m x 10 m ground box). Kept to check the fast setting.
    * `fast` (default, issue #13): 30 Hz physics (one step per control tick), PyBullet's 50
      solver iterations, the ground an infinite static plane with plane.urdf's friction. What
      each change gave (scripts/bench_sim.py, the same kitchen trials, CPU time in stepSimulation,
      ratios within one run on a shared 2-core machine): the plane ground 1.5x (its contacts
      with the wheel hulls are cheaper than the box's polyhedral clipping; trajectories within
      0.014 m); 30 Hz about 8x fewer steps at a cost per step about as high (more contact work
      per step), 7-9x in all. Fewer iterations at 30 Hz are cheaper (30: 11x, 10: 16x) but let
      the robot slide past furniture it pushes against, where 240 Hz and 50 iterations leave it
      stuck (tests/sim/test_sim_equivalence.py's kitchen drives to the sink and the dishwasher);
      the step size is what changes the Husky's in-place turn (yaw rate 0.88 instead of
      0.84 rad/s, control.MEASURED).
      A step is mostly the articulated-body solver's contact rows (`perf`:
      btMultiBody::calcAccelerationDeltasMultiDof, cone friction), not collision detection;
      static furniture never pairs with static furniture in Bullet's broadphase (measured:
      10 boxes add 6 us a step with no robot), so there is nothing to filter there.
      `lumped=1` (sim.husky: the six fixed links lumped into the base, same mass properties,
      the same turn and drift to 0.002) gives another 1.3x (10x in all at 50 iterations); it is
      off by default because it renumbers the wheel joints and PyBullet then reports the base's
      centre of mass, not its frame: World converts, but sim.kinematics (link 0's box) and the
      robust drive's motion model (raw base poses) read PyBullet directly.

    `LLMNAV_SIM` is a mode name, optionally followed by overrides, e.g.
    `fast`, `faithful`, `fast,hz=60,iters=20`, `faithful,ground=plane`.
    """

    name: str
    physics_hz: int  # physics steps per simulated second (a multiple of CONTROL_HZ)
    solver_iterations: int  # PyBullet numSolverIterations
    ground: str  # "box": plane.urdf (a box); "plane": an infinite static plane (cheaper contacts)
    implicit_cylinders: bool = False  # wheels as Bullet cylinders instead of their convex hulls
    lumped: bool = False  # the Husky with its fixed links lumped into the base (sim.husky)

    def spec(self) -> str:
        return (f"{self.name},hz={self.physics_hz},iters={self.solver_iterations},ground={self.ground},"
                f"implicit={int(self.implicit_cylinders)},lumped={int(self.lumped)}")


FAITHFUL = SimSettings("faithful", 240, 50, "box")
FAST = SimSettings("fast", 30, 50, "plane")
SIM_MODES = {"faithful": FAITHFUL, "fast": FAST}


def parse_sim(text: str | None) -> SimSettings:
    """`LLMNAV_SIM`'s value -> SimSettings (None or empty: FAST)."""
    parts = [p.strip() for p in (text or "fast").split(",") if p.strip()]
    if not parts or parts[0] not in SIM_MODES:
        raise UserError(f"LLMNAV_SIM={text!r}: start with a mode, one of {', '.join(SIM_MODES)}")
    sim = SIM_MODES[parts[0]]
    keys = {"hz": ("physics_hz", int), "iters": ("solver_iterations", int), "ground": ("ground", str),
            "implicit": ("implicit_cylinders", lambda v: bool(int(v))), "lumped": ("lumped", lambda v: bool(int(v)))}
    for part in parts[1:]:
        k, _, v = part.partition("=")
        if k not in keys:
            raise UserError(f"LLMNAV_SIM={text!r}: unknown key {k!r}; known: {', '.join(keys)}")
        field_name, conv = keys[k]
        try:
            sim = replace(sim, **{field_name: conv(v)})
        except ValueError:
            raise UserError(f"LLMNAV_SIM={text!r}: bad value for {k}") from None
        sim = replace(sim, name=sim.name if sim.name.endswith("*") else sim.name + "*")
    if sim.physics_hz < CONTROL_HZ or sim.physics_hz % CONTROL_HZ or sim.solver_iterations < 1 \
            or sim.ground not in ("box", "plane"):
        raise UserError(f"LLMNAV_SIM={text!r}: hz must be a multiple of {CONTROL_HZ}, iters >= 1, "
                        "ground box or plane")
    return sim


SIM = parse_sim(os.environ.get("LLMNAV_SIM"))
PHYSICS_HZ = SIM.physics_hz  # fixed physics step [1/s]
WHEEL_FORCE_N = 60.0  # max motor torque per wheel [N m]
_WHEEL_FORCES = [WHEEL_FORCE_N] * 4
# front_left, front_right, rear_left, rear_right: joints 2-5 in husky.urdf, 0-3 in the lumped one
WHEEL_JOINTS = (0, 1, 2, 3) if SIM.lumped else (2, 3, 4, 5)
LEFT_WHEELS, RIGHT_WHEELS = WHEEL_JOINTS[0::2], WHEEL_JOINTS[1::2]
CHASSIS_LINK = -1 if SIM.lumped else 0  # the link holding the chassis collision box
SCAN_RAYS = 48  # simulated 2-D range finder of the robust drive
SCAN_RANGE_M = 3.0
SCAN_HEIGHT_M = 0.15
SCAN_FROM_M = 0.7  # rays start outside the robot's footprint (0.58 m, robotics.footprint.RADIUS_M)


class World:
    """A PyBullet world holding one scene and one Husky."""

    def __init__(self, scene: Scene, gui: bool = False, start=None, planner: str = DEFAULT_PLANNER):
        self.scene = scene
        # which drive `drive` runs: "paper" (follow the waypoints) or "robust" (sim.robust)
        self.planner = check_planner(planner)
        self._cost_pristine = None  # robust: the map's cost grid; _cost holds this trial's copy
        self._cost = None
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self.gui = gui
        c = self.client
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        self.sim = SIM
        pb.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=SIM.solver_iterations, physicsClientId=c)
        sx, sy, syaw = start if start is not None else scene.robot_start[:2] + (math.radians(scene.robot_start[2]),)
        with quiet_fds():  # the Husky URDF has links without inertia: harmless C-level warnings
            self.plane = self._ground()
            flags = pb.URDF_USE_IMPLICIT_CYLINDER if SIM.implicit_cylinders else 0
            urdf = "husky/husky.urdf"
            if SIM.lumped:
                from llmnav_local.sim.husky import lumped_urdf

                urdf, flags = lumped_urdf(), flags | pb.URDF_USE_INERTIA_FROM_FILE
            self.robot = pb.loadURDF(urdf, [sx, sy, 0.15],
                                     pb.getQuaternionFromEuler([0, 0, syaw]), flags=flags, physicsClientId=c)
        assert self.plane == 0 and self.robot == 1, "the paper's robot id 1 needs a fresh client"
        self._com = self._com_inv = None  # the base's inertial frame in its link frame (lumped: not identity)
        if SIM.lumped:
            d = pb.getDynamicsInfo(self.robot, -1, physicsClientId=c)
            self._com = (d[3], d[4])
            self._com_inv = pb.invertTransform(d[3], d[4])
        for j in WHEEL_JOINTS:
            pb.changeDynamics(self.robot, j, lateralFriction=1.0, physicsClientId=c)
        self.obstacles: dict[int, str] = {}
        self._build_scene()
        self.collisions = 0
        self._touching: set[int] = set()
        self.sim_time = 0.0
        self.wheels = (0.0, 0.0)  # the last wheel command [m/s] (left, right)
        # called after every step as on_step(world, bodies newly touched), e.g. by a bag recorder
        self.on_step = None
        for _ in range(PHYSICS_HZ // 4):  # let the robot settle on its wheels
            pb.stepSimulation(physicsClientId=c)
        # a snapshot to restore before every trial: same start, same physics, same result
        self._initial_state = pb.saveState(physicsClientId=c)

    # --- scene bodies -----------------------------------------------------------------
    def _ground(self) -> int:
        c = self.client
        if SIM.ground == "box":
            return pb.loadURDF("plane.urdf", physicsClientId=c)
        # the same surface as plane.urdf (top face at z = 0, lateral friction 1), as an infinite
        # static plane: Bullet's convex-plane contact instead of box-convex polyhedral clipping
        col = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName="plane100.obj", physicsClientId=c) if self.gui else -1
        body = pb.createMultiBody(0, col, vis, physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=c)
        return body

    def _box(self, centre, half, yaw_deg, colour, name):
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=[*colour, 1], physicsClientId=c)
        body = pb.createMultiBody(0, col, vis, [centre[0], centre[1], half[2]],
                                  pb.getQuaternionFromEuler([0, 0, math.radians(yaw_deg)]), physicsClientId=c)
        self.obstacles[body] = name

    def _build_scene(self):
        s, c = self.scene, self.client
        t, h = s.wall_thickness, s.wall_height
        w2, d2 = s.width / 2, s.depth / 2
        grey = (0.85, 0.83, 0.8)
        self._box((0, d2 + t / 2), (w2 + t, t / 2, h / 2), 0, grey, "wall")
        self._box((0, -d2 - t / 2), (w2 + t, t / 2, h / 2), 0, grey, "wall")
        self._box((w2 + t / 2, 0), (t / 2, d2 + t, h / 2), 0, grey, "wall")
        self._box((-w2 - t / 2, 0), (t / 2, d2 + t, h / 2), 0, grey, "wall")
        for o in s.objects:
            if o.shape == "cylinder":
                r, hz = o.size[0] / 2, o.size[2]
                col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=hz, physicsClientId=c)
                vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=hz,
                                           rgbaColor=[*o.colour, 1], physicsClientId=c)
                body = pb.createMultiBody(0, col, vis, [o.centre[0], o.centre[1], hz / 2], physicsClientId=c)
                self.obstacles[body] = o.name
            else:
                self._box(o.centre, (o.size[0] / 2, o.size[1] / 2, o.size[2] / 2), o.yaw_deg, o.colour, o.name)

    # --- state ------------------------------------------------------------------------
    def get_husky_position(self) -> Pose:
        """Pose of the base frame (base_footprint: on the ground, between the wheels)."""
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        if self._com_inv is not None:  # PyBullet reports the base's centre-of-mass frame
            pos, orn = pb.multiplyTransforms(pos, orn, *self._com_inv)
        yaw = pb.getEulerFromQuaternion(orn)[2]
        return Pose(pos[0], pos[1], yaw, tuple(orn))

    def speed(self) -> float:
        lin, ang = pb.getBaseVelocity(self.robot, physicsClientId=self.client)
        if self._com_inv is not None:  # velocity of the base frame origin: v_com + w x (origin - com)
            pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
            o = pb.multiplyTransforms(pos, orn, *self._com_inv)[0]
            r = (o[0] - pos[0], o[1] - pos[1], o[2] - pos[2])
            lin = (lin[0] + ang[1] * r[2] - ang[2] * r[1], lin[1] + ang[2] * r[0] - ang[0] * r[2])
        return math.hypot(lin[0], lin[1])

    def set_wheels(self, left: float, right: float) -> None:
        """Wheel surface speeds [m/s] -> joint velocity targets [rad/s] (one call for the four motors)."""
        self.wheels = (left, right)
        l, r = left / HUSKY_WHEEL_RADIUS_M, right / HUSKY_WHEEL_RADIUS_M
        pb.setJointMotorControlArray(self.robot, WHEEL_JOINTS, pb.VELOCITY_CONTROL, targetVelocities=[l, r, l, r],
                                     forces=_WHEEL_FORCES, physicsClientId=self.client)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)
            self.sim_time += 1.0 / PHYSICS_HZ
        new = self._count_contacts()
        if self.on_step is not None:
            self.on_step(self, new)
        if self.gui:
            time.sleep(n / PHYSICS_HZ)

    def _count_contacts(self) -> set[int]:
        touching = {pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                    if pt[2] in self.obstacles}
        new = touching - self._touching
        self.collisions += len(new)  # count each new touch once
        self._touching = touching
        return new

    def prime_contacts(self) -> set[int]:
        """Take the obstacles touched now as already touched (not counted again); returns them.

        The robust drive calls this at its start: a start pose against furniture is not a new
        contact of that drive. The paper drive never does (reset_pose forgets every touch, so such
        a start counts one collision, as it always did).
        """
        self._touching = {pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                          if pt[2] in self.obstacles}
        return set(self._touching)

    def reset_pose(self, x: float, y: float, yaw: float) -> None:
        """Put the robot at rest at (x, y, yaw), deterministically.

        Restores the initial snapshot first (joint states, contact caches, solver warm start) so
        a trial's outcome does not depend on the trials before it: a resumed benchmark must give
        the same numbers as an uninterrupted one.
        """
        c = self.client
        pb.restoreState(stateId=self._initial_state, physicsClientId=c)
        pos, orn = [x, y, 0.15], pb.getQuaternionFromEuler([0, 0, yaw])
        if self._com_inv is not None:  # place the base frame there, PyBullet takes its centre of mass
            pos, orn = pb.multiplyTransforms(pos, orn, *self._com)
        pb.resetBasePositionAndOrientation(self.robot, pos, orn, physicsClientId=c)
        pb.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for j in WHEEL_JOINTS:
            pb.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=c)
        self.set_wheels(0, 0)
        for _ in range(PHYSICS_HZ // 4):
            pb.stepSimulation(physicsClientId=c)
        self._touching = set()
        self._cost = None  # obstacles sensed in an earlier trial are forgotten

    # --- the robust drive's map and sensor ---------------------------------------------
    def cost_grid(self):
        """This trial's cost grid (the map's, plus what the range scan marked since reset_pose)."""
        if self._cost is None:
            import copy

            from llmnav_local.robotics.grid import build_occupancy
            from llmnav_local.robotics.planners import cost_grid_of

            if self._cost_pristine is None:
                self._cost_pristine = cost_grid_of(build_occupancy(self.scene))
            self._cost = copy.deepcopy(self._cost_pristine)
        return self._cost

    def use_cost_grid(self, cg) -> None:
        """Plan the robust drive on `cg` (a Navigator's, built once per scene) from now on."""
        import copy

        self._cost_pristine = cg
        self._cost = copy.deepcopy(cg)

    def scan(self) -> list[tuple[float, float]]:
        """A 2-D range scan: world (x, y) [m] of every ray hit on a wall or furniture."""
        p = self.get_husky_position()
        starts, ends = [], []
        for k in range(SCAN_RAYS):
            a = p.yaw + 2 * math.pi * k / SCAN_RAYS
            c, s = math.cos(a), math.sin(a)
            starts.append([p.x + SCAN_FROM_M * c, p.y + SCAN_FROM_M * s, SCAN_HEIGHT_M])
            ends.append([p.x + SCAN_RANGE_M * c, p.y + SCAN_RANGE_M * s, SCAN_HEIGHT_M])
        hits = pb.rayTestBatch(starts, ends, physicsClientId=self.client)
        return [(h[3][0], h[3][1]) for h in hits if h[0] in self.obstacles]

    def add_box(self, centre, size, name: str = "box") -> int:
        """An obstacle the map does not know (tests: a path blocked after planning)."""
        before = set(self.obstacles)
        self._box(centre, (size[0] / 2, size[1] / 2, size[2] / 2), 0.0, (0.6, 0.2, 0.2), name)
        self._initial_state = pb.saveState(physicsClientId=self.client)
        return (set(self.obstacles) - before).pop()

    # --- driving ----------------------------------------------------------------------
    def drive(self, waypoints, params: ControllerParams | None = None, timeout_s: float | None = None,
              stuck_window_s: float = 4.0, stuck_min_m: float = 0.05, stuck_min_turn_rad: float = 0.2,
              goal=None) -> DriveResult:
        """Follow waypoints [m] until arrival, time-out or stuck.

        `self.planner == "paper"`: the paper's controller on the waypoints, nothing else (this
        method's body below, unchanged). `"robust"`: sim.robust.RobustDrive (progress checks,
        replanning, bounded recoveries) toward `goal`; `params` None means robust_params().
        """
        if self.planner == "robust":
            from llmnav_local.sim.robust import RobustDrive

            return RobustDrive(self, self.cost_grid(), list(waypoints), goal or waypoints[-1], params,
                               timeout_s).run()
        params = params or ControllerParams()
        follower = PathFollower(list(waypoints), params)
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        if timeout_s is None:
            timeout_s = 15.0 + 3.0 * length / params.max_speed
        goal = goal or waypoints[-1]
        ticks = PHYSICS_HZ // CONTROL_HZ
        dt = 1.0 / CONTROL_HZ
        t0_wall, t0_sim, c0 = time.perf_counter(), self.sim_time, self.collisions
        pose = self.get_husky_position()
        traj = [(pose.x, pose.y)]
        dist = 0.0
        max_wheel = 0.0
        min_goal = math.dist((pose.x, pose.y), goal)
        history: list[tuple[float, float, float, float]] = [(0.0, pose.x, pose.y, pose.yaw)]
        reason = "timeout"
        while self.sim_time - t0_sim < timeout_s:
            cmd = follower.step(pose.x, pose.y, pose.yaw, self.speed(), dt)
            if cmd.done:
                reason = "arrived"
                break
            max_wheel = max(max_wheel, abs(cmd.left), abs(cmd.right))
            self.set_wheels(cmd.left, cmd.right)
            self.step(ticks)
            pose = self.get_husky_position()
            dist += math.dist(traj[-1], (pose.x, pose.y))
            traj.append((pose.x, pose.y))
            min_goal = min(min_goal, math.dist((pose.x, pose.y), goal))
            t = self.sim_time - t0_sim
            history.append((t, pose.x, pose.y, pose.yaw))
            if history[0][0] < t - stuck_window_s:
                # no progress over the window: neither moved nor turned (turning in place is progress)
                old = history.pop(0)
                if (math.dist(old[1:3], (pose.x, pose.y)) < stuck_min_m
                        and abs(wrap_angle(pose.yaw - old[3])) < stuck_min_turn_rad):
                    reason = "stuck"
                    break
        self.set_wheels(0, 0)
        self.step(PHYSICS_HZ // 10)  # brake
        pose = self.get_husky_position()
        dist += math.dist(traj[-1], (pose.x, pose.y))
        traj.append((pose.x, pose.y))
        return DriveResult(reason == "arrived", reason, pose, dist, self.sim_time - t0_sim,
                           time.perf_counter() - t0_wall, self.collisions - c0, traj, max_wheel,
                           min(min_goal, math.dist((pose.x, pose.y), goal)))

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
