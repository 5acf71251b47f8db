"""Damaged MCAP: truncation keeps every complete chunk; bad chunks are skipped and reported."""

from __future__ import annotations

import hashlib
import io
import shutil
import struct
from pathlib import Path

import pytest
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from stages.io.reader import open_recording
from stages.io.records import CompressedImage, JointState, Text
from stages.io.writer import RecordingWriter

S = 1_000_000_000
MS = 1_000_000


def _noise(i: int, n: int) -> bytes:
    out = b""
    while len(out) < n:
        out += hashlib.sha256(f"{i}:{len(out)}".encode()).digest()
    return out[:n]


def _make(path: Path, compression: str = "zstd") -> None:
    """Write 3 topics over 2 s in chunks of about 2 KiB."""
    with RecordingWriter(path, chunk_size=2048, compression=compression) as w:
        for i in range(240):
            t = S + i * 8 * MS
            w.write("/joint_states", JointState(t, t, ("a", "b"), (i * 0.1, -i * 0.1), (), ()))
            if i % 3 == 0:
                jpeg = b"\xff\xd8\xff" + _noise(i, 300) + b"\xff\xd9"
                w.write("/camera_a/image/compressed", CompressedImage(t, t + 1, "c", "jpeg", jpeg))
            if i % 10 == 0:
                w.write("/trial", Text(t + 2, t + 2, f'{{"trial": {i}, "event": "start"}}'))


Key = tuple[str, int, int, bytes]


def _mcap_stream_messages(data: bytes) -> list[Key]:
    """What mcap's own non-seeking reader yields before the damage stops it."""
    out: list[Key] = []
    topics: dict[int, str] = {}
    try:
        for r in StreamReader(io.BytesIO(data), skip_magic=False).records:
            if isinstance(r, Channel):
                topics[r.id] = r.topic
            elif isinstance(r, Message):
                out.append((topics[r.channel_id], r.log_time, r.sequence, r.data))
    except (McapError, struct.error, EOFError):
        pass
    return out


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("salvage") / "full.mcap"
    _make(path)
    return path


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_truncated_file_yields_complete_chunks(full: Path, tmp_path: Path, fraction: float) -> None:
    data = full.read_bytes()
    cut = int(len(data) * fraction)
    part = tmp_path / "cut.mcap"
    part.write_bytes(data[:cut])
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    assert len(chunks) > 20
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    ends = {id(c): c.chunk_start_offset + c.chunk_length for c in chunks}
    broken = [c for c in chunks if c.chunk_start_offset < cut < ends[id(c)]]

    with open_recording(part) as rec:
        assert not rec.log_time_ordered
        got = [(m.topic, m.log_time, m.sequence, m.data) for m in rec.messages()]
        s = rec.salvage
    want = _mcap_stream_messages(data[:cut])
    assert got == want
    with open_recording(full) as rec:  # the same messages as the intact file's first chunks
        everything = [(m.topic, m.log_time, m.sequence, m.data) for m in rec.messages()]
    assert len(got) < len(everything)
    assert set(got) <= set(everything)
    assert max(m[1] for m in got) <= complete[-1].message_end_time
    assert s.truncated and s.reason and "file ends inside" in s.reason
    assert s.messages_read == len(got)
    assert s.last_good_log_time == max(m[1] for m in got)
    assert s.bytes_total == cut
    last_end = complete[-1].chunk_start_offset + complete[-1].chunk_length
    assert 0 < s.bytes_unread <= cut - last_end
    if broken and cut - broken[0].chunk_start_offset >= 9 + 16:
        assert s.lost_time_ranges == [(broken[0].message_start_time, broken[0].message_end_time)]


def test_cut_at_a_record_boundary_reports_missing_footer(full: Path, tmp_path: Path) -> None:
    data = full.read_bytes()
    with open(full, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]  # type: ignore[union-attr]
    end = first.chunk_start_offset + first.chunk_length
    part = tmp_path / "cut.mcap"
    part.write_bytes(data[:end])
    with open_recording(part) as rec:
        n = len(list(rec.messages()))
        assert rec.salvage.truncated and rec.salvage.bytes_unread == 0
        assert "without a footer" in (rec.salvage.reason or "")
    assert n == len(_mcap_stream_messages(data[:end])) > 0


