"""The live state the tools act on: one scene, one world (the simulator or a fake), the maps and
paths created so far, and every drive and goal (for the benchmark's SU)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

from llmnav_local.agent.rooms import agent_view
from llmnav_local.errors import ToolError
from llmnav_local.robotics.astar import Plan
from llmnav_local.robotics.control import ControllerParams
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.relations import RELATIONS
from llmnav_local.robotics.scene import Scene, SceneObject
from llmnav_local.robotics.state import DriveResult, Pose


class ToolWorld(Protocol):
    """What the tools need of a world: sim.world.World, or a test's fake (tests/conftest.FakeWorld)."""

    path_planner: str  # the robotics.planners search its drive plans on ("paper", "robust")

    def get_husky_position(self) -> Pose: ...

    def drive(self, waypoints, params: ControllerParams, goal=None) -> DriveResult: ...


@dataclass
class PathRecord:
    plan: Plan
    waypoints: list[tuple[float, float]]  # shortened, world [m]
    map_id: str
    goal_label: str
    goal_object: str | None
    driven: bool = False
    goal_key: tuple | None = None  # what the goal names, to tell "arrived at the stated goal" (navtools.goal_key)


@dataclass
class Session:
    scene: Scene
    world: ToolWorld  # sim.World, or a test's fake
    out_dir: Path | None = None
    maps: dict[str, OccupancyGrid] = field(default_factory=dict)
    paths: dict[str, PathRecord] = field(default_factory=dict)
    drives: list[dict] = field(default_factory=list)  # every motion_control result
    goals: list[dict] = field(default_factory=list)  # every goal the agent planned to (for SU)
    done: bool = False
    result: str = ""  # the report of the current instruction, written from the tool results
    note: str = ""  # what the model added to attempt_completion, if anything
    instruction_mark: tuple[int, int] = (0, 0)  # len(goals), len(drives) when the instruction began
    params: ControllerParams = field(default_factory=ControllerParams)
    on_drive: Callable[["Session", PathRecord, Any], None] | None = None  # e.g. write a PNG
    home: Scene | None = None  # the scene as loaded; `scene` is what the agent reads (agent.rooms.agent_view)
    room_goals: dict[str, str] = field(default_factory=dict)  # a point goal's label -> the room it stands for

    def __post_init__(self):
        if self.home is None:
            self.home, self.scene = self.scene, agent_view(self.scene)

    def resolve_object(self, word: str) -> SceneObject:
        obj = self.scene.find(word)
        if obj is None:
            raise ToolError(f"'{word}' is not an object of this scene. Objects: "
                            + ", ".join(o.name for o in self.scene.objects))
        return obj

    def begin_instruction(self) -> None:
        self.done, self.result, self.note = False, "", ""
        self.instruction_mark = (len(self.goals), len(self.drives))

    def since_instruction(self) -> tuple[list[dict], list[dict]]:
        """The goals planned and the drives made for the current instruction."""
        goals0, drives0 = self.instruction_mark
        return self.goals[goals0:], self.drives[drives0:]

    def ids(self, kind: str, *, guard: bool = False) -> list[str]:
        """Ids of a kind that a call may name now; with the guard, a driven path is not offered again."""
        if kind == "map_id":
            return list(self.maps)
        if kind == "path_id":
            return [k for k, r in self.paths.items() if not r.driven] if guard else list(self.paths)
        raise ValueError(f"no ids of kind {kind!r}")

    def arrived(self) -> bool:
        """True when every goal of the current instruction was driven to and reached (its last drive arrived)."""
        goals, drives = self.since_instruction()
        last = {d["goal"]: d.get("reached", d["arrived"]) for d in drives}
        return bool(drives) and all(last.get(g["label"], False) for g in goals)

    def report(self) -> str:
        """One sentence per goal of the current instruction, from the tool results, never from the model.

        e.g. "Arrived at the fridge (0.21 m from the goal point)." or "No path to the bed: goal unreachable."
        """
        goals, drives = self.since_instruction()
        outcome: dict[str, str] = {}
        for goal in goals:
            if goal.get("failed"):
                outcome[goal["label"]] = f"No path to {_name(goal['label'])}: {goal['failed']}."
        for drive in drives:
            outcome[drive["goal"]] = _drive_report(drive, self.room_goals.get(drive["goal"]))
        return " ".join(outcome.values()) or "Nothing was planned or driven."


def _drive_report(drive: dict, room: str | None = None) -> str:
    """One drive in a sentence. A point goal the planner moved out of furniture is said as such,
    with the distance from the point that was asked, not from the point driven to; a room's point
    goal ("go to the kitchen") by its room."""
    where = f"the {room} {_name(drive['goal'])}" if room else _name(drive["goal"])
    if drive.get("goal_moved") and drive.get("goal_object") is None and drive.get("goal_asked") \
            and not drive.get("reached", False):
        ax, ay = drive["goal_asked"]
        gx, gy = drive["goal_point"]
        asked = where if not where.startswith("(") else f"({ax:.2f}, {ay:.2f})"
        stop = "stopped at" if drive["arrived"] else f"drove toward ({gx:.2f}, {gy:.2f}) but the drive ended {drive['reason']};"
        place = f" the nearest free point ({gx:.2f}, {gy:.2f})," if drive["arrived"] else ""
        return (f"{asked[0].upper() + asked[1:]} is inside furniture or out of reach; {stop}{place} "
                f"{drive['from_asked_m']:.2f} m from it.")
    if drive["arrived"]:
        return f"Arrived at {where} ({drive['distance_to_goal_m']:.2f} m from the goal point)."
    return (f"Did not reach {where}: the drive ended {drive['reason']}, "
            f"{drive['distance_to_goal_m']:.2f} m from the goal point.")


def _name(label: str) -> str:
    """How a report names a goal label: "fridge" -> "the fridge", "1.20, -0.50" -> "(1.20, -0.50)"."""
    if label[:1].isdigit() or label[:1] in "-+":
        return f"({label})"
    return f"the place {label}" if label.startswith(RELATIONS) else f"the {label}"
