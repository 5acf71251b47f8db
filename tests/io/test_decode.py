"""Decoders: equal to rosbags' deserializers on real bags; bad payloads give a reason."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from stages.io.decode import DECODE_ERRORS, KNOWN_TYPES, decoder_for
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
from stages.io.writer import RecordingWriter

BAGS = Path(__file__).resolve().parents[1] / "data" / "external" / "ros-bags"
S = 1_000_000_000


def _ns(t: Any) -> int:
    return int(t.sec) * S + int(t.nanosec)


def _reference(msg: Any, msgtype: str, log_time: int) -> Record:
    """Convert a rosbags message object into the record the reader must produce."""
    if msgtype == "std_msgs/msg/String":
        return Text(log_time, log_time, msg.data)
    if msgtype in ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"):
        return TFMessage(log_time, log_time, tuple(
            Transform(_ns(t.header.stamp), t.header.frame_id, t.child_frame_id,
                      (t.transform.translation.x, t.transform.translation.y,
                       t.transform.translation.z),
                      (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                       t.transform.rotation.w))
            for t in msg.transforms))
    stamp, frame = _ns(msg.header.stamp), msg.header.frame_id
    if msgtype == "sensor_msgs/msg/JointState":
        return JointState(stamp, log_time, tuple(msg.name), tuple(msg.position.tolist()),
                          tuple(msg.velocity.tolist()), tuple(msg.effort.tolist()))
    if msgtype == "sensor_msgs/msg/CameraInfo":
        d, k, r, p = ((msg.d, msg.k, msg.r, msg.p) if hasattr(msg, "d")
                      else (msg.D, msg.K, msg.R, msg.P))
        return CameraInfo(stamp, log_time, frame, msg.height, msg.width, msg.distortion_model,
                          *(tuple(a.tolist()) for a in (d, k, r, p)))
    if msgtype == "sensor_msgs/msg/CompressedImage":
        return CompressedImage(stamp, log_time, frame, msg.format, bytes(msg.data))
    assert msgtype == "sensor_msgs/msg/Image"
    return Image(stamp, log_time, frame, msg.height, msg.width, msg.encoding, msg.is_bigendian,
                 msg.step, bytes(msg.data))


@pytest.mark.parametrize("rel", [
    "plotjuggler/fake_joint_state.bag",
    "rosbag.js/example-lz4.bag",
    "rosbag.js/example-unsorted-chunks.bag",
    "rosbags-rs/test_bag_mcap",
    "rosbags-rs/test_bag_sqlite3",
])
def test_decoders_equal_rosbags(rel: str) -> None:
    """Every known-type message (up to 200 per topic) decodes to what rosbags reads."""
    path = BAGS / rel
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as ref:
        conns = [c for c in ref.connections if c.msgtype in KNOWN_TYPES]
        want: dict[tuple[str, int, int], Record] = {}
        seen: dict[str, int] = {}
        for conn, ts, data in ref.messages(conns):
            i = seen[conn.topic] = seen.get(conn.topic, -1) + 1
            if i < 200:
                want[(conn.topic, ts, i)] = _reference(ref.deserialize(data, conn.msgtype),
                                                       conn.msgtype, ts)
    assert want
    got: dict[tuple[str, int, int], Record] = {}
    seen = {}
    with open_recording(path) as rec:
        for raw, r, why in rec.decoded({c.topic for c in conns}):
            i = seen[raw.topic] = seen.get(raw.topic, -1) + 1
            if i < 200 and why is None:
                assert r is not None
                got[(raw.topic, raw.log_time, i)] = r
    malformed = {k for k in want if k not in got}
    assert all("image" in k[0] for k in malformed)  # only the rosbags-rs broken images
    assert {k: want[k] for k in got} == got


def test_json_channels(tmp_path: Path) -> None:
    path = tmp_path / "j.mcap"
    frames = [b'{"data": "hello"}', b'{"scene": {"actors": [1, 2]}}', b"[1, 2", b"\xff\xfe"]
    with RecordingWriter(path) as w:
        for i, f in enumerate(frames):
            w.write_json("/glove/rokoko", f, log_time=(i + 1) * S, schema_name="rokoko")
    with open_recording(path) as rec:
        out = list(rec.decoded())
        assert rec.channels()[0].msgtype == "rokoko" and rec.channels()[0].encoding == "json"
        samples = rec.decode_problems
    assert out[0][1] == Text(S, S, "hello")
    assert out[1][1] == Text(2 * S, 2 * S, '{"scene": {"actors": [1, 2]}}')
    assert out[2][1] is None and out[2][2] == "undecodable:rokoko"  # a fixed drop-reason key
    assert out[3][1] is None and out[3][2] == "undecodable:rokoko"
    assert len(samples) == 2 and "JSONDecodeError" in samples[0] and str(3 * S) in samples[0]


def test_truncated_cdr_payload_gives_reason(tmp_path: Path) -> None:
    dec = decoder_for("cdr", "sensor_msgs/msg/JointState")
    assert dec is not None
    path = tmp_path / "j.mcap"
    with RecordingWriter(path) as w:
        w.write("/j", JointState(1, 2, ("a", "b"), (1.0, 2.0), (), ()))
    with open_recording(path) as rec:
        ((raw, r, why),) = rec.decoded()
    assert why is None
    assert r == JointState(1, 2, ("a", "b"), (1.0, 2.0), (), ())
    for cut in range(len(raw.data) - 1):
        with pytest.raises(DECODE_ERRORS):
            dec(raw.data[:cut], 0)
    assert decoder_for("cdr", "sensor_msgs/msg/Imu") is None
    assert decoder_for("protobuf", "sensor_msgs/msg/JointState") is None


@settings(max_examples=300, deadline=None)
@given(msgtype=st.sampled_from(sorted(KNOWN_TYPES)), cdr=st.booleans(),
       data=st.binary(max_size=200))
def test_random_payloads_raise_only_decode_errors(msgtype: str, cdr: bool, data: bytes) -> None:
    dec = decoder_for("cdr" if cdr else "ros1", msgtype)
    assert dec is not None
    with contextlib.suppress(DECODE_ERRORS):
        dec(b"\x00\x01\x00\x00" + data if cdr else data, 0)


def test_repeated_string_arrays_decode_as_their_own_bytes() -> None:
    """The decoder reuses the last string array decoded at an offset when the bytes there are
    the same: every message still gives its own names, whatever came before it."""
    from stages.io.writer import serialize_cdr

    dec = decoder_for("cdr", "sensor_msgs/msg/JointState")
    assert dec is not None
    names = [("a", "bb", "ccc"), ("a", "bb", "ccd"), ("a", "bb"), ("a", "bb", "ccc", "d"),
             ("a", "bb", "ccc"), (), ("a", "bb", "ccc")]
    for i, n in enumerate(names * 2):
        rec = JointState(S + i, S + i, n, tuple(float(k) for k in range(len(n))), (), ())
        got = dec(serialize_cdr(rec), S + i)
        assert isinstance(got, JointState) and got.name == n and got.position == rec.position
    bad = bytearray(serialize_cdr(JointState(S, S, ("a", "bb", "ccc"), (), (), ())))
    bad[-20:] = b"\xff" * 20  # the same names, then a broken length: still an error
    with pytest.raises(DECODE_ERRORS):
        dec(bytes(bad), S)
