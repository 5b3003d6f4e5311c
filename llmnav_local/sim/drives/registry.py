"""Drives by name: `--planner paper|robust` picks one, and a new drive is a class registered here
(`@register_drive("name")`), not a string compared in the callers (after simonw/llm's hookspecs).

A drive class is built once per world with its settings (None: its defaults) and runs every
drive of that world:

    @register_drive("wait")
    class Wait:
        planner = "paper"                         # plans with robotics.planners' "paper"
        def __init__(self, settings): ...         # a sim.drive_settings.DriveSettings
        def reset(self): ...                      # a new trial (World.reset_pose)
        def use_map(self, grid): ...              # the Navigator's occupancy grid, once per scene
        def default_params(self): ...             # the controller's parameters
        def run(self, world, waypoints, params, timeout_s, goal): ...  # -> DriveResult
"""
from __future__ import annotations

from typing import Protocol

from llmnav_local.errors import UserError
from llmnav_local.robotics.control import ControllerParams
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.planners import DEFAULT_PLANNER
from llmnav_local.robotics.state import DriveResult, Pose
from llmnav_local.sim.drive_settings import DriveSettings


class DriveWorld(Protocol):
    """What a drive needs of a world: sim.world.World, the motion model's twin, a test's fake."""

    sim_time: float  # [s] simulated time
    collisions: int  # new contacts with walls and furniture so far
    obstacles: dict[int, str]  # body id -> name

    def get_husky_position(self) -> Pose: ...

    def speed(self) -> float: ...

    def set_wheels(self, left: float, right: float) -> None: ...

    def step(self, n: int = 1) -> None: ...

    def brake(self) -> None: ...

    def touching(self) -> frozenset[int]: ...

    def prime_contacts(self) -> set[int]: ...

    def obstacle_names(self, bodies) -> list[str]: ...

    def scan(self) -> list[tuple[float, float]]: ...


class Drive(Protocol):
    name: str  # set by register_drive
    planner: str  # the robotics.planners search and shortening it drives on ("paper", "robust")

    def reset(self) -> None: ...

    def use_map(self, grid: OccupancyGrid) -> None: ...

    def default_params(self) -> ControllerParams: ...

    def run(self, world: DriveWorld, waypoints: list, params: ControllerParams | None, timeout_s: float | None,
            goal) -> DriveResult: ...


DRIVES: dict[str, type] = {}


def register_drive(name: str):
    """Class decorator: make the class the drive called `name`."""
    def add(cls):
        cls.name = name
        DRIVES[name] = cls
        return cls

    return add


def drive_class(name: str) -> type:
    try:
        return DRIVES[name]
    except KeyError:
        raise UserError(f"unknown planner '{name}'; available: {', '.join(DRIVES)}") from None


def make_drive(name: str | None, settings: DriveSettings | None = None) -> Drive:
    """The drive called `name` (None: robotics.planners.DEFAULT_PLANNER) with `settings` (None: the defaults)."""
    return drive_class((name or DEFAULT_PLANNER).strip().lower())(settings or DriveSettings())
