"""The run's ROS 2 messages, as dicts in the field layout of `ros_msgs`: one set of builders for
the bag (viz.bag, after the run) and the live stream (viz.live, as the robot drives), so both
carry the same messages on the same topics.

Each `*_msgs` function turns one thing the recorder saw into its (topic, message) pairs: a pose
sample, a wheel command, a contact, a map, a plan, an agent step.
"""
from __future__ import annotations

import json
import math

import numpy as np

from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene

MAP_FRAME, ODOM_FRAME, BASE_FRAME = "map", "odom", "base_link"
TOPICS = {
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/costmap": "nav_msgs/msg/OccupancyGrid",
    "/scene": "visualization_msgs/msg/MarkerArray",
    "/labels": "visualization_msgs/msg/MarkerArray",
    "/plan": "nav_msgs/msg/Path",
    "/plan_shortened": "nav_msgs/msg/Path",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/odom": "nav_msgs/msg/Odometry",
    "/goal_distance": "std_msgs/msg/Float64",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/collisions": "std_msgs/msg/String",
    "/agent/instruction": "std_msgs/msg/String",
    "/agent/steps": "std_msgs/msg/String",
    "/agent/log": "rcl_interfaces/msg/Log",
}
# offered transient local, depth 1: a late subscriber still gets them (the bag's QoS, the live latch)
LATCHED = ("/map", "/costmap", "/scene", "/labels")
CLOCK_TOPIC, CLOCK_TYPE = "/clock", "rosgraph_msgs/msg/Clock"  # a stream's, not a recording's
OCCUPIED, FREE = 100, 0  # OccupancyGrid cell values [0, 100]
INSCRIBED = 99  # the costmap's inflation band: free of furniture, but the robot's centre may not go there
LOG_INFO = 20  # rcl_interfaces/msg/Log INFO


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by `yaw` [rad] about z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def ns(t: float) -> int:
    """Simulation time [s] -> the stamp's nanoseconds (never negative)."""
    return max(0, int(round(t * 1e9)))


def stamp(t: float) -> dict:
    n = ns(t)
    return {"sec": n // 1_000_000_000, "nanosec": n % 1_000_000_000}


def header(t: float, frame: str) -> dict:
    return {"stamp": stamp(t), "frame_id": frame}


def pose(x: float, y: float, z: float = 0.0, q=(0.0, 0.0, 0.0, 1.0)) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}


