"""The navigation tools: the paper's five primitives plus completion, registered on `registry`.

Each tool is a typed function (see `registry.py` for the parameter kinds) and declares its own
offering rule (`progress`), which the grammar applies with the guard on.
"""
from __future__ import annotations

import math
from typing import Annotated

from llmnav_local.agent.registry import Offer, Registry, Spec
from llmnav_local.agent.session import PathRecord, Session
from llmnav_local.errors import ToolError, UserError
from llmnav_local.robotics.planners import plan_and_shorten
from llmnav_local.robotics.control import HUSKY_MAX_SPEED_MPS, ControllerParams
from llmnav_local.robotics.goals import SUCCESS_MARGIN_M, check_in_room, split_goal
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, DEFAULT_RESOLUTION_M, build_occupancy
from llmnav_local.robotics.relations import TWO_OBJECTS, relation_point, split_relation
from llmnav_local.robotics.scene import SceneObject
from llmnav_local.robotics.shortcut import reduction

ROBOT_ID = 1

registry = Registry()


# --- offering rules (applied with the guard on: leave out calls that cannot make progress) ----

def _pose_unknown(offer: Offer) -> bool:
    """A pose query is useless once its answer is in the context (asked before, or a drive's final
    pose) or once a path exists (the planner starts from the robot's true pose)."""
    return not {"get_husky_position", "motion_control"} & set(offer.called) and not offer.session.paths


def _scene_unread(offer: Offer) -> bool:
    """Scene facts choose a goal: read them once, not once a path to the goal exists, and not when
    the goal is already stated this turn (they cannot change it; the objects and their uses are
    in the system prompt, and the result costs ~400 tokens of context for the rest of the task)."""
    return "get_scene_info" not in offer.called and not offer.session.paths and offer.stated_goal is None


def _no_map(offer: Offer) -> bool:
    return not offer.session.maps


MAX_DRIVES_PER_GOAL = 2  # a goal the robot failed to reach twice is reported, not retried forever


def _nothing_to_drive(offer: Offer) -> bool:
    """Drive the path just planned first; do not plan again to where the robot already is, nor
    after MAX_DRIVES_PER_GOAL drives toward the current goal."""
    undriven = offer.session.ids("path_id", guard=True)
    drives = sum(tool == "motion_control" for tool, _ in offer.since_goal)
    return not undriven and not arrived_at(offer.session, offer.stated_goal) and drives < MAX_DRIVES_PER_GOAL


def _undriven_path(offer: Offer) -> bool:
    return bool(offer.session.ids("path_id", guard=True))


def _goal_settled(offer: Offer) -> bool:
    """Complete only after a drive toward the current goal, or a plan to it that failed (no false success)."""
    return offer.finished or any((tool == "motion_control" and ok) or (tool == "plan_global_path" and not ok)
                                 for tool, ok in offer.since_goal)


def goal_key(session: Session, goal: str) -> tuple:
    """What a goal text names, comparable across spellings: ("object", "sofa"), ("point", (1.2, -0.5))
    or ("relation", "between", "sofa", "tv"); None when it names nothing."""
    relation = split_relation(goal)
    if relation is not None:
        rel, a, b = relation
        obj_a, obj_b = session.scene.find(a), session.scene.find(b) if b else None
        if obj_a is None or (b and obj_b is None):
            return None
        return ("relation", rel, obj_a.name, obj_b.name if obj_b else None)
    word, xy = split_goal(goal)
    if xy is not None:
        return ("point", (round(xy[0], 3), round(xy[1], 3)))
    obj = session.scene.find(word)
    return ("object", obj.name) if obj else None


def arrived_at(session: Session, stated_goal: str | None) -> bool:
    """True when the last drive arrived at the goal the model states now."""
    if not session.drives or not session.drives[-1]["arrived"] or stated_goal is None:
        return False
    rec = session.paths.get(session.drives[-1]["path_id"])
    return rec is not None and rec.goal_key is not None and rec.goal_key == goal_key(session, stated_goal)


# --- the tools --------------------------------------------------------------------------------

@registry.tool(progress=_pose_unknown, hidden=("quaternion", "yaw_rad"))
def get_husky_position(session: Session,
                       robot_id: Annotated[int, Spec("simulator id of the robot", "robot_id")] = ROBOT_ID) -> dict:
    """Ground-truth pose of the robot from the simulator: x, y in metres, yaw in degrees."""
    if robot_id != ROBOT_ID:
        raise ToolError(f"robot_id must be {ROBOT_ID} (the Husky), got {robot_id}")
    return session.world.get_husky_position().as_dict()


@registry.tool(progress=_scene_unread)
def get_scene_info(session: Session) -> dict:
    """Objects of the scene (name, category, centre x y and footprint size in metres, what they are used for) and the room size."""
    s = session.scene
    # plain text, not nested JSON: this result stays in the context for the rest of the task, and
    # brackets and quotes cost tokens (about 40 % fewer here); the model reads prose better anyway
    objects = "; ".join(
        f"{o.name} ({o.category}) at {o.centre[0]:.2f}, {o.centre[1]:.2f}, {o.size[0]:.1f} x {o.size[1]:.1f} m"
        + (f", for {', '.join(o.uses[:3])}" if o.uses else "") for o in s.objects)
    return {"scene": s.name, "room_m": [s.width, s.depth], "objects": objects}


@registry.tool(progress=_no_map, hidden=("file",))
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


