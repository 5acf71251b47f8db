"""RecordingWriter: real ROS 2 CDR, round trip through the reader, deterministic bytes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from stages.io.msgdefs import SUPPORTED, msgdef
from stages.io.reader import open_recording
from stages.io.records import (
    CameraInfo,
    CompressedImage,
    Image,
    JointState,
    Record,
    Text,
    TFMessage,
    Transform,
)
from stages.io.writer import LIBRARY, RecordingWriter, ros2_type, serialize_cdr

STORE = get_typestore(Stores.ROS2_HUMBLE)
S = 1_000_000_000

RECORDS: list[tuple[str, Record]] = [
    ("/camera_a/image/compressed",
     CompressedImage(5 * S + 7, 5 * S + 9, "camera_a_optical", "jpeg",
                     b"\xff\xd8\xff\xe0" + bytes(range(40)) + b"\xff\xd9")),
    ("/camera_b/image", Image(6 * S, 6 * S + 1, "cam_b", 2, 3, "rgb8", 0, 9, bytes(range(18)))),
    ("/camera_a/camera_info",
     CameraInfo(7 * S, 7 * S, "camera_a_optical", 480, 640, "plumb_bob",
                (0.1, -0.2, 0.0, 0.001, 0.0),
                (525.0, 0.0, 320.0, 0.0, 525.0, 240.0, 0.0, 0.0, 1.0),
                (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                (525.0, 0.0, 320.0, 0.0, 0.0, 525.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0))),
    ("/joint_states",
     JointState(8 * S + 1, 8 * S + 2, ("shoulder_pan_joint", "elbow_joint"), (0.5, -1.25),
                (), (3.0, 4.0))),
    ("/joint_states", JointState(-3, 8 * S + 3, (), (), (), ())),  # pre-epoch stamp
    ("/glove/rokoko", Text(9 * S, 9 * S, '{"version": 3, "scene": {"actors": []}} ü')),
    ("/tf_static",
     TFMessage(10 * S, 10 * S, (
         Transform(10 * S, "base_link", "camera_a_optical", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)),
         Transform(11 * S + 5, "base_link", "camera_b_optical", (-1.0, 0.5, 0.25),
                   (0.5, 0.5, 0.5, 0.5)),
     ))),
]


def _write(path: Path, compression: str = "zstd") -> None:
    with RecordingWriter(path, compression=compression, chunk_size=256) as w:
        for topic, rec in RECORDS:
            w.write(topic, rec)
        w.write_json("/trial", b'{"trial": 3, "event": "start"}', log_time=12 * S)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_gives_equal_records(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "r.mcap"
    _write(path, compression)
    with open_recording(path) as rec:
        got = list(rec.decoded())
        assert rec.log_time_ordered
        assert not rec.salvage.damaged
        chans = {c.topic: c for c in rec.channels()}
    assert [r for _, r, _ in got[:-1]] == [r for _, r in RECORDS]
    raw, text, why = got[-1]
    assert (raw.topic, raw.encoding, why) == ("/trial", "json", None)
    assert text == Text(12 * S, 12 * S, '{"trial": 3, "event": "start"}')
    assert [m.sequence for m, _, _ in got if m.topic == "/joint_states"] == [0, 1]
    assert all(m.publish_time == m.log_time for m, _, _ in got)
    assert chans["/joint_states"].count == 2
    assert chans["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
    assert chans["/tf_static"].msgtype == "tf2_msgs/msg/TFMessage"


def test_same_calls_give_same_bytes(tmp_path: Path) -> None:
    _write(tmp_path / "a.mcap")
    _write(tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_payloads_are_the_cdr_rosbags_writes(tmp_path: Path) -> None:
    """Every payload equals rosbags' own CDR serialization of the same message."""
    path = tmp_path / "r.mcap"
    _write(path, "none")
    with open(path, "rb") as f:
        msgs = list(make_reader(f).iter_messages(log_time_order=False))
    cdr = [(s.name, m.data) for s, c, m in msgs if c.message_encoding == "cdr"]
    assert len(cdr) == len(RECORDS)
    for name, data in cdr:
        obj = STORE.deserialize_cdr(data, name)
        assert bytes(STORE.serialize_cdr(obj, name)) == data
    js = STORE.deserialize_cdr(cdr[3][1], "sensor_msgs/msg/JointState")
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (8, 1)
    assert list(js.name) == ["shoulder_pan_joint", "elbow_joint"]
    np.testing.assert_array_equal(js.position, [0.5, -1.25])
    old = STORE.deserialize_cdr(cdr[4][1], "sensor_msgs/msg/JointState").header.stamp
    assert (old.sec, old.nanosec) == (-1, S - 3)


