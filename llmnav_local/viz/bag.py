"""A run as a ROS 2 bag: an MCAP file with standard message types and their schemas, in a rosbag2
folder (the `.mcap` and a `metadata.yaml`), so RViz, Foxglove, `ros2 bag info` and `ros2 bag play`
open it without this package.

    rec = RunRecorder(scene, nav.world)  # viz.recorder: each World.step -> /odom, /tf, /cmd_vel, /collisions
    res = nav.go(target)
    rec.add_nav_result(res, nav.grid)    # the start pose, /map, /plan, /plan_shortened, /goal_pose
    write_bag(rec, "runs/navigate_kitchen_fridge")

Topics (`viz.messages.TOPICS`): /map (nav_msgs/OccupancyGrid, latched: transient local), /costmap (the
same grid as a costmap layer: furniture 100, its inflation 99, latched), /scene (the furniture as
visualization_msgs/MarkerArray, latched), /labels (the object names alone, latched), /plan and /plan_shortened (nav_msgs/Path), /goal_pose
(geometry_msgs/PoseStamped), /odom (nav_msgs/Odometry, ground truth, at the control rate),
/goal_distance (std_msgs/Float64: from each /odom pose to the latest goal), /tf
(map -> odom, identity, and odom -> base_link), /cmd_vel (geometry_msgs/Twist, the wheel command as
v and yaw rate), /collisions (std_msgs/String, JSON: each new contact), /agent/instruction and
/agent/steps (std_msgs/String, JSON: the instruction with the agent's settings; every step's
thinking, tool call, observation and raw model output), /agent/log (rcl_interfaces/Log: each step's
thinking line and call). Stamps are simulation time [s] from the
start of the recording; the map frame is the scene's coordinates.

`mcap` and `mcap-ros2-support` (the `ros` extra) write it; `bag_support()` says whether they are there.
"""
from __future__ import annotations

import json
import textwrap
from pathlib import Path

from llmnav_local.viz.messages import (LATCHED, TOPICS, agent_msgs, cmd_msgs, contact_msgs, map_msgs, ns,
                                       plan_msgs, pose_msgs, scene_msgs)
from llmnav_local.viz.recorder import RunRecorder
from llmnav_local.viz.ros_msgs import schema_text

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


def cdr_encoder(msgtype: str):
    """msg dict -> CDR bytes for `msgtype`, from the schema the bag embeds (the bag and live both use it)."""
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(msgtype, schema_text(msgtype))[msgtype]


def messages(rec: RunRecorder) -> list[tuple[float, str, dict]]:
    """Every message of the recording as (t, topic, message), in time order (a stable sort: at one
    time, the order they were made in). The live stream sends the same ones as they happen."""
    out: list[tuple[float, str, dict]] = [(0.0, topic, m) for topic, m in scene_msgs(0.0, rec.scene)]
    for t, grid in rec.maps:
        out += [(t, topic, m) for topic, m in map_msgs(t, grid)]
    plans = sorted(rec.plans, key=lambda p: p[0])
    for t, astar, short, goal, _label in plans:
        out += [(t, topic, m) for topic, m in plan_msgs(t, astar, short, goal)]
    prev, k, goal = None, 0, None
    for sample in sorted(rec.odom, key=lambda s: s[0]):
        while k < len(plans) and plans[k][0] <= sample[0]:  # the goal of the latest plan made by then
            goal, k = plans[k][3], k + 1
        out += [(sample[0], topic, m) for topic, m in pose_msgs(sample, prev, goal)]
        prev = sample
    for t, v, w in rec.cmd:
        out += [(t, topic, m) for topic, m in cmd_msgs(v, w)]
    for t, name, x, y in rec.contacts:
        out += [(t, topic, m) for topic, m in contact_msgs(name, x, y)]
    for t, topic, data in rec.agent:
        out += [(t, tp, m) for tp, m in agent_msgs(t, topic, data)]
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
                encoders[msgtype] = cdr_encoder(msgtype)
            channels[topic] = w.register_channel(topic, MessageEncoding.CDR, schemas[msgtype],
                                                 {"offered_qos_profiles": qos_yaml(topic), "topic_type_hash": ""})
        for t, topic, msg in msgs:
            n = ns(t)
            counts[topic] += 1
            w.add_message(channels[topic], log_time=n, data=encoders[TOPICS[topic]](msg), publish_time=n,
                          sequence=counts[topic])
        start, end = (ns(msgs[0][0]), ns(msgs[-1][0])) if msgs else (0, 0)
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


def read_raw(path: str | Path):
    """Every message of a bag's `.mcap` in log-time order, undecoded: (log time [ns], topic, message
    type, schema text, CDR bytes) each, for playing it back as it was written."""
    from mcap.reader import make_reader

    with Path(path).open("rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
            yield (msg.log_time, channel.topic, schema.name if schema else "",
                   schema.data.decode() if schema else "", msg.data)


def read_topics(path: str | Path) -> dict[str, tuple[str, str]]:
    """A bag's `.mcap` topics as {topic: (message type, schema text)}, from its summary."""
    from mcap.reader import make_reader

    with Path(path).open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        return {}
    out = {}
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = (schema.name, schema.data.decode()) if schema else ("", "")
    return out
