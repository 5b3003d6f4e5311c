"""The tool registry: the paper's five navigation primitives plus completion.

Each tool is a typed Python function; its docstring's first line, its parameters' `Annotated`
specs and defaults are the single source from which both the system prompt's tool section and
the GBNF grammar are generated (`prompt.tool_section`, `grammar.build_grammar`). To add a tool,
decorate a function with `@registry.tool`; nothing else changes.

Parameter kinds (`Spec.kind`):
  number / integer     a decimal literal, range-checked against `minimum`/`maximum`
  text                 free text without '<' (bounded length)
  object               a name or alias of an object of the loaded scene (enumerated live)
  goal                 an object name/alias, or "x, y" in metres
  map_id / path_id     an id created earlier in this session (enumerated live)
  robot_id             the simulator's robot id (only 1 exists)
"""
from __future__ import annotations

import inspect
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable

from .errors import ToolError, UserError
from .grid import DEFAULT_INFLATION_M, DEFAULT_RESOLUTION_M, OccupancyGrid, build_occupancy
from .astar import Plan, plan
from .control import HUSKY_MAX_SPEED_MPS, ControllerParams
from .navigate import SUCCESS_MARGIN_M, check_in_room, split_goal
from .scene import Scene, SceneObject
from .shortcut import reduction, shorten_path

NO_DEFAULT = inspect.Parameter.empty
ROBOT_ID = 1


@dataclass(frozen=True)
class Spec:
    """What a parameter means to the model: description, kind, limits."""

    description: str
    kind: str = "text"
    minimum: float | None = None
    maximum: float | None = None
    max_len: int = 200  # for text


@dataclass(frozen=True)
class Param:
    name: str
    spec: Spec
    default: Any = NO_DEFAULT

    @property
    def required(self) -> bool:
        return self.default is NO_DEFAULT


@dataclass(frozen=True)
class Tool:
    name: str
    description: str
    params: tuple[Param, ...]
    func: Callable[..., dict]
    needs: str | None = None  # "map_id"/"path_id": only offered once such an id exists
    ends_task: bool = False


class Registry:
    """Tools by name, in registration order."""

    def __init__(self):
        self.tools: dict[str, Tool] = {}

    def tool(self, func=None, *, ends_task: bool = False):
        def register(f):
            hints = typing.get_type_hints(f, include_extras=True)
            params = []
            for name, p in inspect.signature(f).parameters.items():
                if name == "session":
                    continue
                meta = [m for m in getattr(hints[name], "__metadata__", ()) if isinstance(m, Spec)]
                if not meta:
                    raise TypeError(f"{f.__name__}.{name}: annotate with Annotated[type, Spec(...)]")
                params.append(Param(name, meta[0], p.default))
            needs = next((p.spec.kind for p in params if p.spec.kind in ("map_id", "path_id") and p.required), None)
            doc = inspect.getdoc(f) or ""
            self.tools[f.__name__] = Tool(f.__name__, doc.split("\n\n")[0].replace("\n", " "), tuple(params),
                                          f, needs, ends_task)
            return f

        return register(func) if func is not None else register

    def __iter__(self):
        return iter(self.tools.values())

    def __getitem__(self, name: str) -> Tool:
        return self.tools[name]

    def __contains__(self, name: str) -> bool:
        return name in self.tools


registry = Registry()


@dataclass
class PathRecord:
    plan: Plan
    waypoints: list[tuple[float, float]]  # shortened, world [m]
    map_id: str
    goal_label: str
    goal_object: str | None
    driven: bool = False


@dataclass
class Session:
    """Live state the tools act on: one scene, one simulator world, the maps and paths so far."""

    scene: Scene
    world: Any  # sim.World; typed loosely so tools can be tested against a fake world
    out_dir: Path | None = None
    maps: dict[str, OccupancyGrid] = field(default_factory=dict)
    paths: dict[str, PathRecord] = field(default_factory=dict)
    drives: list[dict] = field(default_factory=list)  # every motion_control result
    goals: list[dict] = field(default_factory=list)  # every goal the agent planned to (for SU)
    done: bool = False
    result: str = ""
    params: ControllerParams = field(default_factory=ControllerParams)
    on_drive: Callable[["Session", PathRecord, Any], None] | None = None  # e.g. write a PNG

    def resolve_object(self, word: str) -> SceneObject:
        obj = self.scene.find(word)
        if obj is None:
            raise ToolError(f"'{word}' is not an object of this scene. Objects: "
                            + ", ".join(o.name for o in self.scene.objects))
        return obj


