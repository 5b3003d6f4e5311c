"""What a run did, in simulation time, for its ROS 2 bag (viz.bag.write_bag): the robot's pose and
wheel command after every `World.step` (the world calls `on_step`), new contacts, and the maps,
plans and agent steps the caller adds. With a `sink` (viz.live.LiveStream) each of them also goes
out as its ROS 2 messages (viz.messages) the moment it is recorded."""
from __future__ import annotations

from dataclasses import dataclass, field

from llmnav_local.robotics.control import HUSKY_TRACK_M
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene
from llmnav_local.viz.messages import (agent_msgs, cmd_msgs, contact_msgs, map_msgs, plan_msgs, pose_msgs,
                                       scene_msgs, step_dict, yaw_quat)

__all__ = ["RunRecorder", "yaw_quat"]


@dataclass
class RunRecorder:
    """What a run did, in simulation time: poses and wheel commands from every `World.step`, and the
    maps, plans and agent steps its caller adds. `world` is anything with `sim_time`,
    `get_husky_position()`, `wheels` and `obstacles` that calls `on_step(world, new_contacts)`."""

    scene: Scene
    world: object = None
    odom: list[tuple] = field(default_factory=list)  # (t, x, y, yaw, quaternion)
    cmd: list[tuple] = field(default_factory=list)  # (t, v [m/s], yaw rate [rad/s])
    contacts: list[tuple] = field(default_factory=list)  # (t, object name, x, y)
    maps: list[tuple] = field(default_factory=list)  # (t, OccupancyGrid)
    plans: list[tuple] = field(default_factory=list)  # (t, A* waypoints, shortened, goal xy, label)
    agent: list[tuple] = field(default_factory=list)  # (t, topic, dict)
    t0: float = 0.0
    sink: object = None  # anything with publish(t, topic, message): gets each message as it is made

    def __post_init__(self):
        self._t_last = 0.0
        self._goal = None  # the latest plan's goal (x, y): /goal_distance as it drives
        if self.world is not None:
            self.t0 = self.world.sim_time
            self.world.on_step = self._on_step
        self._maps_seen: set = set()
        self._paths_seen: set = set()
        self._step_times: list[float] = []

    def stream_to(self, sink) -> None:
        """From now on, every message also goes to `sink` as it is made; the room goes first."""
        self.sink = sink
        self._emit(self.now(), scene_msgs(self.now(), self.scene))

    def _emit(self, t: float, pairs) -> None:
        if self.sink is not None:
            for topic, msg in pairs:
                self.sink.publish(t, topic, msg)

    def now(self) -> float:
        """Simulation time [s] since the recording began."""
        return self.world.sim_time - self.t0 if self.world is not None else 0.0

    def sample_pose(self) -> None:
        """Record the robot's pose now (the start of a run: before its first step)."""
        p = self.world.get_husky_position()
        self.add_pose(self.now(), p.x, p.y, p.yaw, p.quaternion)

    def add_pose(self, t: float, x: float, y: float, yaw: float, quaternion=None) -> None:
        prev = self.odom[-1] if self.odom else None
        self.odom.append((t, x, y, yaw, tuple(quaternion) if quaternion is not None else yaw_quat(yaw)))
        if self.sink is not None:
            self._emit(t, pose_msgs(self.odom[-1], prev, self._goal))

    def _on_step(self, world, new_contacts=()) -> None:
        t = self.now()
        p = world.get_husky_position()
        left, right = getattr(world, "wheels", (0.0, 0.0))
        self.cmd.append((self._t_last, (left + right) / 2, (right - left) / HUSKY_TRACK_M))  # issued before the step
        self._emit(self._t_last, cmd_msgs(*self.cmd[-1][1:]))
        self.add_pose(t, p.x, p.y, p.yaw, p.quaternion)
        for body in new_contacts:
            self.contacts.append((t, world.obstacles.get(body, "?"), p.x, p.y))
            self._emit(t, contact_msgs(*self.contacts[-1][1:]))
        self._t_last = t

    def detach(self) -> None:
        """Stop recording the world's steps."""
        if self.world is not None and getattr(self.world, "on_step", None) == self._on_step:
            self.world.on_step = None

    def add_map(self, grid: OccupancyGrid, t: float | None = None) -> None:
        self.maps.append((self.now() if t is None else t, grid))
        self._emit(self.maps[-1][0], map_msgs(self.maps[-1][0], grid))

    def add_plan(self, astar, shortened, goal, label: str = "", t: float | None = None) -> None:
        self.plans.append((self.now() if t is None else t, [tuple(p) for p in astar],
                           [tuple(p) for p in shortened], tuple(goal), label))
        self._goal = tuple(goal)
        self._emit(self.plans[-1][0], plan_msgs(*self.plans[-1][:4]))

    def add_nav_result(self, res, grid: OccupancyGrid | None = None, t: float = 0.0, start_pose: bool = True) -> None:
        """A `sim.navigate.NavResult` whose drive began at `t` (its steps are recorded already): the
        pose it started from (with `start_pose`), its map (when given), its plan and goal."""
        if start_pose:
            self.add_pose(t, *res.start)
        if grid is not None:
            self.add_map(grid, t)
        if res.plan.ok:
            self.add_plan(res.plan.waypoints, res.shortened, res.goal_xy, res.target, t)

    def nav_hook(self, grid: OccupancyGrid, label: str = ""):
        """A `sim.navigate.Navigator.on_plan`: the start pose, the map and the plan, recorded (and
        streamed) when the plan is made, before the drive."""
        def on_plan(start, plan, shortened, goal):
            self.add_map(grid)
            if plan.ok:
                self.add_plan(plan.waypoints, shortened, goal, label)
            self.add_pose(self.now(), *start)  # after the plan: its distance to the goal goes with it

        return on_plan

    # --- the agent: a session's maps and plans as they are made, then its steps ---------------
    def events(self, session, on_event=None, header: dict | None = None):
        """An agent `on_event` that passes every event to `on_event` and, at the end of each step,
        takes the session's new maps and plans (stamped now) and the step's time. Streaming, the
        instruction (`header`, as `add_agent_run` will record it) goes out now and each step as it ends."""
        n = sum(1 for _, topic, _ in self.agent if topic == "/agent/instruction")
        if header is not None:
            self._emit(self.now(), agent_msgs(self.now(), "/agent/instruction", {"instruction_no": n, **header}))

        def handler(kind, data):
            if on_event is not None:
                on_event(kind, data)
            if kind in ("observation", "error"):  # the step's tool has run
                self._step_times.append(self.now())
                self.sync(session)
            elif kind == "step" and self.sink is not None:
                self._emit(self.now(), agent_msgs(self.now(), "/agent/steps", step_dict(n, data)))

        return handler

    def sync(self, session) -> None:
        """The session's maps and paths not recorded yet, stamped now."""
        for map_id, grid in session.maps.items():
            if map_id not in self._maps_seen:
                self._maps_seen.add(map_id)
                self.add_map(grid)
        for path_id, rec in session.paths.items():
            if path_id not in self._paths_seen:
                self._paths_seen.add(path_id)
                self.add_plan(rec.plan.waypoints, rec.waypoints, rec.plan.goal_used, rec.goal_label)

    def add_agent_run(self, header: dict, steps, t_start: float | None = None) -> None:
        """One instruction: its header (instruction, scene, model, config) at its start, then each
        `agent.loop.Step` at the time its tool finished (recorded by `events`)."""
        times = self._step_times[-len(steps):] if steps else []
        n = sum(1 for _, topic, _ in self.agent if topic == "/agent/instruction")
        start = t_start if t_start is not None else (times[0] if times else self.now())
        self.agent.append((start, "/agent/instruction", {"instruction_no": n, **header}))
        for k, st in enumerate(steps):
            self.agent.append((times[k] if k < len(times) else self.now(), "/agent/steps", step_dict(n, st)))