@pytest.mark.parametrize("truncate", [False, True])
def test_crc_mismatch_skips_only_that_chunk(tmp_path: Path, truncate: bool) -> None:
    path = tmp_path / "plain.mcap"
    _make(path, compression="none")
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    bad = chunks[5]
    data[bad.chunk_start_offset + bad.chunk_length - 3] ^= 0xFF  # inside the last message
    if truncate:
        data = data[: chunks[-1].chunk_start_offset]
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with open_recording(path) as rec:
        everything = list(rec.messages())
    with open_recording(damaged) as rec:
        got = list(rec.messages())
        s = rec.salvage
    assert s.skipped_chunks == 1
    assert (bad.message_start_time, bad.message_end_time) in s.lost_time_ranges
    assert any("CRC mismatch" in p for p in s.problems)
    lost = [m for m in everything if bad.message_start_time <= m.log_time <= bad.message_end_time]
    kept = [m for m in everything if m not in lost]
    if truncate:
        assert got == [m for m in kept if m.log_time < chunks[-1].message_start_time]
    else:
        assert got == kept
        assert s.bytes_unread == bad.chunk_length


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _bomb(size: int, compression: str, payload: bytes) -> bytes:
    """A file whose one chunk claims `size` bytes uncompressed."""
    chunk = struct.pack("<QQQI", 1, 2, size, 0) + _s(compression)
    chunk += struct.pack("<Q", len(payload)) + payload
    body = b"\x89MCAP0\r\n" + _record(1, _s("ros2") + _s("x")) + _record(6, chunk)
    return body + _record(15, b"\0" * 4) + _record(2, b"\0" * 20) + b"\x89MCAP0\r\n"


@pytest.mark.parametrize("size,compression,payload", [
    (1 << 40, "zstd", b"\x28\xb5\x2f\xfd" + b"\0" * 16),  # absurd declared size
    (1 << 31, "", b""),
    (64, "zstd", __import__("zstandard").ZstdCompressor().compress(b"\0" * 10_000_000)),
    (64, "lz4", __import__("lz4.frame").frame.compress(b"\0" * 10_000_000)),
    (64, "bz2", b"x"),
])
def test_decompression_bomb_is_refused(tmp_path: Path, size: int, compression: str,
                                       payload: bytes) -> None:
    path = tmp_path / "bomb.mcap"
    path.write_bytes(_bomb(size, compression, payload))
    with open_recording(path) as rec:
        assert list(rec.messages()) == []
        s = rec.salvage
    assert s.skipped_chunks == 1 and not s.truncated
    assert s.lost_time_ranges == [(1, 2)]
    assert len(s.problems) == 1 and "chunk at byte" in s.problems[0]


def test_truncated_storage_file_inside_a_rosbag2_folder(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[1] / "data/external/ros-bags/ros2-rosbag2"
    bag = tmp_path / "wbag"
    shutil.copytree(src / "rosbag2_py/test/resources/mcap/wbag", bag)
    part = bag / "wbag_2.mcap"
    with open(part, "rb") as f:
        (chunk,) = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    part.write_bytes(part.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])
    with open_recording(bag / "metadata.yaml") as rec:
        n = len(list(rec.messages()))
        s = rec.salvage
    assert n == 6074 - 1240  # wbag_2.mcap is one chunk of 1240 messages: cut, so lost
    assert s.lost_time_ranges == [(chunk.message_start_time, chunk.message_end_time)]
    assert s.truncated and "wbag_2.mcap: file ends inside" in (s.reason or "")
    assert s.messages_read == n and s.bytes_unread > 0


def _piecewise(data: bytes, size: int) -> bytes | str:
    """What the piecewise zstd reader alone gives: the bytes, or the ChunkError key."""
    from stages.io import chunks

    try:
        return bytes(chunks._fill(chunks._zstd(data), size, "zstd"))
    except chunks.ChunkError as err:
        return err.key
    except zstandard.ZstdError:
        return "bad_compression"


def test_zstd_chunks_read_in_one_call_as_piecewise() -> None:
    """A chunk that is one zstd frame of its declared size is decompressed in one call; every
    other chunk (data after the frame, a corrupt or a short frame) goes to the piecewise reader,
    so each gives the bytes or the refusal it gave before."""
    from stages.io import chunks

    payload = bytes(range(256)) * 4000 + b"tail"
    frame = zstandard.ZstdCompressor().compress(payload)
    corrupt = frame[:40] + bytes(b ^ 0x5A for b in frame[40:80]) + frame[80:]
    cases = [(frame, len(payload)), (frame + frame, len(payload)), (frame + b"junk", len(payload)),
             (corrupt, len(payload)), (frame[:-9], len(payload))]
    for data, size in cases:
        want = _piecewise(data, size)
        try:
            got: bytes | str = bytes(chunks.decompress("zstd", data, size))
        except chunks.ChunkError as err:
            got = err.key
        assert got == want, (len(data), want if isinstance(want, str) else len(want))
    assert bytes(chunks.decompress("zstd", frame, len(payload))) == payload
    assert chunks._zstd_whole(frame, len(payload)) == payload  # the one-call path ran
    assert chunks._zstd_whole(frame + b"junk", len(payload)) is None