# --- the tools --------------------------------------------------------------------------------

@registry.tool
def get_husky_position(session: Session,
                       robot_id: Annotated[int, Spec("simulator id of the robot", "robot_id")] = ROBOT_ID) -> dict:
    """Ground-truth pose of the robot from the simulator: x, y in metres, yaw in rad and degrees, quaternion."""
    if robot_id != ROBOT_ID:
        raise ToolError(f"robot_id must be {ROBOT_ID} (the Husky), got {robot_id}")
    return session.world.get_husky_position().as_dict()


@registry.tool
def get_scene_info(session: Session) -> dict:
    """Objects of the scene (name, category, centre x y and footprint size in metres, what they are used for) and the room size."""
    s = session.scene
    # plain text, not nested JSON: this result stays in the context for the rest of the task, and
    # brackets and quotes cost tokens (about 40 % fewer here); the model reads prose better anyway
    objects = "; ".join(
        f"{o.name} ({o.category}) at {o.centre[0]:.2f}, {o.centre[1]:.2f}, {o.size[0]:.1f} x {o.size[1]:.1f} m"
        + (f", for {', '.join(o.uses[:3])}" if o.uses else "") for o in s.objects)
    return {"scene": s.name, "room_m": [s.width, s.depth], "objects": objects}


@registry.tool
def create_grid_map(session: Session,
                    resolution: Annotated[float, Spec("cell size in metres", "number", 0.02, 0.2)] = DEFAULT_RESOLUTION_M,
                    inflation_radius: Annotated[float, Spec("obstacle inflation for the robot's size, metres",
                                                            "number", 0.35, 1.0)] = DEFAULT_INFLATION_M) -> dict:
    """Occupancy grid of the scene (1 obstacle, 0 free) with obstacles inflated by the robot's radius; saved as JSON."""
    _check_range("resolution", resolution, 0.02, 0.2)
    _check_range("inflation_radius", inflation_radius, 0.35, 1.0)
    grid = build_occupancy(session.scene, resolution, inflation_radius)
    map_id = f"map{len(session.maps) + 1}"
    session.maps[map_id] = grid
    out = {"map_id": map_id, "rows": grid.shape[0], "cols": grid.shape[1], "resolution": resolution,
           "inflation_radius": inflation_radius, "free_ratio": round(grid.free_ratio, 3)}
    if session.out_dir is not None:
        session.out_dir.mkdir(parents=True, exist_ok=True)
        out["file"] = str(grid.save(session.out_dir / f"{map_id}.json"))
    return out


@registry.tool
def plan_global_path(session: Session,
                     map_id: Annotated[str, Spec("a grid map id from create_grid_map", "map_id")],
                     goal: Annotated[str, Spec("an object name from the scene, or 'x, y' in metres", "goal")]) -> dict:
    """8-directional A* from the robot to a goal (object: the nearest reachable free point next to it), then shortened."""
    grid = session.maps.get(map_id)
    if grid is None:
        raise ToolError(f"no map '{map_id}'; call create_grid_map first" if not session.maps
                        else f"no map '{map_id}'; maps: {', '.join(session.maps)}")
    pose = session.world.get_husky_position()
    obj, xy = parse_goal(session, goal)
    if obj is not None:
        p = plan(grid, (pose.x, pose.y), goal_distance=obj.distance_array)
        label = obj.name
    else:
        p = plan(grid, (pose.x, pose.y), xy)
        label = f"{xy[0]:.2f}, {xy[1]:.2f}"
    session.goals.append({"object": obj.name if obj else None, "xy": list(xy) if xy else None})
    if not p.ok:
        raise ToolError(f"no path to {label}: {p.reason}")
    cells = shorten_path(p.cells, grid.cells)
    waypoints = [(pose.x, pose.y)] + [grid.to_world(c) for c in cells[1:]]
    path_id = f"path{len(session.paths) + 1}"
    session.paths[path_id] = PathRecord(p, waypoints, map_id, label, obj.name if obj else None)
    out = {"path_id": path_id, "goal": label, "goal_point": [round(v, 2) for v in p.goal_used],
           "length_m": round(p.length_m, 2), "waypoints": len(p.cells), "waypoints_after_shortening": len(cells),
           "waypoint_reduction": round(reduction(p.cells, cells), 2)}
    if p.notes:
        out["notes"] = p.notes
    return out