@registry.tool(progress=_nothing_to_drive)
def plan_global_path(session: Session,
                     map_id: Annotated[str, Spec("a grid map id from create_grid_map", "map_id")],
                     goal: Annotated[str, Spec("an object name from the scene, 'x, y' in metres, or a place such as "
                                               "'between the A and the B' or 'left of the A'", "goal")]) -> dict:
    """8-directional A* from the robot to a goal (object: the nearest reachable free point next to it), then shortened."""
    grid = session.maps.get(map_id)
    if grid is None:
        raise ToolError(f"no map '{map_id}'; call create_grid_map first" if not session.maps
                        else f"no map '{map_id}'; maps: {', '.join(session.maps)}")
    pose = session.world.get_husky_position()
    try:
        obj, xy, label = parse_goal(session, goal, (pose.x, pose.y))
    except ToolError as exc:
        session.goals.append({"object": None, "xy": None, "label": goal.strip(), "failed": str(exc)})
        raise
    # the search its drive plans on (sim.World.path_planner: "robust" by default, "paper")
    p, cells = plan_and_shorten(grid, (pose.x, pose.y), xy, obj.distance_array if obj is not None else None,
                                session.world.path_planner)
    session.goals.append({"object": obj.name if obj else None, "xy": list(xy) if xy else None, "label": label})
    if not p.ok:
        session.goals[-1]["failed"] = p.reason
        raise ToolError(f"no path to {label}: {p.reason}")
    waypoints = [(pose.x, pose.y)] + [grid.to_world(c) for c in cells[1:]]
    path_id = f"path{len(session.paths) + 1}"
    session.paths[path_id] = PathRecord(p, waypoints, map_id, label, obj.name if obj else None,
                                        goal_key=goal_key(session, goal))
    out = {"path_id": path_id, "goal": label, "goal_point": [round(v, 2) for v in p.goal_used],
           "length_m": round(p.length_m, 2), "waypoints": len(p.cells), "waypoints_after_shortening": len(cells),
           "waypoint_reduction": round(reduction(p.cells, cells), 2)}
    if p.notes:
        out["notes"] = p.notes
    return out


@registry.tool(reaches_goal=True, progress=_undriven_path)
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
    # the world's own drive's controller (the robust drive's waypoint tolerance keeps it on a
    # doorway's line), with the model's speed; a world without a drive of its own: the session's
    driver = getattr(session.world, "driver", None)
    base = driver.default_params() if driver is not None else session.params
    params = ControllerParams(**{**base.__dict__, "max_speed": max_speed, "v0": max_speed / 1.2})
    drive = session.world.drive(waypoints, params, goal=rec.plan.goal_used)
    rec.driven = True
    goal = rec.plan.goal_used
    dist = math.dist((drive.final.x, drive.final.y), goal)
    out = {"arrived": drive.arrived and dist <= SUCCESS_MARGIN_M, "reason": drive.reason,
           "final_pose": {k: v for k, v in drive.final.as_dict().items() if k in ("x", "y", "yaw_deg")}, "distance_to_goal_m": round(dist, 2),
           "driven_m": round(drive.distance_m, 2), "time_s": round(drive.sim_time_s, 1),
           "collisions": drive.collisions}
    # for the report only (not the model's observation): where the goal was asked and how far the
    # robot stopped from it, when the planner had to move a point goal out of furniture
    asked = rec.plan.goal_requested
    session.drives.append(out | {"path_id": path_id, "goal": rec.goal_label, "trajectory": drive.trajectory,
                                 "goal_point": [round(v, 2) for v in goal], "goal_moved": bool(rec.plan.goal_snapped),
                                 "goal_object": rec.goal_object, "goal_asked": [round(v, 2) for v in asked],
                                 "from_asked_m": round(math.dist((drive.final.x, drive.final.y), asked), 2)})
    # a point given as numbers is reached only near those numbers, not near the free point it was moved to
    if rec.plan.goal_snapped and rec.goal_object is None and split_goal(rec.goal_label)[1] is not None:
        session.drives[-1]["reached"] = out["arrived"] and session.drives[-1]["from_asked_m"] <= SUCCESS_MARGIN_M
    if session.on_drive is not None:
        session.on_drive(session, rec, drive)
    return out


@registry.tool(ends_task=True, progress=_goal_settled)
def attempt_completion(session: Session,
                       result: Annotated[str, Spec("a note for the user (the report itself is written from the "
                                                   "tool results)", "text", max_len=80)] = "") -> dict:
    """End the task; the user gets a report of what really happened (goal, arrived or not, distance)."""
    session.done = True
    session.note = result.strip()
    session.result = session.report()
    return {"done": True, "report": session.result}


# --- helpers ----------------------------------------------------------------------------------

def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ToolError(f"{name} must be between {lo} and {hi}, got {value}")


def parse_goal(session: Session, goal: str, viewer_xy: tuple[float, float]
               ) -> tuple[SceneObject | None, tuple[float, float] | None, str]:
    """(object, point, label): 'sofa' / 'the couch' -> object; '1.2, -0.5' -> point;
    'between the sofa and the tv' / 'left of the bed' -> the point the relation names (seen from
    the robot). A point must lie in the room."""
    relation = split_relation(goal)
    if relation is not None:
        rel, a, b = relation
        obj_a = session.resolve_object(a)
        obj_b = session.resolve_object(b) if b else None
        if rel in TWO_OBJECTS and obj_b is None:
            raise ToolError(f"'{rel}' needs two objects: '{rel} the A and the B'")
        xy = relation_point(rel, obj_a, obj_b, viewer_xy=viewer_xy)
        label = f"between the {obj_a.name} and the {obj_b.name}" if obj_b else f"{rel} the {obj_a.name}"
    else:
        word, xy = split_goal(goal)
        if xy is None:
            obj = session.resolve_object(word)
            return obj, None, obj.name
        label = f"{xy[0]:.2f}, {xy[1]:.2f}"
    try:
        check_in_room(session.scene, *xy)
    except UserError as exc:
        raise ToolError(str(exc)) from None
    return None, xy, label
