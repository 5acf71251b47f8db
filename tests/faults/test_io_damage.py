"""Damaged recordings through the real CLI: drop what is damaged, keep the rest, say so, stay small.

Each test builds its input in tmp_path (MCAP bytes by hand or with the project's writer, rosbag2
databases with sqlite3, ROS 1 bags with rosbags' writer) and runs `python -m stages.cli`.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import sqlite3
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import zstandard
from mcap.reader import make_reader

from stages.core.errors import ReachcastError
from stages.io.base import CHUNK_REASONS, DROP_REASONS
from stages.io.reader import open_recording
from stages.io.records import JointState, Text
from stages.io.writer import RecordingWriter

ROOT = Path(__file__).resolve().parents[2]
PY = str(ROOT / ".venv/bin/python") if (ROOT / ".venv/bin/python").exists() else sys.executable
BAGS = ROOT / "tests/data/external/ros-bags"
S = 1_000_000_000
MS = 1_000_000


def cli(*args: object, timeout: float = 300, env: dict[str, str] | None = None,
        ) -> subprocess.CompletedProcess[str]:  # fmt: skip
    """Run `python -m stages.cli ARGS` from the project root."""
    return subprocess.run([PY, "-m", "stages.cli", *map(str, args)], cwd=ROOT, text=True,
                          capture_output=True, timeout=timeout, env=env)  # fmt: skip


def error_lines(r: subprocess.CompletedProcess[str]) -> list[str]:
    return [x for x in r.stderr.splitlines() if x.startswith("error:")]


def inspect_json(rec: Path) -> dict:
    r = cli("inspect", "--json", rec)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    return json.loads(r.stdout)


# --- MCAP bytes by hand -------------------------------------------------------------------------


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    return struct.pack("<I", len(text.encode())) + text.encode()


def _string_cdr(text: str) -> bytes:
    raw = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


def _schema(sid: int, name: str) -> bytes:
    return _rec(3, struct.pack("<H", sid) + _s(name) + _s("ros2msg") + struct.pack("<I", 0))


def _channel(cid: int, sid: int, topic: str) -> bytes:
    return _rec(4, struct.pack("<HH", cid, sid) + _s(topic) + _s("cdr") + struct.pack("<I", 0))


def _message(cid: int, t: int, data: bytes) -> bytes:
    return _rec(5, struct.pack("<HIQQ", cid, 0, t, t) + data)


def _mcap(records: bytes) -> bytes:
    head = b"\x89MCAP0\r\n" + _rec(1, _s("ros2") + _s("test"))
    return head + records + _rec(15, b"\0" * 4) + _rec(2, b"\0" * 20) + b"\x89MCAP0\r\n"


def _session(path: Path, t0: int, n: int = 50) -> None:
    with RecordingWriter(path, chunk_size=2048, compression="zstd") as w:
        for i in range(n):
            t = t0 + i * 10 * MS
            w.write("/joint_states", JointState(t, t, ("a", "b"), (0.1 * i, -0.1 * i), (), ()))
            if i % 10 == 0:
                w.write("/trial", Text(t, t, f'{{"trial": {i}, "event": "start"}}'))


# --- 1. a folder of recordings is not a bag -----------------------------------------------------


def test_folder_of_sessions_is_refused_with_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "lab"
    folder.mkdir()
    for k, name in enumerate(["p01-reach", "p01-pose", "p02-reach", "p02-pose"]):
        _session(folder / f"{name}.mcap", (1_700_000_000 + 10_000 * k) * S)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    for args in (("inspect", folder), ("ingest", folder, "-o", tmp_path / "out")):
        r = cli(*args)
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        (line,) = error_lines(r)
        assert "holds 4 recordings" in line and "dataset.raw_dir" in line, line
        assert "p01-pose.mcap" in line
    assert not (tmp_path / "out" / "manifest.json").exists()
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_split_named_folder_is_one_bag_and_gaps_are_named(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    for i in range(3):
        _session(bag / f"run_{i}.mcap", (1_700_000_000 + i) * S, n=20)
    info = inspect_json(bag)
    assert info["topics"]["/joint_states"]["messages"] == 60
    assert info["problems"] == []
    (bag / "run_1.mcap").rename(bag / "run_7.mcap")
    r = cli("inspect", bag)
    (line,) = error_lines(r)
    assert "holds 3 recordings" in line and "indices [0, 2, 7] are not 0..2" in line, line


# --- 2. rosbag2 .db3: bad rows dropped, a cut-short file salvaged ----------------------------


def _db3(path: Path, n: int, *, strict: bool = True) -> None:
    """Write a rosbag2-style database of n std_msgs/String rows, 1 ms apart."""
    null = "NOT NULL" if strict else ""
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT "
                "NULL, serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL)")
    con.execute(f"CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER {null}, "
                f"timestamp INTEGER {null}, data BLOB {null})")  # fmt: skip
    con.execute("CREATE INDEX timestamp_idx ON messages (timestamp ASC)")
    con.execute("INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String', 'cdr', '')")
    con.executemany(
        "INSERT INTO messages(topic_id, timestamp, data) VALUES (1, ?, ?)",
        ((S + i * MS, _string_cdr(f"hello {i} " * 20)) for i in range(n)),
    )
    con.commit()
    con.close()


def test_db3_bad_rows_are_counted_drops(tmp_path: Path) -> None:
    db = tmp_path / "rows.db3"
    _db3(db, 100, strict=False)
    con = sqlite3.connect(db)
    con.execute("UPDATE messages SET data = NULL WHERE id = 10")
    con.execute("UPDATE messages SET timestamp = 'noon' WHERE id = 20")
    con.execute("UPDATE messages SET data = 'text, not a blob' WHERE id = 30")
    con.commit()
    con.close()
    info = inspect_json(db)
    assert info["topics"]["/chatter"]["messages"] == 97
    s = info["salvage"]
    assert s["damaged"] and not s["truncated"]
    assert s["dropped"] == {"row_data_not_blob": 2, "row_timestamp_not_integer": 1}
    assert "1 message(s) dropped: row_timestamp_not_integer" in info["problems"]
    r = cli("inspect", db)
    assert "problems: none" not in r.stdout and "row_data_not_blob" in r.stdout


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.95])
def test_cut_short_db3_is_salvaged_up_to_the_damage(tmp_path: Path, fraction: float) -> None:
    full = tmp_path / "full.db3"
    _db3(full, 3000)
    data = full.read_bytes()
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: int(len(data) * fraction)])
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    r = cli("inspect", "--json", cut, env={**os.environ, "TMPDIR": str(scratch)})
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    info = json.loads(r.stdout)
    n = info["topics"]["/chatter"]["messages"]
    assert 0.5 * fraction * 3000 < n < 3000  # most rows before the cut, none invented
    assert info["topics"]["/chatter"]["first_ns"] == S
    assert info["topics"]["/chatter"]["last_ns"] == S + (n - 1) * MS  # a prefix in time order
    s = info["salvage"]
    assert s["truncated"] and "pages its header declares" in s["reason"]
    assert "database damaged after" in s["reason"] or n == s["messages_read"]
    assert any(p.startswith("damaged file, salvaged") for p in info["problems"])
    assert cut.read_bytes() == data[: int(len(data) * fraction)]  # the input is untouched
    assert list(scratch.iterdir()) == []  # the salvage copy is gone


def test_damaged_db3_page_keeps_rows_before_it(tmp_path: Path) -> None:
    db = tmp_path / "flip.db3"
    _db3(db, 3000)
    data = bytearray(db.read_bytes())
    page = 4096
    mid = (len(data) // page // 2) * page
    data[mid : mid + page] = random.Random(5).randbytes(page)
    db.write_bytes(bytes(data))
    info = inspect_json(db)
    n = info["topics"]["/chatter"]["messages"]
    s = info["salvage"]
    assert 0 < n < 3000 and s["truncated"] and s["messages_read"] == n
    assert "database damaged after" in s["reason"] or "counts unknown" in " ".join(s["problems"])


# --- 2. ROS 1: a damaged chunk is skipped, every error has a reason ---------------------------


def _ros1(path: Path, n: int, compression: str) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    string = store.types["std_msgs/msg/String"]
    writer = Writer(path)
    writer.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    writer.chunk_threshold = 4096
    with writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(n):
            data = store.serialize_ros1(string(data=f"message {i:05d} " + "x" * 100), conn.msgtype)
            writer.write(conn, S + i * MS, data)


def _chunk_positions(path: Path) -> list[int]:
    with open_recording(path) as rec:
        return [i.pos for i in rec._infos]  # type: ignore[attr-defined]


def test_ros1_damaged_chunk_is_skipped_and_counted(tmp_path: Path) -> None:
    bag = tmp_path / "s.bag"
    _ros1(bag, 400, "bz2")
    chunks = _chunk_positions(bag)
    assert len(chunks) > 5
    data = bytearray(bag.read_bytes())
    at = chunks[3] + (chunks[4] - chunks[3]) // 2  # inside chunk 3's compressed data
    data[at] ^= 0xFF
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    info = inspect_json(bad)
    s = info["salvage"]
    n = info["topics"]["/chatter"]["messages"]
    assert s["skipped_chunks"] == 1 and s["skipped_by_reason"] == {"bad_compression": 1}
    assert 300 < n < 400 and n == s["messages_read"]
    assert len(s["lost_time_ranges"]) == 1
    assert "1 chunk(s) skipped: bad_compression" in info["problems"]


def _flip_outcomes(src: bytes, tmp: Path, seed: int) -> tuple[dict[str, int], int]:
    """Flip one bit at 32 random places; return outcome counts and the messages kept in all."""
    rng = random.Random(seed)
    outcomes, kept = {"read": 0, "salvaged": 0, "refused": 0}, 0
    for k in range(32):
        data = bytearray(src)
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        path = tmp / f"f{k}.bag"
        path.write_bytes(bytes(data))
        try:
            with open_recording(path) as rec:
                rec.channels()
                n = sum(1 for _ in rec.messages())
                s = rec.salvage
                assert n == s.messages_read
                assert not s.skipped_chunks or s.reason, s  # a skipped chunk has its reason
            outcomes["salvaged" if s.damaged else "read"] += 1
            kept += n
        except ReachcastError as err:
            reason = str(err).split(": ", 1)[1] if ": " in str(err) else ""
            assert reason.strip() and not reason.rstrip().endswith(":"), str(err)
            outcomes["refused"] += 1
    return outcomes, kept


def test_ros1_byte_flips_give_reasons(tmp_path: Path) -> None:
    """32 one-bit flips each of a real one-chunk bz2 bag and of a 25-chunk bag: read, salvaged
    with the damaged chunk skipped, or (only for the bag header) one error with a reason."""
    real, _ = _flip_outcomes((BAGS / "rosbag.js/example-bz2.bag").read_bytes(), tmp_path, 11)
    assert sum(real.values()) == 32 and real["refused"] <= 4, real
    bag = tmp_path / "many.bag"
    _ros1(bag, 400, "bz2")
    assert len(_chunk_positions(bag)) >= 10
    many, kept = _flip_outcomes(bag.read_bytes(), tmp_path, 12)
    assert many["refused"] <= 4 and many["salvaged"] > 0, many
    assert kept >= 0.8 * 400 * (32 - many["refused"]), kept  # one chunk lost, not the bag


def test_ros1_bag_cut_short_is_walked(tmp_path: Path) -> None:
    """A bag cut before its index (a recorder killed): its complete chunks, marked truncated."""
    bag = tmp_path / "full.bag"
    _ros1(bag, 400, "lz4")
    chunks = _chunk_positions(bag)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[: chunks[6] + 40])
    info = inspect_json(cut)
    s = info["salvage"]
    n = info["topics"]["/chatter"]["messages"]
    assert 0 < n < 400 and s["truncated"] and s["messages_read"] == n
    assert "bag index damaged" in " ".join(s["problems"]) or "no index" in " ".join(s["problems"])
    with open_recording(bag) as rec:
        first = [m.log_time for m in rec.messages()][:n]
    assert info["topics"]["/chatter"]["last_ns"] == first[-1]  # every message of 6 chunks


# --- 3. memory bounded whatever a file claims -------------------------------------------------

_WRAP = (
    "import resource, subprocess, sys\n"
    "r = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
    "sys.stdout.write(r.stdout); sys.stderr.write(r.stderr)\n"
    "print('maxrss_kib', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
    "sys.exit(r.returncode)\n"
)


def _honest_gib_chunk(t: int) -> bytes:
    """A chunk of one JointState-topic message of 1 GiB of zeros: true size, true CRC, zstd."""
    payload = 1 << 30
    head = struct.pack("<BQ", 5, 22 + payload) + struct.pack("<HIQQ", 1, 0, t, t)
    comp = zstandard.ZstdCompressor(level=1).compressobj(size=len(head) + payload)
    out, crc = [comp.compress(head)], zlib.crc32(head)
    zeros = bytes(1 << 20)
    for _ in range(payload >> 20):
        out.append(comp.compress(zeros))
        crc = zlib.crc32(zeros, crc)
    out.append(comp.flush())
    data = b"".join(out)
    body = struct.pack("<QQQI", t, t, len(head) + payload, crc) + _s("zstd")
    return _rec(6, body + struct.pack("<Q", len(data)) + data)


@pytest.fixture(scope="module")
def gib_chunk() -> bytes:
    return _honest_gib_chunk(0)


def test_four_honest_gib_chunks_stay_under_1gb(tmp_path: Path, gib_chunk: bytes) -> None:
    defs = _schema(1, "sensor_msgs/msg/JointState") + _channel(1, 1, "/joint_states")
    tail = _rec(6, gib_chunk[9:])  # the same chunk bytes, four times (times inside are equal)
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(_mcap(defs + tail * 4 + _message(1, S, b"\0" * 8)))
    assert bomb.stat().st_size < 1 << 20
    outputs = []
    for args in (("inspect", "--json", bomb), ("ingest", bomb, "-o", tmp_path / "out")):
        r = subprocess.run([PY, "-c", _WRAP, PY, "-m", "stages.cli", *map(str, args)], cwd=ROOT,
                           text=True, capture_output=True, timeout=300)  # fmt: skip
        assert "Traceback" not in r.stderr, r.stderr
        lines = r.stdout.strip().splitlines()
        peak_mib = int(lines[-1].split()[1]) / 1024
        print(f"{args[0]}: peak RSS {peak_mib:.0f} MiB")
        assert peak_mib < 1000, f"{args[0]}: peak RSS {peak_mib:.0f} MiB"
        assert r.returncode == 0, r.stderr
        outputs.append("\n".join(lines[:-1]))
    s = json.loads(outputs[0])["salvage"]
    assert s["skipped_chunks"] == 4 and s["skipped_by_reason"] == {"too_large": 4}, s
    assert s["lost_time_ranges"] == [[0, 0]] * 4 and s["messages_read"] == 1
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["salvage"]["skipped_chunks"] == 4


def _full_chunk(t: int) -> bytes:
    """A chunk just under the 128 MiB cap that is really read: 1 MiB of noise repeated, zstd with
    long-distance matching (ratio ~128x, under the cap), true size and CRC; ~1 MB on disk."""
    payload = (128 << 20) - 64
    block = random.Random(t).randbytes(1 << 20)
    head = struct.pack("<BQ", 5, 22 + payload) + struct.pack("<HIQQ", 1, 0, t, t)
    params = zstandard.ZstdCompressionParameters.from_level(1, enable_ldm=True, window_log=27)
    comp = zstandard.ZstdCompressor(compression_params=params).compressobj(size=22 + 9 + payload)
    out, crc = [comp.compress(head)], zlib.crc32(head)
    for piece in [block] * (payload >> 20) + [block[: payload % (1 << 20)]]:
        out.append(comp.compress(piece))
        crc = zlib.crc32(piece, crc)
    out.append(comp.flush())
    data = b"".join(out)
    body = struct.pack("<QQQI", t, t, len(head) + payload, crc) + _s("zstd")
    return _rec(6, body + struct.pack("<Q", len(data)) + data)


def test_chunks_that_are_read_are_held_one_at_a_time(tmp_path: Path) -> None:
    """Six honest 128 MiB chunks (768 MiB uncompressed): all six read, peak RSS under 1 GB."""
    defs = _schema(1, "sensor_msgs/msg/JointState") + _channel(1, 1, "/joint_states")
    path = tmp_path / "big.mcap"
    path.write_bytes(_mcap(defs + b"".join(_full_chunk(S + k * MS) for k in range(6))))
    assert path.stat().st_size < 10 << 20
    r = subprocess.run([PY, "-c", _WRAP, PY, "-m", "stages.cli", "inspect", "--json", str(path)],
                       cwd=ROOT, text=True, capture_output=True, timeout=300)  # fmt: skip
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    lines = r.stdout.strip().splitlines()
    peak_mib = int(lines[-1].split()[1]) / 1024
    print(f"six 128 MiB chunks: peak RSS {peak_mib:.0f} MiB")
    info = json.loads("\n".join(lines[:-1]))
    assert info["topics"]["/joint_states"]["messages"] == 6
    assert info["topics"]["/joint_states"]["bytes"] == 6 * ((128 << 20) - 64)
    assert not info["salvage"]["damaged"]
    assert peak_mib < 1000, f"peak RSS {peak_mib:.0f} MiB"


def test_a_chunk_compressed_over_1000x_within_the_budget_is_read_whole(tmp_path: Path) -> None:
    """Issue 27, case 10: a valid 640x480 JPEG padded to 50 MB (a zstd ratio over 1000x) shares
    its chunk with CameraInfo and tf. The bound is the chunk's uncompressed bytes against the
    memory budget (128 MiB), not its ratio: every message is read, nothing is salvaged."""
    sys.path.insert(0, str(ROOT / "tests" / "faults"))
    import cv2
    import inject as inj
    import numpy as np

    from stages.io.records import CompressedImage

    _, enc = cv2.imencode(".jpg", np.full((480, 640, 3), 128, np.uint8))  # a flat grey frame
    jpeg = enc.tobytes()
    padded = jpeg + bytes((50 << 20) - len(jpeg))  # decoders stop at the JPEG's end marker
    msgs = inj.session_messages(frames=0, joints=10, glove=10)
    t = msgs[0].log_time
    msgs.append(inj.Message(inj.HAND_TOPIC, CompressedImage(t, t, "camera_b_optical", "jpeg",
                                                            padded), t))  # fmt: skip
    msgs.sort(key=lambda m: m.log_time)
    path = tmp_path / "padded.mcap"
    inj.write(path, msgs, chunk_size=64 << 20)  # one chunk holds the image, CameraInfo and tf
    assert path.stat().st_size < (50 << 20) // 1000  # over 1000x: the old cap refused it
    with open_recording(path) as rec:
        got = list(rec.messages())
        s = rec.salvage
    assert not s.damaged and s.skipped_by_reason == {}
    topics = [m.topic for m in got]
    assert topics.count(inj.HAND_TOPIC) == 1 and inj.HAND_INFO in topics and inj.TF in topics
    assert len(got) == len(msgs)


# --- 4. a FIFO is refused at once -------------------------------------------------------------


@pytest.mark.parametrize("command", ["inspect", "glove", "ingest"])
def test_fifo_is_refused_at_once(tmp_path: Path, command: str) -> None:
    fifo = tmp_path / "rec.mcap"
    os.mkfifo(fifo)
    out = tmp_path / ("out" if command == "ingest" else "out.parquet")
    args = (command, fifo) if command == "inspect" else (command, fifo, "-o", out)
    r = cli(*args, timeout=60)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    (line,) = error_lines(r)
    assert "FIFO" in line and str(fifo) in line, line
    assert not out.exists() or not any(out.iterdir() if out.is_dir() else [out])


# --- 5. fixed drop-reason keys ----------------------------------------------------------------


def test_garbage_payloads_give_fixed_keys_and_a_small_manifest(tmp_path: Path) -> None:
    db = tmp_path / "garbage.db3"
    rng = random.Random(3)
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, "
                "serialization_format TEXT)")
    con.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp "
                "INTEGER, data BLOB)")
    con.execute("INSERT INTO topics VALUES (1, '/joint_states', 'sensor_msgs/msg/JointState', "
                "'cdr')")
    con.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (1, ?, ?)",
                    ((S + i * MS, rng.randbytes(rng.randrange(1, 64))) for i in range(2000)))
    con.commit()
    con.close()
    r = cli("ingest", db, "-o", tmp_path / "out")
    assert "Traceback" not in r.stderr, r.stderr
    manifest = (tmp_path / "out" / "manifest.json").read_text()
    assert len(manifest) < 20_000, len(manifest)
    dropped = json.loads(manifest)["roles"]["joints"]["dropped"]
    assert dropped == {"undecodable:sensor_msgs/msg/JointState": 2000}


# --- 6. a channel redefined mid-file ----------------------------------------------------------


def test_redefined_channel_keeps_its_first_definition(tmp_path: Path) -> None:
    recs = _schema(1, "std_msgs/msg/String") + _channel(1, 1, "/a")
    recs += b"".join(_message(1, S + i * MS, _string_cdr(f"a{i}")) for i in range(5))
    recs += _schema(2, "sensor_msgs/msg/JointState") + _channel(1, 2, "/b")
    recs += b"".join(_message(1, S + (10 + i) * MS, _string_cdr(f"b{i}")) for i in range(3))
    path = tmp_path / "redef.mcap"
    path.write_bytes(_mcap(recs))
    info = inspect_json(path)
    assert set(info["topics"]) == {"/a"} and info["topics"]["/a"]["messages"] == 8
    assert info["topics"]["/a"]["msgtype"] == "std_msgs/msg/String"
    s = info["salvage"]
    assert s["damaged"] and any("channel id 1 redefined" in p for p in s["problems"])
    assert any("channel id 1 redefined" in p for p in info["problems"])


# --- 7 and 8. every loss is listed under problems ---------------------------------------------


def test_inspect_lists_a_skipped_chunk(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    with RecordingWriter(path, chunk_size=2048, compression="none") as w:
        for i in range(300):
            t = S + i * 8 * MS
            w.write("/joint_states", JointState(t, t, ("a", "b"), (i * 0.1, -i * 0.1), (), ()))
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    bad = chunks[4]
    data = bytearray(path.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 3] ^= 0xFF
    damaged = tmp_path / "crc.mcap"
    damaged.write_bytes(bytes(data))
    r = cli("inspect", damaged)
    assert r.returncode == 0, r.stderr
    assert "problems: none" not in r.stdout
    assert "1 chunk(s) skipped: crc_mismatch" in r.stdout
    info = inspect_json(damaged)
    s = info["salvage"]
    assert s["reason"] == "crc_mismatch" and s["skipped_by_reason"] == {"crc_mismatch": 1}
    lost = sum(bad.message_start_time <= S + i * 8 * MS <= bad.message_end_time
               for i in range(300))  # fmt: skip
    assert 0 < lost < 300 and info["topics"]["/joint_states"]["messages"] == 300 - lost
    assert s["lost_time_ranges"] == [[bad.message_start_time, bad.message_end_time]]


def test_every_kind_of_loss_is_damage(tmp_path: Path) -> None:
    """Times past int64 and messages on undeclared channels: dropped, counted, damaged."""
    recs = _schema(1, "std_msgs/msg/String") + _channel(1, 1, "/a")
    recs += b"".join(_message(1, S + i * MS, _string_cdr("x")) for i in range(4))
    recs += _message(1, 2**63 + 5, _string_cdr("late"))
    recs += _message(9, S + 9 * MS, _string_cdr("nobody"))
    path = tmp_path / "odd.mcap"
    path.write_bytes(_mcap(recs))
    info = inspect_json(path)
    assert info["topics"]["/a"]["messages"] == 4
    s = info["salvage"]
    assert s["damaged"] and s["dropped"] == {"time_beyond_int64": 1, "undeclared_channel": 1}
    assert set(s["dropped"]) <= DROP_REASONS and set(s["skipped_by_reason"]) <= CHUNK_REASONS


def test_shared_real_bags_still_read(tmp_path: Path) -> None:
    """The real bz2/lz4/unsorted ROS 1 bags read in full and clean through the CLI."""
    for name, n in (("example-bz2.bag", 8647), ("example-lz4.bag", 8647),
                    ("example-unsorted-chunks.bag", None)):  # fmt: skip
        src = BAGS / "rosbag.js" / name
        if not src.exists():
            pytest.skip("external bags not present")
        copy = tmp_path / name
        shutil.copy(src, copy)
        info = inspect_json(copy)
        assert info["problems"] == [] and not info["salvage"]["damaged"]
        total = sum(t["messages"] for t in info["topics"].values())
        assert n is None or total == n
