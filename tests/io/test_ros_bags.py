"""Real ROS 1 / rosbag2 bags: topics, types, counts of INVENTORY.md; broken ones fail clearly."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import pytest

from stages.core.errors import RecordingError
from stages.io.reader import normalise_type, open_recording
from stages.io.records import CompressedImage, Image, JointState, Text, TFMessage

BAGS = Path(__file__).resolve().parents[1] / "data" / "external" / "ros-bags"


def _inventory() -> dict[str, dict]:
    """Parse INVENTORY.md: per entry its topic -> (type, count), mcap message totals, errors."""
    entries: dict[str, dict] = {}
    cur: dict | None = None
    for line in (BAGS / "INVENTORY.md").read_text().splitlines():
        if m := re.match(r"### (\S+)  \(\d+ bytes\)", line):
            cur = entries[m.group(1)] = {"topics": {}, "mcap": [], "error": None}
        elif cur is None:
            continue
        elif m := re.match(r"- `([^`]+)` (\S+) x(\d+)$", line):
            cur["topics"][m.group(1)] = (normalise_type(m.group(2)), int(m.group(3)))
        elif m := re.match(r"mcap: (\S+) .* messages=(\d+|\?)$", line):
            cur["mcap"].append((m.group(1), None if m.group(2) == "?" else int(m.group(2))))
        elif m := re.match(r"rosbags AnyReader: ERROR (.*)", line):
            cur["error"] = m.group(1)
        elif line.startswith("---"):
            cur = None
    return entries


INVENTORY = _inventory()
LISTED = sorted(k for k, v in INVENTORY.items() if v["error"] is None)
# rosbags yields 0 messages for these (metadata.yaml QoS differs from storage); we read them all.
QOS_MISMATCH = [
    "ros2-rosbag2/rosbag2_py/test/resources/mcap/convert_a",
    "ros2-rosbag2/rosbag2_py/test/resources/mcap/talker",
    "ros2-rosbag2/rosbag2_py/test/resources/sqlite3/convert_a",
    "ros2-rosbag2/rosbag2_py/test/resources/sqlite3/convert_b",
    "ros2-rosbag2/rosbag2_py/test/resources/sqlite3/talker",
    "ros2-rosbag2/rosbag2_transport/test/resources/mcap/rewriter_a",
    "ros2-rosbag2/rosbag2_transport/test/resources/sqlite3/rewriter_a",
    "ros2-rosbag2/rosbag2_transport/test/resources/sqlite3/rewriter_b",
]
SERVICE_EVENTS = [  # rosbags cannot parse their srv schemas
    "ros2-rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/only_services.mcap",
    "ros2-rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/topics_and_services.mcap",
    "ros2-rosbag2/rosbag2_tests/resources/mcap/bag_with_topics_and_service_events",
]


def _read(rel: str) -> tuple[dict[str, tuple[str, int | None]], Counter[str]]:
    with open_recording(BAGS / rel) as rec:
        chans = {c.topic: (c.msgtype, c.count) for c in rec.channels()}
        counted = Counter(m.topic for m in rec.messages())
        assert not rec.salvage.damaged, rec.salvage
    return chans, counted


def test_inventory_parsed() -> None:
    assert len(INVENTORY) == 44
    assert len(LISTED) == 38
    assert set(QOS_MISMATCH) <= set(LISTED)


@pytest.mark.parametrize("rel", LISTED)
def test_bag_gives_inventory_topics_and_counts(rel: str) -> None:
    want = INVENTORY[rel]["topics"]
    chans, counted = _read(rel)
    assert chans == want
    assert counted == Counter({t: n for t, (_, n) in want.items() if n})
    storage = [n for _, n in INVENTORY[rel]["mcap"]]  # the MCAP files' own summary counts
    if storage and None not in storage:
        assert sum(counted.values()) == sum(storage)


@pytest.mark.parametrize("rel", QOS_MISMATCH)
def test_qos_mismatch_bags_are_read_in_full(rel: str) -> None:
    declared = sum(n for _, n in INVENTORY[rel]["topics"].values())
    assert declared > 0
    _, counted = _read(rel)
    assert sum(counted.values()) == declared


def test_talker_strings_are_decoded() -> None:
    with open_recording(BAGS / "ros2-rosbag2/rosbag2_py/test/resources/mcap/talker") as rec:
        texts = [r.data for _, r, _ in rec.decoded(["/topic"]) if isinstance(r, Text)]
    assert texts == [f"Hello, world! {i}" for i in range(10)]


@pytest.mark.parametrize("rel", SERVICE_EVENTS)
def test_service_event_bags_are_read(rel: str) -> None:
    want_total = sum(n for _, n in INVENTORY[rel]["mcap"])
    chans, counted = _read(rel)
    assert sum(counted.values()) == want_total
    events = [t for t, (ty, _) in chans.items() if ty.endswith("_Event")]
    assert events and all("/srv/" in chans[t][0] for t in events)
    assert all(counted[t] == chans[t][1] for t in chans)
    with open_recording(BAGS / rel) as rec:  # unknown types pass raw, never fail
        assert {(r, why) for _, r, why in rec.decoded()} == {(None, None)}


def test_service_event_mcap_and_db3_twins_agree() -> None:
    base = "ros2-rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/topics_and_services"
    assert _read(base + ".mcap") == _read(base + ".db3")


def test_split_bag_without_metadata_reads_all_files() -> None:
    for storage in ("mcap", "sqlite3"):
        rel = f"ros2-rosbag2/rosbag2_py/test/resources/{storage}/reindex_test_bags/multiple_files"
        with open_recording(BAGS / rel) as rec:
            times = [m.log_time for m in rec.messages()]
            assert rec.log_time_ordered
        assert len(times) == 1324 + 1324 + 529
        assert times == sorted(times)


def test_dashing_bag_without_metadata() -> None:
    """rosbag2.js: old type names, bare .db3; a real 640x480 image and JPEG decode."""
    with open_recording(BAGS / "rosbag2.js" / "sample.db3") as rec:
        got = {raw.topic: (raw.msgtype, r, why) for raw, r, why in rec.decoded()}
    text = got["/text"][1]
    assert isinstance(text, Text) and text.data == "Hello World"
    img = got["/image"][1]
    assert isinstance(img, Image)
    assert (img.width, img.height, img.encoding, len(img.data)) == (640, 480, "bgr8", 921600)
    jpg = got["/image/compressed"][1]
    assert isinstance(jpg, CompressedImage) and jpg.data[:2] == b"\xff\xd8"
    assert got["/imu"] == ("sensor_msgs/msg/Imu", None, None)


def test_ros1_joint_states_and_names() -> None:
    with open_recording(BAGS / "plotjuggler" / "fake_joint_state.bag") as rec:
        recs = [r for _, r, _ in rec.decoded()]
    assert len(recs) == 2725 and all(isinstance(r, JointState) for r in recs)
    first = recs[0]
    assert isinstance(first, JointState)
    assert first.name == tuple(f"joint_{i}" for i in range(6))
    assert len(first.position) == len(first.velocity) == len(first.effort) == 6
    stamps = [r.stamp for r in recs if isinstance(r, JointState)]
    assert stamps == sorted(stamps)


@pytest.mark.parametrize("name", ["example-bz2.bag", "example-lz4.bag"])
def test_ros1_compressed_chunks_decode_tf(name: str) -> None:
    with open_recording(BAGS / "rosbag.js" / name) as rec:
        tfs = [r for _, r, _ in rec.decoded(["/tf", "/tf_static"])]
    assert len(tfs) == 2689 and all(isinstance(t, TFMessage) and t.transforms for t in tfs)


def test_malformed_images_are_reported_not_raised() -> None:
    for rel in ("rosbags-rs/test_bag_mcap", "rosbags-rs/test_bag_sqlite3"):
        with open_recording(BAGS / rel) as rec:
            out = list(rec.decoded(["/test/sensor_msgs/image", "/test/sensor_msgs/compressed_image"
                                    ]))
            samples = rec.decode_problems
        assert len(out) == 4
        assert all(r is None for _, r, _ in out)
        assert Counter(why for _, _, why in out) == {  # fixed keys; the details in the samples
            "undecodable:sensor_msgs/msg/Image": 2,
            "undecodable:sensor_msgs/msg/CompressedImage": 2,
        }
        assert sum("needs 921600 bytes, has 30" in w for w in samples) == 2
        assert sum("no end-of-image marker" in w for w in samples) == 2


def test_wrong_serialization_format() -> None:
    """mcap/wrong_rmw_test declares 'wrong_format': raw reading works, decoding refuses."""
    path = BAGS / "ros2-rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test"
    with open_recording(path) as rec:
        assert len(list(rec.messages())) == 7
        assert {c.encoding for c in rec.channels()} == {"wrong_format"}
        with pytest.raises(RecordingError, match="'wrong_format'") as err:
            list(rec.decoded())
    assert str(path) in str(err.value)
    # its sqlite3 twin's storage says cdr (only metadata.yaml says wrong_format): readable
    _, counted = _read("ros2-rosbag2/rosbag2_tests/resources/sqlite3/wrong_rmw_test")
    assert counted == Counter({"/array_topic": 4, "/test_topic": 3})


def test_empty_bag_file_names_file_and_reason() -> None:
    path = BAGS / "rosbag.js" / "empty-file.bag"
    with pytest.raises(RecordingError, match="empty file") as err:
        open_recording(path)
    assert err.value.path == str(path)