def test_mcap_ros2_decoder_reads_the_file(tmp_path: Path) -> None:
    """The file is valid for mcap's own ROS 2 decoder too (schemas carry full definitions)."""
    path = tmp_path / "r.mcap"
    _write(path)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [(c.topic, s.name) for s, c, m, d in reader.iter_decoded_messages(topics=[
            t for t, _ in RECORDS])]
        assert reader.get_header().profile == "ros2"
    assert topics == [(t, ros2_type(r)) for t, r in RECORDS]


@pytest.mark.parametrize("msgtype", SUPPORTED)
def test_msgdefs_match_the_ros2_store(msgtype: str) -> None:
    """Each definition text parses and has the same fields as rosbags' Humble types."""
    parsed = get_types_from_msg(msgdef(msgtype), msgtype)
    for name, (_consts, fields) in parsed.items():
        ref = STORE.fielddefs[name][1]
        assert [f[0] for f in fields] == [f[0] for f in ref], name


def test_bad_calls_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="compression"):
        RecordingWriter(tmp_path / "x.mcap", compression="bz2")
    with RecordingWriter(tmp_path / "y.mcap") as w:
        w.write("/t", Text(1, 1, "a"))
        with pytest.raises(ValueError, match="already carries"):
            w.write("/t", JointState(1, 1, (), (), (), ()))
        with pytest.raises(TypeError, match="not a writable record"):
            w.write("/t", Transform(1, "a", "b", (0, 0, 0), (0, 0, 0, 1)))  # type: ignore[arg-type]


