"""PyBullet adapter: the scene as rigid bodies, a Husky (body id 1) driven by wheel velocities,
its contacts, a 2-D range scan, and its whole state saved and restored (for the motion model).

The robotics code (grid, A*, shortening, PID) never imports this module. The drives
(sim.drives: "paper", "robust", chosen by name) make the controller meet the physics through
the methods here (sim.drives.registry.DriveWorld); `World.drive` runs this world's drive. The
settings (mode, rates, solver iterations) are sim.settings'.
"""
from __future__ import annotations

import math
import time

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():  # pybullet prints its build time on import, straight to fd 1
    import pybullet as pb
    import pybullet_data

from llmnav_local.robotics.control import HUSKY_WHEEL_RADIUS_M, ControllerParams
from llmnav_local.robotics.planners import DEFAULT_PLANNER
from llmnav_local.robotics.scene import Scene
from llmnav_local.robotics.state import DriveResult, Pose
from llmnav_local.sim.drive_settings import DriveSettings
from llmnav_local.sim.drives import make_drive
from llmnav_local.sim.gui import Trail, decorate
from llmnav_local.sim.husky import lumped_urdf
from llmnav_local.sim.profile import PROFILE
from llmnav_local.sim.reach import ReachMap, robot_radius
from llmnav_local.sim.settings import BRAKE_STEPS, PHYSICS_HZ, SETTLE_STEPS, SIM, WHEEL_FORCE_N, WHEEL_JOINTS

_WHEEL_FORCES = [WHEEL_FORCE_N] * 4
SCAN_RAYS = 48  # simulated 2-D range finder of the robust drive
SCAN_RANGE_M = 3.0
SCAN_HEIGHT_M = 0.15
SCAN_FROM_M = 0.7  # rays start outside the robot's footprint (0.58 m, robotics.footprint.RADIUS_M)


