"""Foxglove messages (foxglove-schemas-protobuf) and a deterministic MCAP writer for them.

Times are integer ns since the Unix epoch; positions metres; rotations as (x, y, z, w) quaternions.
Why this package and not foxglove-sdk 0.30.3 (measured on one reach session's 1,198 frames, each
with an ImageAnnotations and 2 FrameTransforms, quiet 2-core machine): 33.3 MB in 0.53 s (0.13 MB,
0.31 s without frames) against the SDK's 33.3 MB in 0.21-0.28 s (0.13 MB, 0.09-0.12 s); a fraction
of a second beside the vision work of `reachcast annotate`, in pure Python through the pinned mcap
writer (a fixed library string), with the decoder the tests read files back with.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from stages.core import geometry

LIBRARY = "reachcast annotate"  # fixed: the file's bytes depend on its inputs only
INFO, WARNING = Log.INFO, Log.WARNING
# re-exported for the callers that build these messages themselves
__all__ = ["CompressedImage", "PointsAnnotation", "RawImage", "SceneUpdate"]

def stamp(t_ns: int) -> Timestamp:
    """Return a protobuf Timestamp of integer ns."""
    return Timestamp(seconds=int(t_ns) // 1_000_000_000, nanos=int(t_ns) % 1_000_000_000)


def colour(r: float, g: float, b: float, a: float = 1.0) -> Color:
    """Return a foxglove Color, components 0..1."""
    return Color(r=r, g=g, b=b, a=a)


def transform(t_ns: int, parent: str, child: str, m: np.ndarray) -> FrameTransform:
    """Return the FrameTransform of child in parent from a 4x4 matrix (metres)."""
    q = geometry.matrix_to_quat(m[:3, :3])
    x, y, z = (float(v) for v in m[:3, 3])
    return FrameTransform(
        timestamp=stamp(t_ns), parent_frame_id=parent, child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )  # fmt: skip


def polygon(
    t_ns: int, pts: np.ndarray, rgba: Color, *, kind: Any = PointsAnnotation.LINE_LOOP,
    thickness: float = 2.0,
) -> PointsAnnotation:  # fmt: skip
    """Return a PointsAnnotation through image points (N, 2) px."""
    return PointsAnnotation(
        timestamp=stamp(t_ns), type=kind, outline_color=rgba, thickness=thickness,
        points=[Point2(x=float(x), y=float(y)) for x, y in pts],
    )  # fmt: skip


def label(t_ns: int, xy: Sequence[float], text: str, rgba: Color) -> TextAnnotation:
    """Return a TextAnnotation at image point xy px."""
    return TextAnnotation(
        timestamp=stamp(t_ns), position=Point2(x=float(xy[0]), y=float(xy[1])), text=text,
        font_size=16.0, text_color=rgba, background_color=colour(0, 0, 0, 0.5),
    )  # fmt: skip


def image_annotations(
    points: Sequence[PointsAnnotation] = (), texts: Sequence[TextAnnotation] = ()
) -> ImageAnnotations:
    """Return one ImageAnnotations message (empty clears the overlay of that frame)."""
    return ImageAnnotations(points=list(points), texts=list(texts))


def sphere(xyz: Sequence[float], size_m: float, rgba: Color) -> SpherePrimitive:
    """Return a sphere of diameter size_m at xyz metres."""
    return SpherePrimitive(
        pose=Pose(position=Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                  orientation=Quaternion(w=1.0)),
        size=Vector3(x=size_m, y=size_m, z=size_m), color=rgba,
    )  # fmt: skip


def line(xyz: np.ndarray, rgba: Color, thickness_m: float = 0.004) -> LinePrimitive:
    """Return a line strip through points (N, 3) metres."""
    return LinePrimitive(
        type=LinePrimitive.LINE_STRIP, pose=Pose(orientation=Quaternion(w=1.0)),
        thickness=thickness_m, color=rgba,
        points=[Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in xyz],
    )  # fmt: skip


def entity(
    t_ns: int, frame: str, ident: str, spheres: Sequence[SpherePrimitive],
    lines: Sequence[LinePrimitive], meta: dict[str, str],
) -> SceneEntity:  # fmt: skip
    """Return a SceneEntity (it replaces any earlier entity with the same id)."""
    e = SceneEntity(timestamp=stamp(t_ns), frame_id=frame, id=ident, spheres=list(spheres),
                    lines=list(lines))  # fmt: skip
    for k, v in sorted(meta.items()):
        e.metadata.add(key=k, value=v)
    return e


def log(t_ns: int, level: Any, name: str, message: str) -> Log:
    """Return a foxglove Log line."""
    return Log(timestamp=stamp(t_ns), level=level, name=name, message=message)


class FoxgloveWriter:
    """Write protobuf and JSON channels to one MCAP; channels in first-use order."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1 << 20) -> None:
        self._w = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=LIBRARY)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}

    def _channel(self, topic: str, schema: str, make: Any, encoding: str) -> int:
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = make()
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding=encoding, schema_id=self._schemas[schema]
            )
        return self._channels[topic]

    def proto(self, topic: str, t_ns: int, msg: Any) -> None:
        """Write one protobuf message at log time t_ns."""
        name = type(msg).DESCRIPTOR.full_name
        cid = self._channel(topic, name, lambda: register_schema(self._w, type(msg)), "protobuf")
        data = msg.SerializeToString(deterministic=True)
        self._w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data)

    def json(self, topic: str, t_ns: int, doc: dict[str, Any], name: str,
             schema: dict[str, Any]) -> None:  # fmt: skip
        """Write one JSON message (keys sorted) on a channel with a JSON schema."""
        text = json.dumps(schema, sort_keys=True).encode()

        def make() -> int:
            return self._w.register_schema(name=name, encoding="jsonschema", data=text)

        cid = self._channel(topic, name, make, "json")
        data = json.dumps(doc, sort_keys=True, allow_nan=False).encode()
        self._w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data)

    def finish(self) -> None:
        """Write the summary and footer."""
        self._w.finish()


def open_writer(path: Path) -> tuple[BinaryIO, FoxgloveWriter]:
    """Open `path` for writing; return (file, writer): close the file after finish()."""
    f = path.open("wb")
    return f, FoxgloveWriter(f)
