"""ROS 2 message definition texts (the concatenated .msg form MCAP's ros2msg schemas carry)."""

from __future__ import annotations

_SEP = "=" * 80 + "\n"

_BASE: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/String": "string data\n",
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    ),
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    ),
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"
    ),
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
    ),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}

# Dependencies of each top-level type, in the order they are appended to its definition.
_DEPS: dict[str, tuple[str, ...]] = {
    "std_msgs/String": (),
    "sensor_msgs/CompressedImage": ("std_msgs/Header", "builtin_interfaces/Time"),
    "sensor_msgs/Image": ("std_msgs/Header", "builtin_interfaces/Time"),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "sensor_msgs/RegionOfInterest",
    ),
    "sensor_msgs/JointState": ("std_msgs/Header", "builtin_interfaces/Time"),
    "tf2_msgs/TFMessage": (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3",
        "geometry_msgs/Quaternion",
    ),
}


def short_name(msgtype: str) -> str:
    """Return "pkg/Name" for "pkg/msg/Name" (or the name unchanged)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 else msgtype


def msgdef(msgtype: str) -> str:
    """Return the full ROS 2 definition text of a supported type ("pkg/msg/Name" or "pkg/Name")."""
    name = short_name(msgtype)
    if name not in _DEPS:
        raise KeyError(f"no message definition for {msgtype}")
    text = _BASE[name]
    for dep in _DEPS[name]:
        text += _SEP + f"MSG: {dep}\n" + _BASE[dep]
    return text


SUPPORTED = tuple(sorted(f"{n.split('/')[0]}/msg/{n.split('/')[1]}" for n in _DEPS))
