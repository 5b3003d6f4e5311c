"""A run as a ROS 2 bag: an MCAP file with standard message types and their schemas, in a rosbag2
folder (the `.mcap` and a `metadata.yaml`), so RViz, Foxglove, `ros2 bag info` and `ros2 bag play`
open it without this package.

    rec = RunRecorder(scene, nav.world)  # viz.recorder: each World.step -> /odom, /tf, /cmd_vel, /collisions
    res = nav.go(target)
    rec.add_nav_result(res, nav.grid)    # the start pose, /map, /plan, /plan_shortened, /goal_pose
    write_bag(rec, "runs/navigate_kitchen_fridge")

Topics (`TOPICS`): /map (nav_msgs/OccupancyGrid, latched: transient local), /scene (the furniture as
visualization_msgs/MarkerArray, latched), /plan and /plan_shortened (nav_msgs/Path), /goal_pose
(geometry_msgs/PoseStamped), /odom (nav_msgs/Odometry, ground truth, at the control rate), /tf
(map -> odom, identity, and odom -> base_link), /cmd_vel (geometry_msgs/Twist, the wheel command as
v and yaw rate), /collisions (std_msgs/String, JSON: each new contact), /agent/instruction and
/agent/steps (std_msgs/String, JSON: the instruction with the agent's settings; every step's
thinking, tool call, observation and raw model output). Stamps are simulation time [s] from the
start of the recording; the map frame is the scene's coordinates.

`mcap` and `mcap-ros2-support` (the `ros` extra) write it; `bag_support()` says whether they are there.
"""
from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np

from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene
from llmnav_local.viz.recorder import RunRecorder, yaw_quat
from llmnav_local.viz.ros_msgs import schema_text

MAP_FRAME, ODOM_FRAME, BASE_FRAME = "map", "odom", "base_link"
LATCHED = ("/map", "/scene")  # offered transient local, depth 1: a late subscriber still gets them
TOPICS = {
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/scene": "visualization_msgs/msg/MarkerArray",
    "/plan": "nav_msgs/msg/Path",
    "/plan_shortened": "nav_msgs/msg/Path",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/collisions": "std_msgs/msg/String",
    "/agent/instruction": "std_msgs/msg/String",
    "/agent/steps": "std_msgs/msg/String",
}
OCCUPIED, FREE = 100, 0  # OccupancyGrid cell values [0, 100]
INSTALL_HINT = "pip install 'llmnav-local[ros]'"
ROS_DISTRO = "jazzy"  # the message definitions' distro (the same wire layout from humble on)


def bag_support() -> bool:
    """True when the bag writer's libraries (`mcap`, `mcap-ros2-support`) are installed."""
    try:
        import mcap.writer  # noqa: F401
        import mcap_ros2._dynamic  # noqa: F401
    except ImportError:
        return False
    return True


# --- messages (dicts in the field layout of ros_msgs) ----------------------------------------

def _stamp(t: float) -> dict:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _header(t: float, frame: str) -> dict:
    return {"stamp": _stamp(t), "frame_id": frame}


def _pose(x: float, y: float, z: float = 0.0, q=(0.0, 0.0, 0.0, 1.0)) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}


def grid_msg(t: float, grid: OccupancyGrid) -> dict:
    """The inflated grid: row-major from cell (0, 0) at `origin`, rows along y, 100 occupied, 0 free."""
    rows, cols = grid.shape
    data = np.where(grid.cells == 1, OCCUPIED, FREE).astype(np.int8).ravel().tolist()
    return {"header": _header(t, MAP_FRAME),
            "info": {"map_load_time": _stamp(t), "resolution": float(grid.resolution), "width": cols,
                     "height": rows, "origin": _pose(grid.origin[0], grid.origin[1])},
            "data": data}


def path_msg(t: float, points) -> dict:
    """Each pose faces the next point (the last one keeps the heading before it)."""
    poses, yaw = [], 0.0
    for k, (x, y) in enumerate(points):
        if k + 1 < len(points) and tuple(points[k + 1]) != (x, y):
            yaw = math.atan2(points[k + 1][1] - y, points[k + 1][0] - x)
        poses.append({"header": _header(t, MAP_FRAME), "pose": _pose(x, y, q=yaw_quat(yaw))})
    return {"header": _header(t, MAP_FRAME), "poses": poses}