class World:
    """A PyBullet world holding one scene and one Husky."""

    def __init__(self, scene: Scene, gui: bool = False, start=None, planner: str = DEFAULT_PLANNER,
                 settings: DriveSettings | None = None):
        self.scene = scene
        # the profile's sections (sim.profile) for this world's steps and its pose, wheel and
        # contact calls; the motion model's twin has its own
        self.physics_label, self.io_label = "physics", "world_io"
        # the drive `drive` runs, by its registered name (sim.drives: "paper", "robust", ...);
        # with `settings` (sim.drive_settings.DriveSettings; None: the defaults)
        self.driver = make_drive(planner, settings)
        self.planner = self.driver.name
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
        self._trail = None
        if gui:
            decorate(c, scene)
            self._trail = Trail(c)
        self.collisions = 0
        self._touching: set[int] = set()
        self.sim_time = 0.0
        self.wheels = (0.0, 0.0)  # the last wheel command [m/s] (left, right)
        # called after every step as on_step(world, bodies newly touched), e.g. by a bag recorder
        self.on_step = None
        for _ in range(SETTLE_STEPS):  # let the robot settle on its wheels
            pb.stepSimulation(physicsClientId=c)
        # how far the robot's shapes reach from its base position (sim.reach: which obstacles
        # a contact or clearance query can find, from where the base is)
        self.robot_radius = robot_radius(c, self.robot)
        self._reach_maps: dict = {}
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
        for o in s.obstacles:  # the furniture, then a home's interior walls
            if o.shape == "cylinder":
                r, hz = o.size[0] / 2, o.size[2]
                col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=hz, physicsClientId=c)
                vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=hz,
                                           rgbaColor=[*o.colour, 1], physicsClientId=c)
                body = pb.createMultiBody(0, col, vis, [o.centre[0], o.centre[1], hz / 2], physicsClientId=c)
                self.obstacles[body] = s.label(o)
            else:
                self._box(o.centre, (o.size[0] / 2, o.size[1] / 2, o.size[2] / 2), o.yaw_deg, o.colour, s.label(o))

    # --- state ------------------------------------------------------------------------
    def get_husky_position(self) -> Pose:
        """Pose of the base frame (base_footprint: on the ground, between the wheels)."""
        prev = PROFILE.switch(self.io_label)
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        if self._com_inv is not None:  # PyBullet reports the base's centre-of-mass frame
            pos, orn = pb.multiplyTransforms(pos, orn, *self._com_inv)
        yaw = pb.getEulerFromQuaternion(orn)[2]
        PROFILE.switch(prev)
        return Pose(pos[0], pos[1], yaw, tuple(orn))

    def speed(self) -> float:
        prev = PROFILE.switch(self.io_label)
        lin, ang = pb.getBaseVelocity(self.robot, physicsClientId=self.client)
        PROFILE.switch(prev)
        if self._com_inv is not None:  # velocity of the base frame origin: v_com + w x (origin - com)
            pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
            o = pb.multiplyTransforms(pos, orn, *self._com_inv)[0]
            r = (o[0] - pos[0], o[1] - pos[1], o[2] - pos[2])
            lin = (lin[0] + ang[1] * r[2] - ang[2] * r[1], lin[1] + ang[2] * r[0] - ang[0] * r[2])
        return math.hypot(lin[0], lin[1])

    def set_wheels(self, left: float, right: float) -> None:
        """Wheel surface speeds [m/s] -> joint velocity targets [rad/s] (one call for the four motors)."""
        prev = PROFILE.switch(self.io_label)
        self.wheels = (left, right)
        l, r = left / HUSKY_WHEEL_RADIUS_M, right / HUSKY_WHEEL_RADIUS_M
        pb.setJointMotorControlArray(self.robot, WHEEL_JOINTS, pb.VELOCITY_CONTROL, targetVelocities=[l, r, l, r],
                                     forces=_WHEEL_FORCES, physicsClientId=self.client)
        PROFILE.switch(prev)

    def step(self, n: int = 1) -> None:
        prev = PROFILE.switch(self.physics_label)
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)
            self.sim_time += 1.0 / PHYSICS_HZ
        PROFILE.switch(self.io_label)
        new = self._count_contacts()
        PROFILE.switch(prev)
        if self.on_step is not None:
            self.on_step(self, new)
        if self.gui:
            (x, y, _), _ = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
            self._trail.add(x, y)
            time.sleep(n / PHYSICS_HZ)

    def clearance(self, limit: float = 0.3, bodies=None) -> float:
        """Least distance [m] between the robot's collision shapes and the obstacles `bodies`
        (None: every wall and piece of furniture), negative where they overlap, capped at
        `limit`. Only the obstacles within reach of where the base is are asked (sim.reach):
        the others have no closest points within `limit` to give."""
        best = limit
        (x, y, _), _ = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        close = self.reach_map(limit).bodies_near(x, y)
        for b in self.obstacles if bodies is None else bodies:
            if b not in close:
                continue
            for pt in pb.getClosestPoints(self.robot, b, limit, physicsClientId=self.client):
                best = min(best, pt[8])
        return best

    def reach_map(self, distance: float) -> ReachMap:
        """The obstacles within `distance` of the robot's shapes, by where its base is (sim.reach)."""
        key = (distance, len(self.obstacles))
        m = self._reach_maps.get(key)
        if m is None:
            m = self._reach_maps[key] = ReachMap(self.footprints(), self.robot_radius, distance, self.scene.bounds)
        return m

    def can_touch(self) -> bool:
        """Could the robot touch any wall or furniture now? False only when none is within reach
        of where its base is (sim.reach), so no contact query could find one."""
        (x, y, _), _ = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        return bool(self.reach_map(0.0).bodies_near(x, y))

    def _count_contacts(self) -> set[int]:
        if self.can_touch():
            touching = {pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                        if pt[2] in self.obstacles}
        else:  # nothing within reach: the query would find no obstacle
            touching = set()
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
        prev = PROFILE.switch("world_reset")
        pb.restoreState(stateId=self._initial_state, physicsClientId=c)
        pos, orn = [x, y, 0.15], pb.getQuaternionFromEuler([0, 0, yaw])
        if self._com_inv is not None:  # place the base frame there, PyBullet takes its centre of mass
            pos, orn = pb.multiplyTransforms(pos, orn, *self._com)
        pb.resetBasePositionAndOrientation(self.robot, pos, orn, physicsClientId=c)
        pb.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for j in WHEEL_JOINTS:
            pb.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=c)
        self.set_wheels(0, 0)
        PROFILE.switch(self.physics_label)
        for _ in range(SETTLE_STEPS):
            pb.stepSimulation(physicsClientId=c)
        PROFILE.switch(prev)
        self._touching = set()
        self.driver.reset()  # a new trial: what the drive sensed in an earlier one is forgotten

    def touching(self) -> frozenset[int]:
        """The walls and furniture (body ids) the robot touched at the last step."""
        return frozenset(self._touching)

    def obstacle_names(self, bodies) -> list[str]:
        """Sorted names of obstacle body ids."""
        return sorted(self.obstacles.get(b, "?") for b in bodies)

    # --- the whole dynamics state, for the motion model (sim.motion_model) ---------------
    def body_count(self) -> int:
        return pb.getNumBodies(physicsClientId=self.client)

    def save_state(self, path: str) -> None:
        """Write the whole dynamics state (contact and solver caches included) to a .bullet file."""
        pb.saveBullet(path, physicsClientId=self.client)

    def restore_state(self, path: str) -> None:
        """Restore a state `save_state` wrote (of a world with the same bodies)."""
        pb.restoreState(fileName=path, physicsClientId=self.client)

    def robot_state(self) -> tuple:
        """The robot's base pose and velocities and its wheel joints' states (raw PyBullet frames)."""
        c = self.client
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        lin, ang = pb.getBaseVelocity(self.robot, physicsClientId=c)
        joints = [pb.getJointState(self.robot, j, physicsClientId=c)[:2] for j in WHEEL_JOINTS]
        return pos, orn, lin, ang, joints

    def set_robot_state(self, state: tuple) -> None:
        """The initial snapshot, then the robot put in `state` (robot_state of another world)."""
        c = self.client
        pos, orn, lin, ang, joints = state
        pb.restoreState(stateId=self._initial_state, physicsClientId=c)
        pb.resetBasePositionAndOrientation(self.robot, pos, orn, physicsClientId=c)
        pb.resetBaseVelocity(self.robot, lin, ang, physicsClientId=c)
        for j, (q, dq) in zip(WHEEL_JOINTS, joints):
            pb.resetJointState(self.robot, j, q, dq, physicsClientId=c)

    def twin(self) -> "World":
        """A second world of the same scene and robot, driven by the paper drive (the motion model's)."""
        twin = World(self.scene, planner="paper")
        twin.physics_label, twin.io_label = "model_physics", "model_other"
        return twin

    # --- the range sensor -------------------------------------------------------------
    def scan(self) -> list[tuple[float, float]]:
        """A 2-D range scan: world (x, y) [m] of every ray hit on a wall or furniture."""
        with PROFILE.section("scan"):
            return self._scan()

    def _scan(self) -> list[tuple[float, float]]:
        p = self.get_husky_position()
        starts, ends = [], []
        for k in range(SCAN_RAYS):
            a = p.yaw + 2 * math.pi * k / SCAN_RAYS
            c, s = math.cos(a), math.sin(a)
            starts.append([p.x + SCAN_FROM_M * c, p.y + SCAN_FROM_M * s, SCAN_HEIGHT_M])
            ends.append([p.x + SCAN_RANGE_M * c, p.y + SCAN_RANGE_M * s, SCAN_HEIGHT_M])
        hits = pb.rayTestBatch(starts, ends, physicsClientId=self.client)
        return [(h[3][0], h[3][1]) for h in hits if h[0] in self.obstacles]

    def footprints(self) -> dict[int, tuple]:
        """Each obstacle's footprint on the floor, read back from its collision shape:
        body -> ("box", x, y, yaw, half_x, half_y) or ("cylinder", x, y, 0.0, r, r) [m, rad]."""
        cached = self.__dict__.get("_footprints")
        if cached is not None and len(cached) == len(self.obstacles):
            return cached
        out = {}
        for b in self.obstacles:
            shape = pb.getCollisionShapeData(b, -1, physicsClientId=self.client)[0]
            (x, y, _), orn = pb.getBasePositionAndOrientation(b, physicsClientId=self.client)
            dims = shape[3]
            if shape[2] == pb.GEOM_CYLINDER:  # dimensions (height, radius)
                out[b] = ("cylinder", x, y, 0.0, dims[1], dims[1])
            else:  # a box: full extents
                out[b] = ("box", x, y, pb.getEulerFromQuaternion(orn)[2], dims[0] / 2, dims[1] / 2)
        self.__dict__["_footprints"] = out
        return out

    def add_box(self, centre, size, name: str = "box") -> int:
        """An obstacle the map does not know (tests: a path blocked after planning)."""
        before = set(self.obstacles)
        self._box(centre, (size[0] / 2, size[1] / 2, size[2] / 2), 0.0, (0.6, 0.2, 0.2), name)
        self._initial_state = pb.saveState(physicsClientId=self.client)
        return (set(self.obstacles) - before).pop()

    # --- driving ----------------------------------------------------------------------
    @property
    def path_planner(self) -> str:
        """The robotics.planners search and shortening this world's drive plans on ("paper",
        "robust"): the registered drive class's `planner`, whatever the drive is called."""
        return self.driver.planner

    def drive(self, waypoints, params: ControllerParams | None = None, timeout_s: float | None = None,
              goal=None) -> DriveResult:
        """Follow waypoints [m] toward `goal` (None: the last waypoint) with this world's drive
        (sim.drives: "paper" follows them and nothing else, "robust" adds progress checks,
        replanning and bounded recoveries); `params` None: that drive's controller defaults."""
        return self.driver.run(self, list(waypoints), params, timeout_s, goal)

    def brake(self) -> None:
        """Wheels stopped for BRAKE_STEPS physics steps (the end of every drive)."""
        self.set_wheels(0, 0)
        self.step(BRAKE_STEPS)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
