"""Write MCAP recordings (profile "ros2") holding real ROS 2 CDR messages built from records."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

from stages.core.errors import RecordingError
from stages.io.msgdefs import msgdef
from stages.io.records import (
    CameraInfo,
    CompressedImage,
    Image,
    JointState,
    Record,
    Text,
    TFMessage,
)

LIBRARY = "reachcast"  # fixed, so the bytes do not depend on library versions
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_NS = 1_000_000_000


def _time(stamp: int) -> dict[str, int]:
    """Split integer ns into builtin_interfaces/Time {sec, nanosec}."""
    sec, nanosec = divmod(int(stamp), _NS)
    return {"sec": sec, "nanosec": nanosec}


def _header(stamp: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": _time(stamp), "frame_id": frame_id}


def _compressed_image(r: CompressedImage) -> dict[str, Any]:
    return {"header": _header(r.stamp, r.frame_id), "format": r.format, "data": bytes(r.data)}


def _image(r: Image) -> dict[str, Any]:
    return {
        "header": _header(r.stamp, r.frame_id),
        "height": r.height,
        "width": r.width,
        "encoding": r.encoding,
        "is_bigendian": r.is_bigendian,
        "step": r.step,
        "data": bytes(r.data),
    }


def _camera_info(r: CameraInfo) -> dict[str, Any]:
    return {
        "header": _header(r.stamp, r.frame_id),
        "height": r.height,
        "width": r.width,
        "distortion_model": r.distortion_model,
        "d": [float(v) for v in r.d],
        "k": [float(v) for v in r.k],
        "r": [float(v) for v in r.r],
        "p": [float(v) for v in r.p],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def _joint_state(r: JointState) -> dict[str, Any]:
    return {
        "header": _header(r.stamp, ""),
        "name": list(r.name),
        "position": [float(v) for v in r.position],
        "velocity": [float(v) for v in r.velocity],
        "effort": [float(v) for v in r.effort],
    }


def _text(r: Text) -> dict[str, Any]:
    return {"data": r.data}


def _tf_message(r: TFMessage) -> dict[str, Any]:
    return {
        "transforms": [
            {
                "header": _header(t.stamp, t.parent),
                "child_frame_id": t.child,
                "transform": {
                    "translation": dict(zip("xyz", map(float, t.translation), strict=True)),
                    "rotation": dict(zip("xyzw", map(float, t.rotation), strict=True)),
                },
            }
            for t in r.transforms
        ]
    }


# record class -> (ROS 2 type name, record -> message dict)
_TYPES: dict[type, tuple[str, Callable[[Any], dict[str, Any]]]] = {
    CompressedImage: ("sensor_msgs/msg/CompressedImage", _compressed_image),
    Image: ("sensor_msgs/msg/Image", _image),
    CameraInfo: ("sensor_msgs/msg/CameraInfo", _camera_info),
    JointState: ("sensor_msgs/msg/JointState", _joint_state),
    Text: ("std_msgs/msg/String", _text),
    TFMessage: ("tf2_msgs/msg/TFMessage", _tf_message),
}


def ros2_type(record: Record) -> str:
    """Return the ROS 2 type name a record is written as."""
    try:
        return _TYPES[type(record)][0]
    except KeyError:
        raise TypeError(f"not a writable record: {type(record).__name__}") from None


class RecordingWriter:
    """Stream records into an MCAP file; same calls give the same bytes."""

    def __init__(
        self, path: str | Path, *, chunk_size: int = 1 << 20, compression: str = "zstd"
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}: {compression!r}")
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        except OSError as err:
            raise RecordingError(self.path, f"cannot create file: {err.strerror}") from err
        self._mcap = McapWriter(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}  # schema name -> schema id
        self._encoders: dict[str, Callable[[Any], bytes]] = {}  # ROS 2 type -> CDR encoder
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type)
        self._sequence: dict[str, int] = {}  # topic -> next sequence number
        self._closed = False

    def _ros2_channel(self, topic: str, msgtype: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msgtype:
                raise ValueError(f"topic {topic} already carries {known[1]}, not {msgtype}")
            return known[0]
        if msgtype not in self._schemas:
            text = msgdef(msgtype)
            self._schemas[msgtype] = self._mcap.register_schema(
                msgtype, "ros2msg", text.encode()
            )
            self._encoders[msgtype] = serialize_dynamic(msgtype, text)[msgtype]
        cid = self._mcap.register_channel(topic, "cdr", self._schemas[msgtype])
        self._channels[topic] = (cid, msgtype)
        return cid

    def _add(self, topic: str, cid: int, log_time: int, data: bytes) -> None:
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._mcap.add_message(
            channel_id=cid, log_time=log_time, publish_time=log_time, sequence=seq, data=data
        )

    def write(self, topic: str, record: Record, *, log_time: int | None = None) -> None:
        """Write one record as its ROS 2 type; log_time (int ns) defaults to record.log_time."""
        msgtype, to_dict = _TYPES.get(type(record), (None, None))
        if msgtype is None or to_dict is None:
            raise TypeError(f"not a writable record: {type(record).__name__}")
        cid = self._ros2_channel(topic, msgtype)
        data = self._encoders[msgtype](to_dict(record))
        self._add(topic, cid, int(record.log_time if log_time is None else log_time), data)

    def write_json(
        self, topic: str, obj_bytes: bytes, *, log_time: int, schema_name: str = "json"
    ) -> None:
        """Write one JSON-encoded message (message_encoding "json"); log_time in int ns."""
        known = self._channels.get(topic)
        if known is None:
            key = "json:" + schema_name
            if key not in self._schemas:
                self._schemas[key] = self._mcap.register_schema(schema_name, "jsonschema", b"{}")
            known = (self._mcap.register_channel(topic, "json", self._schemas[key]), key)
            self._channels[topic] = known
        elif not known[1].startswith("json:"):
            raise ValueError(f"topic {topic} already carries {known[1]}, not JSON")
        self._add(topic, known[0], int(log_time), bytes(obj_bytes))

    def close(self) -> None:
        """Write the summary and close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