def _transform(t: float, parent: str, child: str, x: float, y: float, q) -> dict:
    return {"header": _header(t, parent), "child_frame_id": child,
            "transform": {"translation": {"x": float(x), "y": float(y), "z": 0.0},
                          "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}}


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def odom_msgs(samples) -> list[tuple]:
    """(t, /odom, /tf) per pose sample; the twist (in base_link) from the change since the last sample."""
    out = []
    prev = None
    for t, x, y, yaw, q in samples:
        v = w = 0.0
        if prev is not None and t > prev[0]:
            dt = t - prev[0]
            v = ((x - prev[1]) * math.cos(yaw) + (y - prev[2]) * math.sin(yaw)) / dt
            w = _wrap(yaw - prev[3]) / dt
        prev = (t, x, y, yaw)
        odom = {"header": _header(t, ODOM_FRAME), "child_frame_id": BASE_FRAME,
                "pose": {"pose": _pose(x, y, q=q), "covariance": [0.0] * 36},
                "twist": {"twist": _twist(v, w), "covariance": [0.0] * 36}}
        tf = {"transforms": [_transform(t, MAP_FRAME, ODOM_FRAME, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0)),
                             _transform(t, ODOM_FRAME, BASE_FRAME, x, y, q)]}
        out.append((t, odom, tf))
    return out


def _twist(v: float, w: float) -> dict:
    return {"linear": {"x": float(v), "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(w)}}


def scene_markers(t: float, scene: Scene) -> dict:
    """Walls and furniture as boxes and cylinders, each object's name as text above it."""
    markers = []
    hdr = _header(t, MAP_FRAME)
    th, h = scene.wall_thickness, scene.wall_height
    w2, d2 = scene.width / 2, scene.depth / 2
    walls = [((0, d2 + th / 2), (scene.width + 2 * th, th)), ((0, -d2 - th / 2), (scene.width + 2 * th, th)),
             ((w2 + th / 2, 0), (th, scene.depth + 2 * th)), ((-w2 - th / 2, 0), (th, scene.depth + 2 * th))]

    def marker(ns, k, kind, pose, scale, rgba, text=""):
        return {"header": hdr, "ns": ns, "id": k, "type": kind, "action": 0, "pose": pose,
                "scale": {"x": float(scale[0]), "y": float(scale[1]), "z": float(scale[2])},
                "color": {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]},
                "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False, "text": text}

    for k, ((cx, cy), (sx, sy)) in enumerate(walls):
        markers.append(marker("walls", k, 1, _pose(cx, cy, h / 2), (sx, sy, h), (0.85, 0.83, 0.8, 1.0)))
    for k, o in enumerate(scene.objects):
        kind = 3 if o.shape == "cylinder" else 1  # CYLINDER, CUBE
        q = yaw_quat(math.radians(o.yaw_deg))
        markers.append(marker("furniture", k, kind, _pose(o.centre[0], o.centre[1], o.size[2] / 2, q), o.size,
                              (*o.colour, 1.0)))
        markers.append(marker("labels", k, 9, _pose(o.centre[0], o.centre[1], o.size[2] + 0.2), (0, 0, 0.18),
                              (1.0, 1.0, 1.0, 1.0), o.name))  # TEXT_VIEW_FACING
    return {"markers": markers}


def _string(obj) -> dict:
    return {"data": obj if isinstance(obj, str) else json.dumps(obj, ensure_ascii=False)}


def messages(rec: RunRecorder) -> list[tuple[float, str, dict]]:
    """Every message of the recording as (t, topic, message), in time order (a stable sort: at one
    time, the order they were made in)."""
    out: list[tuple[float, str, dict]] = [(0.0, "/scene", scene_markers(0.0, rec.scene))]
    for t, grid in rec.maps:
        out.append((t, "/map", grid_msg(t, grid)))
    for t, astar, short, goal, _label in rec.plans:
        out.append((t, "/plan", path_msg(t, astar)))
        out.append((t, "/plan_shortened", path_msg(t, short)))
        out.append((t, "/goal_pose", {"header": _header(t, MAP_FRAME), "pose": _pose(*goal[:2])}))
    for t, odom, tf in odom_msgs(sorted(rec.odom, key=lambda s: s[0])):
        out.append((t, "/odom", odom))
        out.append((t, "/tf", tf))
    for t, v, w in rec.cmd:
        out.append((t, "/cmd_vel", _twist(v, w)))
    for t, name, x, y in rec.contacts:
        out.append((t, "/collisions", _string({"object": name, "x": round(x, 4), "y": round(y, 4)})))
    for t, topic, data in rec.agent:
        out.append((t, topic, _string(data)))
    return sorted(out, key=lambda m: m[0])


# --- the rosbag2 folder ------------------------------------------------------------------------

_QOS_NEVER = {"sec": 9223372036, "nsec": 854775807}  # rmw's "infinite" duration


def qos_yaml(topic: str, indent: str = "") -> str:
    """The offered QoS profile of a topic as rosbag2 writes it (a YAML list of one profile)."""
    latched = topic in LATCHED
    lines = ["- history: keep_last", f"  depth: {1 if latched else 10}", "  reliability: reliable",
             f"  durability: {'transient_local' if latched else 'volatile'}"]
    for key in ("deadline", "lifespan"):
        lines += [f"  {key}:", f"    sec: {_QOS_NEVER['sec']}", f"    nsec: {_QOS_NEVER['nsec']}"]
    lines += ["  liveliness: automatic", "  liveliness_lease_duration:", f"    sec: {_QOS_NEVER['sec']}",
              f"    nsec: {_QOS_NEVER['nsec']}", "  avoid_ros_namespace_conventions: false"]
    return "\n".join(indent + line for line in lines)


def metadata_yaml(file_name: str, counts: dict[str, int], start_ns: int, end_ns: int) -> str:
    """rosbag2's `metadata.yaml` (version 9, storage mcap) for one file."""
    total = sum(counts.values())
    duration = max(0, end_ns - start_ns)
    out = ["rosbag2_bagfile_information:", "  version: 9", "  storage_identifier: mcap",
           "  duration:", f"    nanoseconds: {duration}", "  starting_time:",
           f"    nanoseconds_since_epoch: {start_ns}", f"  message_count: {total}", "  topics_with_message_count:"]
    for topic, n in counts.items():
        out += ["    - topic_metadata:", f"        name: {topic}", f"        type: {TOPICS[topic]}",
                "        serialization_format: cdr", "        offered_qos_profiles:",
                qos_yaml(topic, " " * 10), '        type_description_hash: ""', f"      message_count: {n}"]
    out += ['  compression_format: ""', '  compression_mode: ""', "  relative_file_paths:", f"    - {file_name}",
            "  files:", f"    - path: {file_name}", "      starting_time:",
            f"        nanoseconds_since_epoch: {start_ns}", "      duration:", f"        nanoseconds: {duration}",
            f"      message_count: {total}", "  custom_data: ~", f"  ros_distro: {ROS_DISTRO}"]
    return "\n".join(out) + "\n"


def write_bag(rec: RunRecorder, folder: str | Path) -> Path:
    """Write the recording as the rosbag2 folder `folder` (`<name>.mcap` and `metadata.yaml`); returns it."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=False)
    path = folder / f"{folder.name}.mcap"
    msgs = messages(rec)
    used = [t for t in TOPICS if any(m[1] == t for m in msgs)]
    counts = {t: 0 for t in used}
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="llmnav-local")
        schemas, channels, encoders = {}, {}, {}
        for topic in used:
            msgtype = TOPICS[topic]
            if msgtype not in schemas:
                text = schema_text(msgtype)
                schemas[msgtype] = w.register_schema(msgtype, SchemaEncoding.ROS2, text.encode())
                encoders[msgtype] = serialize_dynamic(msgtype, text)[msgtype]
            channels[topic] = w.register_channel(topic, MessageEncoding.CDR, schemas[msgtype],
                                                 {"offered_qos_profiles": qos_yaml(topic), "topic_type_hash": ""})
        for t, topic, msg in msgs:
            ns = _ns(t)
            counts[topic] += 1
            w.add_message(channels[topic], log_time=ns, data=encoders[TOPICS[topic]](msg), publish_time=ns,
                          sequence=counts[topic])
        start, end = (_ns(msgs[0][0]), _ns(msgs[-1][0])) if msgs else (0, 0)
        meta = metadata_yaml(path.name, counts, start, end)
        # as rosbag2 does: the same information inside the file, for readers of the file alone
        w.add_metadata("rosbag2", {"serialized_metadata": textwrap.dedent(meta.split("\n", 1)[1])})
        w.finish()
    (folder / "metadata.yaml").write_text(meta, encoding="utf-8")
    return folder


# --- reading our own bags (replay) ------------------------------------------------------------

def bag_file(path: str | Path) -> Path | None:
    """The `.mcap` of a bag folder or file, or None when `path` is neither."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.mcap"))
        return found[0] if found else None
    return path if path.suffix == ".mcap" and path.is_file() else None


def read_agent_runs(path: str | Path) -> list[tuple[dict, list[dict]]]:
    """The agent's instructions in a bag: (header, steps) each, the steps' dicts as written."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    runs: dict[int, tuple[dict, list[dict]]] = {}
    with Path(path).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _msg, decoded in reader.iter_decoded_messages(
                topics=["/agent/instruction", "/agent/steps"]):
            data = json.loads(decoded.data)
            n = data.pop("instruction_no", 0)
            if channel.topic == "/agent/instruction":
                runs[n] = (data, runs.get(n, ({}, []))[1])
            else:
                runs.setdefault(n, ({}, []))[1].append(data)
    return [runs[n] for n in sorted(runs)]
