"""Unreadable input raises RecordingError naming the file; fuzzed files raise nothing else."""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.core.errors import ReachcastError, RecordingError
from stages.io.reader import open_recording
from stages.io.records import CompressedImage, JointState, Text
from stages.io.writer import RecordingWriter

BAGS = Path(__file__).resolve().parents[1] / "data" / "external" / "ros-bags"
FIXTURE_OK = [HealthCheck.function_scoped_fixture]  # tmp_path is rewritten every example
MAGICS = [b"", b"\x89MCAP0\r\n", b"SQLite format 3\x00", b"#ROSBAG V2.0\n"]


def _error(path: Path) -> RecordingError:
    with pytest.raises(RecordingError) as err, open_recording(path) as rec:
        rec.channels()
        list(rec.messages())
    assert err.value.path.startswith(str(path))  # the file itself, or a file inside the bag
    return err.value


def test_zero_byte_files(tmp_path: Path) -> None:
    for name in ("a.mcap", "b.db3", "c.bag", "d"):
        (tmp_path / name).write_bytes(b"")
        assert "empty file (0 bytes)" in _error(tmp_path / name).reason


def test_random_bytes_and_wrong_content(tmp_path: Path) -> None:
    (tmp_path / "r.mcap").write_bytes(os.urandom(4096))
    assert "not a valid .mcap file" in _error(tmp_path / "r.mcap").reason
    (tmp_path / "notes.txt").write_text("hello")
    assert "not a recording" in _error(tmp_path / "notes.txt").reason
    (tmp_path / "fake.db3").write_bytes(b"SQLite format 3\x00" + os.urandom(2000))
    assert "database" in _error(tmp_path / "fake.db3").reason
    (tmp_path / "fake.bag").write_bytes(b"#ROSBAG V2.0\n" + os.urandom(100))
    assert "ROS 1 bag" in _error(tmp_path / "fake.bag").reason


def test_missing_path_and_empty_directory(tmp_path: Path) -> None:
    assert "no such file" in _error(tmp_path / "nope.mcap").reason
    (tmp_path / "empty").mkdir()
    assert "no .db3 or .mcap" in _error(tmp_path / "empty").reason
    bag = tmp_path / "gone"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  relative_file_paths: [gone_0.db3]\n"
    )
    assert "metadata.yaml names no existing file" in _error(bag).reason
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    assert "unreadable rosbag2 metadata" in _error(bag).reason


def test_rosbag2_folder_without_metadata(tmp_path: Path) -> None:
    src = BAGS / "ros2-rosbag2/rosbag2_py/test/resources/sqlite3/talker/talker.db3"
    shutil.copy(src, tmp_path / "talker_0.db3")
    with open_recording(tmp_path) as rec:
        assert {c.topic: c.count for c in rec.channels()}["/topic"] == 10


def _small_mcap(compression: str) -> bytes:
    """Return the bytes of a small 3-topic MCAP file in chunks of about 200 bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "seed.mcap"
        with RecordingWriter(path, chunk_size=200, compression=compression) as w:
            for i in range(12):
                w.write("/j", JointState(i, i, ("a",), (float(i),), (), ()))
                w.write("/t", Text(i, i, "x" * i))
                if i % 4 == 0:
                    w.write("/c", CompressedImage(i, i, "f", "jpeg", b"\xff\xd8\xff" + bytes(i)))
        return path.read_bytes()


SEEDS = {c: _small_mcap(c) for c in ("none", "zstd", "lz4")}


def _exercise(path: Path) -> None:
    """Open, list channels, read and decode everything; only ReachcastError may escape."""
    try:
        with open_recording(path) as rec:
            rec.channels()
            for _ in rec.decoded():
                pass
            rec.salvage.damaged  # noqa: B018
    except ReachcastError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=FIXTURE_OK)
@given(prefix=st.sampled_from(MAGICS), data=st.binary(max_size=600))
def test_fuzz_random_bytes(tmp_path: Path, prefix: bytes, data: bytes) -> None:
    for name in ("f.mcap", "f.bag", "f.db3"):
        path = tmp_path / name
        path.write_bytes(prefix + data)
        _exercise(path)


@settings(max_examples=250, deadline=None, suppress_health_check=FIXTURE_OK)
@given(
    seed=st.sampled_from(sorted(SEEDS)),
    edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), max_size=6),
    cut=st.none() | st.floats(0, 1),
    length_edit=st.none() | st.tuples(st.floats(0, 1, exclude_max=True),
                                      st.sampled_from([0, 1, 2**31, 2**63 - 1, 2**64 - 1])),
)
def test_fuzz_mutated_mcap(
    tmp_path: Path,
    seed: str,
    edits: list[tuple[float, int]],
    cut: float | None,
    length_edit: tuple[float, int] | None,
) -> None:
    data = bytearray(SEEDS[seed])
    for where, value in edits:
        data[int(where * len(data))] = value
    if length_edit is not None:  # plant an absurd 64-bit length or size field
        at = min(int(length_edit[0] * len(data)), len(data) - 8)
        data[at : at + 8] = struct.pack("<Q", length_edit[1])
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / "m.mcap"
    path.write_bytes(bytes(data))
    _exercise(path)
