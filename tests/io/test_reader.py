"""Reader behaviour on generated MCAP files: ordering, topic filters, channel counts."""

from __future__ import annotations

import random
from pathlib import Path

from mcap.writer import Writer as McapWriter

from stages.io.reader import ChannelInfo, open_recording
from stages.io.records import JointState, Text
from stages.io.writer import RecordingWriter

TOPICS = ("/joint_states", "/glove/rokoko", "/trial")


def _shuffled(path: Path) -> list[tuple[str, int]]:
    """Write 300 messages whose log times are out of order across ~40 chunks."""
    times = list(range(0, 3000, 10))
    random.Random(7).shuffle(times)
    written = []
    with RecordingWriter(path, chunk_size=300) as w:
        for i, t in enumerate(times):
            topic = TOPICS[i % 3]
            if topic == "/joint_states":
                w.write(topic, JointState(t, t, ("a",), (float(i),), (), ()))
            else:
                w.write(topic, Text(t, t, f"m{i}"))
            written.append((topic, t))
    return written


def test_indexed_file_yields_log_time_order(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _shuffled(path)
    with open_recording(path) as rec:
        assert rec.log_time_ordered
        got = [(m.topic, m.log_time) for m in rec.messages()]
        some = [(m.topic, m.log_time) for m in rec.messages(["/trial", "/glove/rokoko"])]
        none = list(rec.messages(["/absent"]))
    assert got == sorted(written, key=lambda m: m[1])
    assert some == [m for m in got if m[0] != "/joint_states"]
    assert none == []


def test_file_without_summary_yields_file_order(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _shuffled(path)
    data = path.read_bytes()
    cut = tmp_path / "nosummary.mcap"
    cut.write_bytes(data[: data.rindex(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")])  # up to DataEnd
    with open_recording(cut) as rec:
        assert not rec.log_time_ordered
        got = [(m.topic, m.log_time) for m in rec.messages()]
        assert rec.salvage.truncated and rec.salvage.bytes_unread == 0
    assert got == written


def test_channel_counts_without_statistics(tmp_path: Path) -> None:
    """Without a Statistics record the counts and time ranges come from one scan."""
    path = tmp_path / "nostats.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f, use_statistics=False)
        w.start(profile="", library="test")
        sid = w.register_schema("std_msgs/String", "ros1msg", b"string data")
        a = w.register_channel("/a", "ros1", sid)
        b = w.register_channel("/b", "json", 0)
        w.register_channel("/quiet", "json", 0)
        for t in (5, 9, 7):
            w.add_message(a, log_time=t, publish_time=t, data=b"\x02\x00\x00\x00hi")
        w.add_message(b, log_time=3, publish_time=3, data=b'{"data": "x"}')
        w.finish()
    with open_recording(path) as rec:
        chans = rec.channels()
        decoded = [r for _, r, _ in rec.decoded(["/a"])]
    assert chans == [
        ChannelInfo("/a", "std_msgs/msg/String", "ros1", 3, 5, 9),
        ChannelInfo("/b", "", "json", 1, 3, 3),
        ChannelInfo("/quiet", "", "json", 0, None, None),
    ]
    assert [(r.log_time, r.data) for r in decoded if isinstance(r, Text)] == [
        (5, "hi"), (7, "hi"), (9, "hi")
    ]