def twist(v: float, w: float) -> dict:
    return {"linear": {"x": float(v), "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(w)}}


def string(obj) -> dict:
    return {"data": obj if isinstance(obj, str) else json.dumps(obj, ensure_ascii=False)}


def clock_msg(t: float) -> dict:
    return {"clock": stamp(t)}


# --- the map and the plans ---------------------------------------------------------------------

def _grid(t: float, grid: OccupancyGrid, data) -> dict:
    rows, cols = grid.shape
    return {"header": header(t, MAP_FRAME),
            "info": {"map_load_time": stamp(t), "resolution": float(grid.resolution), "width": cols,
                     "height": rows, "origin": pose(grid.origin[0], grid.origin[1])},
            "data": np.asarray(data, dtype=np.int8).ravel().tolist()}


def grid_msg(t: float, grid: OccupancyGrid) -> dict:
    """The inflated grid: row-major from cell (0, 0) at `origin`, rows along y, 100 occupied, 0 free."""
    return _grid(t, grid, np.where(grid.cells == 1, OCCUPIED, FREE))


def costmap_msg(t: float, grid: OccupancyGrid) -> dict:
    """The same grid as a costmap layer: furniture and walls 100, their inflation 99, free 0."""
    lethal = getattr(grid, "lethal", None)
    lethal = grid.cells if lethal is None else lethal
    return _grid(t, grid, np.where(lethal == 1, OCCUPIED, np.where(grid.cells == 1, INSCRIBED, FREE)))


def map_msgs(t: float, grid: OccupancyGrid) -> list[tuple[str, dict]]:
    return [("/map", grid_msg(t, grid)), ("/costmap", costmap_msg(t, grid))]


def path_msg(t: float, points) -> dict:
    """Each pose faces the next point (the last one keeps the heading before it)."""
    poses, yaw = [], 0.0
    for k, (x, y) in enumerate(points):
        if k + 1 < len(points) and tuple(points[k + 1]) != (x, y):
            yaw = math.atan2(points[k + 1][1] - y, points[k + 1][0] - x)
        poses.append({"header": header(t, MAP_FRAME), "pose": pose(x, y, q=yaw_quat(yaw))})
    return {"header": header(t, MAP_FRAME), "poses": poses}


def plan_msgs(t: float, astar, shortened, goal) -> list[tuple[str, dict]]:
    return [("/plan", path_msg(t, astar)), ("/plan_shortened", path_msg(t, shortened)),
            ("/goal_pose", {"header": header(t, MAP_FRAME), "pose": pose(*goal[:2])})]


# --- the robot ---------------------------------------------------------------------------------

def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _transform(t: float, parent: str, child: str, x: float, y: float, q) -> dict:
    return {"header": header(t, parent), "child_frame_id": child,
            "transform": {"translation": {"x": float(x), "y": float(y), "z": 0.0},
                          "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}}


def pose_msgs(sample, prev=None, goal=None) -> list[tuple[str, dict]]:
    """/odom and /tf of one pose sample (t, x, y, yaw, quaternion), the twist (in base_link) from the
    change since `prev`; with a `goal` (x, y), the distance to it on /goal_distance."""
    t, x, y, yaw, q = sample
    v = w = 0.0
    if prev is not None and t > prev[0]:
        dt = t - prev[0]
        v = ((x - prev[1]) * math.cos(yaw) + (y - prev[2]) * math.sin(yaw)) / dt
        w = _wrap(yaw - prev[3]) / dt
    odom = {"header": header(t, ODOM_FRAME), "child_frame_id": BASE_FRAME,
            "pose": {"pose": pose(x, y, q=q), "covariance": [0.0] * 36},
            "twist": {"twist": twist(v, w), "covariance": [0.0] * 36}}
    tf = {"transforms": [_transform(t, MAP_FRAME, ODOM_FRAME, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0)),
                         _transform(t, ODOM_FRAME, BASE_FRAME, x, y, q)]}
    out = [("/odom", odom), ("/tf", tf)]
    if goal is not None:
        out.append(("/goal_distance", {"data": float(math.dist((x, y), goal[:2]))}))
    return out


def cmd_msgs(v: float, w: float) -> list[tuple[str, dict]]:
    return [("/cmd_vel", twist(v, w))]


def contact_msgs(name: str, x: float, y: float) -> list[tuple[str, dict]]:
    return [("/collisions", string({"object": name, "x": round(x, 4), "y": round(y, 4)}))]


# --- the room ----------------------------------------------------------------------------------

def _marker(hdr, ns_, k, kind, pose_, scale, rgba, text="") -> dict:
    return {"header": hdr, "ns": ns_, "id": k, "type": kind, "action": 0, "pose": pose_,
            "scale": {"x": float(scale[0]), "y": float(scale[1]), "z": float(scale[2])},
            "color": {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]},
            "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False, "text": text}


def _label(hdr, k, o) -> dict:
    return _marker(hdr, "labels", k, 9, pose(o.centre[0], o.centre[1], o.size[2] + 0.2), (0, 0, 0.18),
                   (1.0, 1.0, 1.0, 1.0), o.name)  # TEXT_VIEW_FACING


def scene_markers(t: float, scene: Scene) -> dict:
    """Walls and furniture as boxes and cylinders, each object's name as text above it."""
    markers = []
    hdr = header(t, MAP_FRAME)
    th, h = scene.wall_thickness, scene.wall_height
    w2, d2 = scene.width / 2, scene.depth / 2
    walls = [((0, d2 + th / 2), (scene.width + 2 * th, th)), ((0, -d2 - th / 2), (scene.width + 2 * th, th)),
             ((w2 + th / 2, 0), (th, scene.depth + 2 * th)), ((-w2 - th / 2, 0), (th, scene.depth + 2 * th))]
    walls += [(w.centre, w.size[:2]) for w in scene.walls]  # a home's interior walls
    for k, ((cx, cy), (sx, sy)) in enumerate(walls):
        markers.append(_marker(hdr, "walls", k, 1, pose(cx, cy, h / 2), (sx, sy, h), (0.85, 0.83, 0.8, 1.0)))
    for k, o in enumerate(scene.objects):
        kind = 3 if o.shape == "cylinder" else 1  # CYLINDER, CUBE
        q = yaw_quat(math.radians(o.yaw_deg))
        markers.append(_marker(hdr, "furniture", k, kind, pose(o.centre[0], o.centre[1], o.size[2] / 2, q), o.size,
                               (*o.colour, 1.0)))
        markers.append(_label(hdr, k, o))
    return {"markers": markers}


def label_markers(t: float, scene: Scene) -> dict:
    """The object labels alone: a layer a viewer can show over the map without the furniture."""
    hdr = header(t, MAP_FRAME)
    return {"markers": [_label(hdr, k, o) for k, o in enumerate(scene.objects)]}


def scene_msgs(t: float, scene: Scene) -> list[tuple[str, dict]]:
    return [("/scene", scene_markers(t, scene)), ("/labels", label_markers(t, scene))]


# --- the agent ---------------------------------------------------------------------------------

def step_dict(instruction_no: int, st) -> dict:
    """What /agent/steps says of an `agent.loop.Step`: thinking, tool call, observation, raw output."""
    call = st.call or {}
    return {"instruction_no": instruction_no, "index": st.index, "thinking": call.get("thinking"),
            "tool": call.get("tool"), "args": call.get("args"), "observation": st.observation,
            "error": st.error, "raw": st.raw}


def agent_msgs(t: float, topic: str, data: dict) -> list[tuple[str, dict]]:
    """An instruction or a step as JSON text; a step's thinking line also as a log message."""
    out = [(topic, string(data))]
    if topic == "/agent/steps" and (data.get("thinking") or data.get("tool")):
        line = " ".join(str(data.get("thinking") or "").split())
        call = f"{data.get('tool')}({json.dumps(data.get('args') or {}, ensure_ascii=False)})" if data.get("tool") else ""
        out.append(("/agent/log", {"stamp": stamp(t), "level": LOG_INFO, "name": "agent",
                                   "msg": " -> ".join(p for p in (line, call) if p),
                                   "file": "", "function": str(data.get("tool") or ""),
                                   "line": int(data.get("index") or 0)}))
    return out
