"""ROS 2 message definitions for the run recorder, as plain .msg text, and their concatenation for MCAP.

An MCAP file with the `ros2` profile carries, in each Schema record, the type's .msg text followed by the text of
every type it depends on, each once, as a block `====...====\\nMSG: pkg/Type\\n<text>` (the form rosbag2's MCAP
storage writes and Foxglove and mcap-ros2-support read). Foxglove decodes the messages from that text alone;
`ros2 bag play` republishes the CDR bytes with the installed type support, so the fields here must be exactly those
of the released types: they are the field and constant lines of the Humble/Jazzy .msg files, with the comment
lines left out (comments change neither the CDR layout nor the RIHS01 type hash).

Sources, by repository (package/msg/File.msg):
- ros2/rcl_interfaces: builtin_interfaces/msg/Time.msg, builtin_interfaces/msg/Duration.msg, rcl_interfaces/msg/Log.msg
- ros2/common_interfaces: std_msgs/msg/{Header,String,ColorRGBA}.msg;
  geometry_msgs/msg/{Point,Quaternion,Vector3,Pose,PoseStamped,PoseWithCovariance,Twist,TwistWithCovariance,
  Transform,TransformStamped}.msg; nav_msgs/msg/{Odometry,Path}.msg;
  sensor_msgs/msg/{CompressedImage,Image,CameraInfo,RegionOfInterest}.msg; visualization_msgs/msg/ImageMarker.msg
- ros2/geometry2: tf2_msgs/msg/TFMessage.msg
"""

from __future__ import annotations

import re

# Keyed by "pkg/Type", the name a dependency block carries after "MSG: ".
DEFINITIONS: dict[str, str] = {
    # ros2/rcl_interfaces builtin_interfaces/msg/Time.msg
    "builtin_interfaces/Time": """\
int32 sec
uint32 nanosec
""",
    # ros2/rcl_interfaces builtin_interfaces/msg/Duration.msg
    "builtin_interfaces/Duration": """\
int32 sec
uint32 nanosec
""",
    # ros2/rcl_interfaces rcl_interfaces/msg/Log.msg
    "rcl_interfaces/Log": """\
byte DEBUG=10
byte INFO=20
byte WARN=30
byte ERROR=40
byte FATAL=50

builtin_interfaces/Time stamp
uint8 level
string name
string msg
string file
string function
uint32 line
""",
    # ros2/common_interfaces std_msgs/msg/Header.msg
    "std_msgs/Header": """\
builtin_interfaces/Time stamp
string frame_id
""",
    # ros2/common_interfaces std_msgs/msg/String.msg
    "std_msgs/String": """\
string data
""",
    # ros2/common_interfaces std_msgs/msg/ColorRGBA.msg
    "std_msgs/ColorRGBA": """\
float32 r
float32 g
float32 b
float32 a
""",
    # ros2/common_interfaces geometry_msgs/msg/Point.msg
    "geometry_msgs/Point": """\
float64 x
float64 y
float64 z
""",
    # ros2/common_interfaces geometry_msgs/msg/Quaternion.msg
    "geometry_msgs/Quaternion": """\
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""",
    # ros2/common_interfaces geometry_msgs/msg/Vector3.msg
    "geometry_msgs/Vector3": """\
float64 x
float64 y
float64 z
""",
    # ros2/common_interfaces geometry_msgs/msg/Pose.msg
    "geometry_msgs/Pose": """\
Point position
Quaternion orientation
""",
    # ros2/common_interfaces geometry_msgs/msg/PoseStamped.msg
    "geometry_msgs/PoseStamped": """\
std_msgs/Header header
Pose pose
""",
    # ros2/common_interfaces geometry_msgs/msg/PoseWithCovariance.msg
    "geometry_msgs/PoseWithCovariance": """\
Pose pose
float64[36] covariance
""",
    # ros2/common_interfaces geometry_msgs/msg/Twist.msg
    "geometry_msgs/Twist": """\
Vector3  linear
Vector3  angular
""",
    # ros2/common_interfaces geometry_msgs/msg/TwistWithCovariance.msg
    "geometry_msgs/TwistWithCovariance": """\
Twist twist
float64[36] covariance
""",
    # ros2/common_interfaces geometry_msgs/msg/Transform.msg
    "geometry_msgs/Transform": """\
Vector3 translation
Quaternion rotation
""",
    # ros2/common_interfaces geometry_msgs/msg/TransformStamped.msg
    "geometry_msgs/TransformStamped": """\
std_msgs/Header header
string child_frame_id
Transform transform
""",
    # ros2/common_interfaces nav_msgs/msg/Odometry.msg
    "nav_msgs/Odometry": """\
std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
""",
    # ros2/common_interfaces nav_msgs/msg/Path.msg
    "nav_msgs/Path": """\
std_msgs/Header header
geometry_msgs/PoseStamped[] poses
""",
    # ros2/geometry2 tf2_msgs/msg/TFMessage.msg
    "tf2_msgs/TFMessage": """\
geometry_msgs/TransformStamped[] transforms
""",
    # ros2/common_interfaces sensor_msgs/msg/CompressedImage.msg
    "sensor_msgs/CompressedImage": """\
std_msgs/Header header
string format
uint8[] data
""",
    # ros2/common_interfaces sensor_msgs/msg/Image.msg
    "sensor_msgs/Image": """\
std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""",
    # ros2/common_interfaces sensor_msgs/msg/CameraInfo.msg
    "sensor_msgs/CameraInfo": """\
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
RegionOfInterest roi
""",
    # ros2/common_interfaces sensor_msgs/msg/RegionOfInterest.msg
    "sensor_msgs/RegionOfInterest": """\
uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
""",
    # ros2/common_interfaces visualization_msgs/msg/ImageMarker.msg
    "visualization_msgs/ImageMarker": """\
int32 CIRCLE=0
int32 LINE_STRIP=1
int32 LINE_LIST=2
int32 POLYGON=3
int32 POINTS=4

int32 ADD=0
int32 REMOVE=1

std_msgs/Header header
string ns
int32 id
int32 type
int32 action
geometry_msgs/Point position
float32 scale
std_msgs/ColorRGBA outline_color
uint8 filled
std_msgs/ColorRGBA fill_color
builtin_interfaces/Duration lifetime

geometry_msgs/Point[] points
std_msgs/ColorRGBA[] outline_colors
""",
}

SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "string", "wstring",
})
# The type token that starts a field or constant line, without its array suffix ("Point" in "Point[] points").
_FIELD_TYPE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(?:\[[^\]]*\])?\s+", re.MULTILINE)


def _dependencies(package: str, text: str) -> list[str]:
    found = []
    for token in _FIELD_TYPE.findall(text):
        if token in _PRIMITIVES:
            continue
        name = token if "/" in token else f"{package}/{token}"
        if name not in found:
            found.append(name)
    return found


def full_text(type_name: str) -> str:
    """The concatenated definition of `type_name` ("sensor_msgs/msg/Image" or "sensor_msgs/Image"): its own text,
    then each dependency once, depth first, in the order the fields name them (as rosbag2 writes it)."""
    package, *_, name = type_name.split("/")
    root = f"{package}/{name}"
    seen = {root}

    def append(key: str) -> str:
        text = DEFINITIONS[key]
        for dep in _dependencies(key.split("/")[0], text):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{SEPARATOR}\nMSG: {dep}\n{append(dep)}"
        return text

    return append(root)
