"""PyBullet adapter: the scene as rigid bodies, a Husky (body id 1) driven by wheel velocities.

The robotics code (grid, A*, shortening, PID) never imports this module; `World.drive` is the
only place where the controller meets the physics.
"""
from __future__ import annotations

import math
import time

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():  # pybullet prints its build time on import, straight to fd 1
    import pybullet as pb
    import pybullet_data

from llmnav_local.robotics.control import HUSKY_WHEEL_RADIUS_M, ControllerParams, PathFollower, wrap_angle
from llmnav_local.robotics.planners import DEFAULT_PLANNER, check_planner
from llmnav_local.robotics.scene import Scene
from llmnav_local.robotics.state import DriveResult, Pose

PHYSICS_HZ = 240  # fixed physics step
CONTROL_HZ = 30  # controller rate
WHEEL_FORCE_N = 60.0  # max motor torque per wheel [N m]
WHEEL_JOINTS = (2, 3, 4, 5)  # front_left, front_right, rear_left, rear_right in husky.urdf
LEFT_WHEELS, RIGHT_WHEELS = (2, 4), (3, 5)
SCAN_RAYS = 48  # simulated 2-D range finder of the robust drive
SCAN_RANGE_M = 3.0
SCAN_HEIGHT_M = 0.15
SCAN_FROM_M = 0.7  # rays start outside the robot's footprint (0.657 m, control.MEASURED)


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
        pb.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=c)
        sx, sy, syaw = start if start is not None else scene.robot_start[:2] + (math.radians(scene.robot_start[2]),)
        with quiet_fds():  # the Husky URDF has links without inertia: harmless C-level warnings
            self.plane = pb.loadURDF("plane.urdf", physicsClientId=c)
            self.robot = pb.loadURDF("husky/husky.urdf", [sx, sy, 0.15],
                                     pb.getQuaternionFromEuler([0, 0, syaw]), physicsClientId=c)
        assert self.plane == 0 and self.robot == 1, "the paper's robot id 1 needs a fresh client"
        for j in WHEEL_JOINTS:
            pb.changeDynamics(self.robot, j, lateralFriction=1.0, physicsClientId=c)
        self.obstacles: dict[int, str] = {}
        self._build_scene()
        self.collisions = 0
        self._touching: set[int] = set()
        self.sim_time = 0.0
        for _ in range(PHYSICS_HZ // 4):  # let the robot settle on its wheels
            pb.stepSimulation(physicsClientId=c)
        # a snapshot to restore before every trial: same start, same physics, same result
        self._initial_state = pb.saveState(physicsClientId=c)

    # --- scene bodies -----------------------------------------------------------------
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
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        yaw = pb.getEulerFromQuaternion(orn)[2]
        return Pose(pos[0], pos[1], yaw, tuple(orn))

    def speed(self) -> float:
        lin, _ = pb.getBaseVelocity(self.robot, physicsClientId=self.client)
        return math.hypot(lin[0], lin[1])

    def set_wheels(self, left: float, right: float) -> None:
        """Wheel surface speeds [m/s] -> joint velocity targets [rad/s]."""
        c = self.client
        for j in LEFT_WHEELS:
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, targetVelocity=left / HUSKY_WHEEL_RADIUS_M,
                                     force=WHEEL_FORCE_N, physicsClientId=c)
        for j in RIGHT_WHEELS:
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, targetVelocity=right / HUSKY_WHEEL_RADIUS_M,
                                     force=WHEEL_FORCE_N, physicsClientId=c)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)
            self.sim_time += 1.0 / PHYSICS_HZ
        self._count_contacts()
        if self.gui:
            time.sleep(n / PHYSICS_HZ)

    def _count_contacts(self) -> None:
        touching = {pt[2] for pt in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
                    if pt[2] in self.obstacles}
        self.collisions += len(touching - self._touching)  # count each new touch once
        self._touching = touching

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
        pb.resetBasePositionAndOrientation(self.robot, [x, y, 0.15], pb.getQuaternionFromEuler([0, 0, yaw]),
                                           physicsClientId=c)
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
