"""RecordingWriter: real ROS 2 CDR, round trip through the reader, deterministic bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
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
    Text,
    TFMessage,
    Transform,
)
from stages.io.writer import RecordingWriter, ros2_type

STORE = get_typestore(Stores.ROS2_HUMBLE)
S = 1_000_000_000

RECORDS = [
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
