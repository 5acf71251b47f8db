"""Typed message records: all the rest of reachcast sees of a recording. Times are int64 ns."""

from __future__ import annotations

from typing import NamedTuple


class RawMessage(NamedTuple):
    """One message as stored: topic, ROS 2 style type name, integer ns times, serialized bytes."""

    topic: str
    msgtype: str  # e.g. "sensor_msgs/msg/CompressedImage" (ROS 1 names are normalised to this)
    encoding: str  # "cdr", "ros1", "json"
    log_time: int  # integer nanoseconds since the Unix epoch
    publish_time: int  # integer nanoseconds
    sequence: int
    data: bytes


class CompressedImage(NamedTuple):
    """sensor_msgs/msg/CompressedImage."""

    stamp: int  # header stamp, integer ns
    log_time: int  # integer ns
    frame_id: str
    format: str  # "jpeg", "png", ...
    data: bytes


class Image(NamedTuple):
    """sensor_msgs/msg/Image."""

    stamp: int
    log_time: int
    frame_id: str
    height: int
    width: int
    encoding: str  # "rgb8", "bgr8", "mono8", ...
    is_bigendian: int
    step: int  # bytes per row
    data: bytes


class CameraInfo(NamedTuple):
    """sensor_msgs/msg/CameraInfo: intrinsics in pixels."""

    stamp: int
    log_time: int
    frame_id: str
    height: int
    width: int
    distortion_model: str
    d: tuple[float, ...]
    k: tuple[float, ...]  # 3x3 row-major
    r: tuple[float, ...]
    p: tuple[float, ...]  # 3x4 row-major


class JointState(NamedTuple):
    """sensor_msgs/msg/JointState: positions in radians (revolute joints)."""

    stamp: int
    log_time: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class Text(NamedTuple):
    """std_msgs/msg/String (glove JSON frames, trial events); stamp is the log time."""

    stamp: int
    log_time: int
    data: str


class Transform(NamedTuple):
    """geometry_msgs/msg/TransformStamped: child frame pose in parent, metres, quaternion xyzw."""

    stamp: int
    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # x, y, z, w


class TFMessage(NamedTuple):
    """tf2_msgs/msg/TFMessage."""

    stamp: int  # log time, integer ns
    log_time: int
    transforms: tuple[Transform, ...]


Record = CompressedImage | Image | CameraInfo | JointState | Text | TFMessage
