"""What a run did, in simulation time, for its ROS 2 bag (viz.bag.write_bag): the robot's pose and
wheel command after every `World.step` (the world calls `on_step`), new contacts, and the maps,
plans and agent steps the caller adds."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from llmnav_local.robotics.control import HUSKY_TRACK_M
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by `yaw` [rad] about z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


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

    def __post_init__(self):
        self._t_last = 0.0
        if self.world is not None:
            self.t0 = self.world.sim_time
            self.world.on_step = self._on_step
        self._maps_seen: set = set()
        self._paths_seen: set = set()
        self._step_times: list[float] = []

    def now(self) -> float:
        """Simulation time [s] since the recording began."""
        return self.world.sim_time - self.t0 if self.world is not None else 0.0

    def sample_pose(self) -> None:
        """Record the robot's pose now (the start of a run: before its first step)."""
        p = self.world.get_husky_position()
        self.add_pose(self.now(), p.x, p.y, p.yaw, p.quaternion)

    def add_pose(self, t: float, x: float, y: float, yaw: float, quaternion=None) -> None:
        self.odom.append((t, x, y, yaw, tuple(quaternion) if quaternion is not None else yaw_quat(yaw)))

    def _on_step(self, world, new_contacts=()) -> None:
        t = self.now()
        p = world.get_husky_position()
        self.add_pose(t, p.x, p.y, p.yaw, p.quaternion)
        left, right = getattr(world, "wheels", (0.0, 0.0))
        self.cmd.append((self._t_last, (left + right) / 2, (right - left) / HUSKY_TRACK_M))  # issued before the step
        for body in new_contacts:
            self.contacts.append((t, world.obstacles.get(body, "?"), p.x, p.y))
        self._t_last = t

    def detach(self) -> None:
        """Stop recording the world's steps."""
        if self.world is not None and getattr(self.world, "on_step", None) == self._on_step:
            self.world.on_step = None

    def add_map(self, grid: OccupancyGrid, t: float | None = None) -> None:
        self.maps.append((self.now() if t is None else t, grid))

    def add_plan(self, astar, shortened, goal, label: str = "", t: float | None = None) -> None:
        self.plans.append((self.now() if t is None else t, [tuple(p) for p in astar],
                           [tuple(p) for p in shortened], tuple(goal), label))

    def add_nav_result(self, res, grid: OccupancyGrid | None = None, t: float = 0.0, start_pose: bool = True) -> None:
        """A `sim.navigate.NavResult` whose drive began at `t` (its steps are recorded already): the
        pose it started from (with `start_pose`), its map (when given), its plan and goal."""
        if start_pose:
            self.add_pose(t, *res.start)
        if grid is not None:
            self.add_map(grid, t)
        if res.plan.ok:
            self.add_plan(res.plan.waypoints, res.shortened, res.goal_xy, res.target, t)

    # --- the agent: a session's maps and plans as they are made, then its steps ---------------
    def events(self, session, on_event=None):
        """An agent `on_event` that passes every event to `on_event` and, at the end of each step,
        takes the session's new maps and plans (stamped now) and the step's time."""
        def handler(kind, data):
            if on_event is not None:
                on_event(kind, data)
            if kind in ("observation", "error"):  # the step's tool has run
                self._step_times.append(self.now())
                self.sync(session)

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
            call = st.call or {}
            self.agent.append((times[k] if k < len(times) else self.now(), "/agent/steps", {
                "instruction_no": n, "index": st.index, "thinking": call.get("thinking"), "tool": call.get("tool"),
                "args": call.get("args"), "observation": st.observation, "error": st.error, "raw": st.raw}))
