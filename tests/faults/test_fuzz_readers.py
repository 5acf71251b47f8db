"""Fuzz the rosbag2 and ROS 1 readers (tests/io fuzzes MCAP and raw bytes): damaged sqlite rows,
hostile metadata.yaml, mutated .bag bytes raise nothing but the project's own errors."""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import struct
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.core.errors import ReachcastError
from stages.io.reader import open_recording

BAGS = Path(__file__).resolve().parents[1] / "data" / "external" / "ros-bags"
TALKER = BAGS / "ros2-rosbag2/rosbag2_py/test/resources/sqlite3/talker"
ROS1 = {p.name: p.read_bytes() for p in (BAGS / "rosbag.js/example-unsorted-chunks.bag",
                                         BAGS / "plotjuggler/out.bag")}  # fmt: skip
FIXTURE_OK = [HealthCheck.function_scoped_fixture]
TYPES = ["sensor_msgs/msg/JointState", "std_msgs/msg/String", "sensor_msgs/msg/CameraInfo",
         "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/CompressedImage", "pkg/Odd", "", "a/b/c/d"]
SQL_VALUES = st.none() | st.integers(-(2**63), 2**63 - 1) | st.floats() | st.text(max_size=12) \
    | st.binary(max_size=64)  # fmt: skip


def _exercise(path: Path) -> int:
    """Open, list channels, read and decode everything; only ReachcastError may escape."""
    n = 0
    try:
        with open_recording(path) as rec:
            rec.channels()
            for _ in rec.decoded():
                n += 1
            rec.salvage.damaged  # noqa: B018
    except ReachcastError:
        return -1
    return n


def _bag(tmp: Path) -> tuple[Path, Path]:
    bag = tmp / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    shutil.copytree(TALKER, bag)
    for f in bag.iterdir():
        f.chmod(0o644)
    return bag, bag / "talker.db3"


def test_seed_bags_read() -> None:
    assert _exercise(TALKER) == 20
    assert all(_exercise(BAGS / p) > 0 for p in ("rosbag.js/example-unsorted-chunks.bag",
                                                 "plotjuggler/out.bag"))  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=FIXTURE_OK)
@given(
    edits=st.lists(st.tuples(
        st.sampled_from(["msg_data", "msg_time", "msg_topic", "topic_type", "topic_name",
                         "topic_format", "topic_id"]),
        st.integers(1, 25), SQL_VALUES | st.sampled_from([*TYPES, "cdr", "ros1", "json"]),
    ), min_size=1, max_size=4),
)  # fmt: skip
def test_damaged_rosbag2_rows(tmp_path: Path, edits: list[tuple[str, int, object]]) -> None:
    """Rows of any type or value in the topics and messages tables (sqlite is loosely typed)."""
    bag, db3 = _bag(tmp_path)
    con = sqlite3.connect(db3)
    for what, row, value in edits:
        table, column = {
            "msg_data": ("messages", "data"), "msg_time": ("messages", "timestamp"),
            "msg_topic": ("messages", "topic_id"), "topic_type": ("topics", "type"),
            "topic_name": ("topics", "name"), "topic_format": ("topics", "serialization_format"),
            "topic_id": ("topics", "id"),
        }[what]  # fmt: skip
        with contextlib.suppress(sqlite3.IntegrityError):  # the file's NOT NULL / PRIMARY KEY
            con.execute(f"UPDATE {table} SET {column} = ? WHERE rowid = ?", (value, row))
    con.commit()
    con.close()
    _exercise(bag)
    _exercise(db3)


@settings(max_examples=40, deadline=None, suppress_health_check=FIXTURE_OK)
@given(edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                      min_size=1, max_size=8), cut=st.none() | st.floats(0.05, 1))  # fmt: skip
def test_mutated_rosbag2_database_bytes(tmp_path: Path, edits: list[tuple[float, int]],
                                        cut: float | None) -> None:  # fmt: skip
    bag, db3 = _bag(tmp_path)
    data = bytearray(db3.read_bytes())
    for where, value in edits:
        data[int(where * len(data))] = value
    if cut is not None:
        data = data[: max(16, int(cut * len(data)))]
    db3.write_bytes(bytes(data))
    _exercise(bag)


META_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(max_size=10)
    | st.sampled_from(["talker.db3", "../talker/talker.db3", "/etc/hostname", "zstd", "none"]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
        st.sampled_from(["relative_file_paths", "compression_mode", "storage_identifier", "x"]),
        inner, max_size=3),
    max_leaves=8,
)  # fmt: skip


@settings(max_examples=80, deadline=None, suppress_health_check=FIXTURE_OK)
@given(doc=META_VALUES, text=st.none() | st.text(max_size=60))
def test_hostile_metadata_yaml(tmp_path: Path, doc: object, text: str | None) -> None:
    bag, _ = _bag(tmp_path)
    body = text if text is not None else yaml.safe_dump({"rosbag2_bagfile_information": doc})
    (bag / "metadata.yaml").write_text(body)
    _exercise(bag)
    _exercise(bag / "metadata.yaml")


def test_metadata_cannot_pull_in_files_outside_the_bag(tmp_path: Path) -> None:
    """A metadata.yaml naming another bag's storage file by a relative path reads only its own."""
    other = tmp_path / "other"
    shutil.copytree(TALKER, other)
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "relative_file_paths": ["../other/talker.db3"]}}))  # fmt: skip
    assert _exercise(bag) == -1  # nothing of its own: an error, not the other bag's messages


def test_self_referencing_metadata_is_refused_quickly(tmp_path: Path) -> None:
    """YAML aliases that nest a list in itself exponentially: refused, not expanded."""
    bag, _ = _bag(tmp_path)
    lines = ["a0: &a0 [x, x]"] + [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, 40)]
    lines += ["rosbag2_bagfile_information:", "  relative_file_paths: [*a39, talker.db3]"]
    (bag / "metadata.yaml").write_text("\n".join(lines) + "\n")
    assert _exercise(bag) in (-1, 20)


@settings(max_examples=80, deadline=None, suppress_health_check=FIXTURE_OK)
@given(
    seed=st.sampled_from(sorted(ROS1)),
    edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), max_size=6),
    cut=st.none() | st.floats(0, 1),
    length_edit=st.none() | st.tuples(st.floats(0, 1, exclude_max=True),
                                      st.sampled_from([0, 1, 2**31, 2**32 - 1])),
)  # fmt: skip
def test_mutated_ros1_bags(tmp_path: Path, seed: str, edits: list[tuple[float, int]],
                           cut: float | None, length_edit: tuple[float, int] | None) -> None:
    data = bytearray(ROS1[seed])
    for where, value in edits:
        data[int(where * len(data))] = value
    if length_edit is not None:  # plant an absurd 32-bit length field (ROS 1 record framing)
        at = min(int(length_edit[0] * len(data)), len(data) - 4)
        data[at : at + 4] = struct.pack("<I", length_edit[1])
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / "m.bag"
    path.write_bytes(bytes(data))
    _exercise(path)