@registry.tool
def motion_control(session: Session,
                   path_id: Annotated[str, Spec("a path id from plan_global_path", "path_id")],
                   max_speed: Annotated[float, Spec(f"speed limit in m/s (the Husky's limit is {HUSKY_MAX_SPEED_MPS})",
                                                    "number", 0.1, HUSKY_MAX_SPEED_MPS)] = HUSKY_MAX_SPEED_MPS) -> dict:
    """Drive a planned path with the PID controller in the simulator; returns the final pose and whether it arrived."""
    rec = session.paths.get(path_id)
    if rec is None:
        raise ToolError(f"no path '{path_id}'; call plan_global_path first" if not session.paths
                        else f"no path '{path_id}'; paths: {', '.join(session.paths)}")
    _check_range("max_speed", max_speed, 0.1, HUSKY_MAX_SPEED_MPS)
    pose = session.world.get_husky_position()
    waypoints = list(rec.waypoints)
    if math.dist((pose.x, pose.y), waypoints[0]) > 0.3:
        waypoints[0] = (pose.x, pose.y)  # the robot moved since planning: start from where it is
    params = ControllerParams(**{**session.params.__dict__, "max_speed": max_speed,
                                 "v0": max_speed / 1.2})
    drive = session.world.drive(waypoints, params, goal=rec.plan.goal_used)
    rec.driven = True
    goal = rec.plan.goal_used
    dist = math.dist((drive.final.x, drive.final.y), goal)
    out = {"arrived": drive.arrived and dist <= SUCCESS_MARGIN_M, "reason": drive.reason,
           "final_pose": {k: v for k, v in drive.final.as_dict().items() if k in ("x", "y", "yaw_deg")}, "distance_to_goal_m": round(dist, 2),
           "driven_m": round(drive.distance_m, 2), "time_s": round(drive.sim_time_s, 1),
           "collisions": drive.collisions}
    session.drives.append(out | {"path_id": path_id, "trajectory": drive.trajectory})
    if session.on_drive is not None:
        session.on_drive(session, rec, drive)
    return out


@registry.tool(ends_task=True)
def attempt_completion(session: Session,
                       result: Annotated[str, Spec("what was done, for the user (one short sentence)", "text", max_len=80)]) -> dict:
    """End the task and report the result to the user."""
    session.done = True
    session.result = result.strip()
    return {"done": True}


# --- helpers ----------------------------------------------------------------------------------

def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ToolError(f"{name} must be between {lo} and {hi}, got {value}")


def parse_goal(session: Session, goal: str) -> tuple[SceneObject | None, tuple[float, float] | None]:
    """'sofa' / 'the couch' -> object; '1.2, -0.5' -> point (must lie in the room)."""
    word, xy = split_goal(goal)
    if xy is None:
        return session.resolve_object(word), None
    try:
        check_in_room(session.scene, *xy)
    except UserError as exc:
        raise ToolError(str(exc)) from None
    return None, xy


def call_tool(session: Session, name: str, args: dict) -> dict:
    """Run a registered tool with already-typed arguments; a failure raises ToolError."""
    if name not in registry:
        raise ToolError(f"unknown tool '{name}'; tools: {', '.join(registry.tools)}")
    tool = registry[name]
    known = {p.name for p in tool.params}
    extra = set(args) - known
    if extra:
        raise ToolError(f"{name} has no parameter {', '.join(sorted(extra))}; parameters: {', '.join(sorted(known)) or 'none'}")
    missing = [p.name for p in tool.params if p.required and p.name not in args]
    if missing:
        raise ToolError(f"{name} needs {', '.join(missing)}")
    return tool.func(session, **args)