def _replay_with_mcap_writer(src: Path, dst: Path, compression: str, chunk_size: int) -> None:
    """Write src's schemas, channels and messages again, in file order, with mcap's own Writer."""
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    with open(src, "rb") as f:
        msgs = list(make_reader(f).iter_messages(log_time_order=False))
    with open(dst, "wb") as f:
        w = McapWriter(f, chunk_size=chunk_size, compression=kinds[compression])
        w.start(profile="ros2", library=LIBRARY)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for s, c, m in msgs:
            assert s is not None
            if c.id not in channels:
                if s.id not in schemas:
                    schemas[s.id] = w.register_schema(s.name, s.encoding, s.data)
                channels[c.id] = w.register_channel(c.topic, c.message_encoding, schemas[s.id])
            w.add_message(channels[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()


def _many(n: int) -> list[tuple[str, Record]]:
    """Records of every type on interleaved topics, frame ids of every length mod 8."""
    out: list[tuple[str, Record]] = []
    for i in range(n):
        fid = "f" * (i % 9)
        out += [
            (f"/cam{i % 2}",
             CompressedImage(i * S, i * S + 1, fid, "jpeg", bytes([i % 256]) * (i * 37 % 500))),
            ("/joints", JointState(i * S, i * S + 2, ("a", "bb", "ccc")[: i % 4],
                                   (0.5 * i,) * (i % 4), (), (1.0,) * (i % 4))),
            ("/glove", Text(i * S + 3, i * S + 3, "x" * (i * 13 % 101))),
            (f"/cam{i % 2}_info",
             CameraInfo(i * S, i * S + 4, fid, 480, 640, "plumb_bob" * (i % 2), (0.1,) * (i % 6),
                        (1.0,) * 9, (0.0,) * 9, (2.0,) * 12)),
        ]  # fmt: skip
    return out


@pytest.mark.parametrize(
    ("compression", "chunk_size"), [("zstd", 1 << 20), ("zstd", 700), ("lz4", 300), ("none", 1)]
)
def test_file_is_the_bytes_mcap_writer_writes(
    tmp_path: Path, compression: str, chunk_size: int
) -> None:
    """The container (chunks, message indexes, summary, CRCs) is byte for byte mcap's Writer's."""
    ours, ref = tmp_path / "ours.mcap", tmp_path / "ref.mcap"
    with RecordingWriter(ours, compression=compression, chunk_size=chunk_size) as w:
        for topic, rec in RECORDS + _many(40):
            w.write(topic, rec)
        w.write_json("/trial", b'{"trial": 3}', log_time=2 * S)  # out of log-time order
    _replay_with_mcap_writer(ours, ref, compression, chunk_size)
    assert ours.read_bytes() == ref.read_bytes()
    with open(ours, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(RECORDS) + 4 * 40 + 1
    chunks = len(summary.chunk_indexes)
    assert chunks == 1 if chunk_size == 1 << 20 else chunks > 10


def _rosbags(record: Record) -> Any:
    """The same message built as rosbags' own Humble type (an independent CDR serialiser)."""
    t = STORE.types

    def header(stamp: int, frame_id: str) -> Any:
        sec, ns = divmod(stamp, S)
        return t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](sec, ns), frame_id)

    f64 = lambda v: np.array(v, dtype=np.float64)  # noqa: E731
    r = record
    if isinstance(r, CompressedImage):
        return t["sensor_msgs/msg/CompressedImage"](
            header(r.stamp, r.frame_id), r.format, np.frombuffer(r.data, np.uint8))
    if isinstance(r, Image):
        return t["sensor_msgs/msg/Image"](
            header(r.stamp, r.frame_id), r.height, r.width, r.encoding, r.is_bigendian, r.step,
            np.frombuffer(r.data, np.uint8))
    if isinstance(r, CameraInfo):
        roi = t["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)
        return t["sensor_msgs/msg/CameraInfo"](
            header(r.stamp, r.frame_id), r.height, r.width, r.distortion_model, f64(r.d),
            f64(r.k), f64(r.r), f64(r.p), 0, 0, roi)
    if isinstance(r, JointState):
        return t["sensor_msgs/msg/JointState"](
            header(r.stamp, ""), list(r.name), f64(r.position), f64(r.velocity), f64(r.effort))
    if isinstance(record, Text):
        return t["std_msgs/msg/String"](record.data)
    assert isinstance(record, TFMessage)
    return t["tf2_msgs/msg/TFMessage"]([
        t["geometry_msgs/msg/TransformStamped"](
            header(x.stamp, x.parent), x.child,
            t["geometry_msgs/msg/Transform"](t["geometry_msgs/msg/Vector3"](*x.translation),
                                             t["geometry_msgs/msg/Quaternion"](*x.rotation)))
        for x in record.transforms
    ])


def test_cdr_is_what_rosbags_serialises_for_every_alignment() -> None:
    """serialize_cdr equals rosbags' CDR of the same message, string lengths giving every offset."""
    tf = TFMessage(S, S, tuple(
        Transform(-S + k, "p" * k, "child" * (k % 3), (0.1 * k, -2.0, 3.5), (0.0, 0.6, 0.0, 0.8))
        for k in range(7)
    ))
    images = [
        Image(S + k, S, "c" * k, 2, 3, "rgb" * (k % 3), k % 2, 9, bytes(range(k))) for k in range(9)
    ]
    records = [r for _, r in RECORDS + _many(24)] + images + [tf, TFMessage(0, 0, ())]
    for rec in records:
        want = bytes(STORE.serialize_cdr(_rosbags(rec), ros2_type(rec)))
        assert serialize_cdr(rec) == want, rec


def test_a_mutable_payload_is_copied_when_written(tmp_path: Path) -> None:
    """An image given as a bytearray is stored as it was at write(), not as it is at close()."""
    buf = bytearray(b"\xff\xd8\xff\xe0jpeg\xff\xd9")
    path = tmp_path / "m.mcap"
    with RecordingWriter(path) as w:
        w.write("/c", CompressedImage(1, 1, "cam", "jpeg", buf))  # type: ignore[arg-type]
        buf[4:8] = b"XXXX"
    with open_recording(path) as rec:
        ((_, got, _),) = list(rec.decoded())
    assert isinstance(got, CompressedImage) and got.data == b"\xff\xd8\xff\xe0jpeg\xff\xd9"
