"""ROS 2 message definitions the run bags use, as `.msg` text (ROS 2 Jazzy; the wire layout of every
type here is the same from Humble on), and the `ros2msg` schema text a bag embeds for each.

A bag carries its own schemas, so RViz, Foxglove and `ros2 bag play` decode it without this
package: `schema_text("nav_msgs/msg/Path")` is the Path definition followed by each type it uses,
depth first, in the layout rosbag2 writes:

    std_msgs/Header header
    geometry_msgs/PoseStamped[] poses
    ================================================================================
    MSG: std_msgs/Header
    ...
"""
from __future__ import annotations

import re

SEPARATOR = "=" * 80

# Comments and default values left out; constants kept (they are part of the type, not its layout).
MSG_DEFS = {
    "builtin_interfaces/msg/Duration": """\
int32 sec
uint32 nanosec
""",
    "builtin_interfaces/msg/Time": """\
int32 sec
uint32 nanosec
""",
    "geometry_msgs/msg/Point": """\
float64 x
float64 y
float64 z
""",
    "geometry_msgs/msg/Pose": """\
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
""",
    "geometry_msgs/msg/PoseStamped": """\
std_msgs/Header header
geometry_msgs/Pose pose
""",
    "geometry_msgs/msg/PoseWithCovariance": """\
geometry_msgs/Pose pose
float64[36] covariance
""",
    "geometry_msgs/msg/Quaternion": """\
float64 x
float64 y
float64 z
float64 w
""",
    "geometry_msgs/msg/Transform": """\
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
""",
    "geometry_msgs/msg/TransformStamped": """\
std_msgs/Header header
string child_frame_id
geometry_msgs/Transform transform
""",
    "geometry_msgs/msg/Twist": """\
geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
""",
    "geometry_msgs/msg/TwistWithCovariance": """\
geometry_msgs/Twist twist
float64[36] covariance
""",
    "geometry_msgs/msg/Vector3": """\
float64 x
float64 y
float64 z
""",
    "nav_msgs/msg/MapMetaData": """\
builtin_interfaces/Time map_load_time
float32 resolution
uint32 width
uint32 height
geometry_msgs/Pose origin
""",
    "nav_msgs/msg/OccupancyGrid": """\
std_msgs/Header header
nav_msgs/MapMetaData info
int8[] data
""",
    "nav_msgs/msg/Odometry": """\
std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
""",
    "nav_msgs/msg/Path": """\
std_msgs/Header header
geometry_msgs/PoseStamped[] poses
""",
    # `byte` constants in the .msg file, written uint8 as rosbags' copy of it does (the same one-byte layout)
    "rcl_interfaces/msg/Log": """\
uint8 DEBUG=10
uint8 INFO=20
uint8 WARN=30
uint8 ERROR=40
uint8 FATAL=50
builtin_interfaces/Time stamp
uint8 level
string name
string msg
string file
string function
uint32 line
""",
    "rosgraph_msgs/msg/Clock": """\
builtin_interfaces/Time clock
""",
    "sensor_msgs/msg/CompressedImage": """\
std_msgs/Header header
string format
uint8[] data
""",
    "std_msgs/msg/ColorRGBA": """\
float32 r
float32 g
float32 b
float32 a
""",
    "std_msgs/msg/Float64": """\
float64 data
""",
    "std_msgs/msg/Header": """\
builtin_interfaces/Time stamp
string frame_id
""",
    "std_msgs/msg/String": """\
string data
""",
    "tf2_msgs/msg/TFMessage": """\
geometry_msgs/TransformStamped[] transforms
""",
    "visualization_msgs/msg/Marker": """\
int32 ARROW=0
int32 CUBE=1
int32 SPHERE=2
int32 CYLINDER=3
int32 LINE_STRIP=4
int32 LINE_LIST=5
int32 CUBE_LIST=6
int32 SPHERE_LIST=7
int32 POINTS=8
int32 TEXT_VIEW_FACING=9
int32 MESH_RESOURCE=10
int32 TRIANGLE_LIST=11
int32 ARROW_STRIP=12
int32 ADD=0
int32 MODIFY=0
int32 DELETE=2
int32 DELETEALL=3
std_msgs/Header header
string ns
int32 id
int32 type
int32 action
geometry_msgs/Pose pose
geometry_msgs/Vector3 scale
std_msgs/ColorRGBA color
builtin_interfaces/Duration lifetime
bool frame_locked
geometry_msgs/Point[] points
std_msgs/ColorRGBA[] colors
string texture_resource
sensor_msgs/CompressedImage texture
visualization_msgs/UVCoordinate[] uv_coordinates
string text
string mesh_resource
visualization_msgs/MeshFile mesh_file
bool mesh_use_embedded_materials
""",
    "visualization_msgs/msg/MarkerArray": """\
visualization_msgs/Marker[] markers
""",
    "visualization_msgs/msg/MeshFile": """\
string filename
uint8[] data
""",
    "visualization_msgs/msg/UVCoordinate": """\
float32 u
float32 v
""",
}

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
               "uint32", "int64", "uint64", "string", "wstring"}
_FIELD_RE = re.compile(r"^([A-Za-z0-9_/]+)(?:\[\d*\])?\s+\w+\s*$")


def full_name(name: str) -> str:
    """`geometry_msgs/Pose` -> `geometry_msgs/msg/Pose` (the names fields use -> the registry's)."""
    pkg, _, typ = name.rpartition("/")
    return name if "/msg/" in name else f"{pkg}/msg/{typ}"


def dependencies(msgtype: str) -> list[str]:
    """The message types `msgtype` uses, directly or not, depth first in order of first use."""
    seen: list[str] = []

    def visit(t: str) -> None:
        for line in MSG_DEFS[t].splitlines():
            m = _FIELD_RE.match(line)
            if m is None or m.group(1) in _PRIMITIVES:
                continue  # a constant (`int32 ARROW=0`) or a primitive field
            dep = full_name(m.group(1))
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(msgtype)
    return seen


def schema_text(msgtype: str) -> str:
    """The `ros2msg` schema of `msgtype`: its definition, then each dependency's under `MSG: pkg/Type`."""
    text = MSG_DEFS[msgtype]
    for dep in dependencies(msgtype):
        pkg, _, typ = dep.partition("/msg/")
        text += f"{SEPARATOR}\nMSG: {pkg}/{typ}\n{MSG_DEFS[dep]}"
    return text
