"""Write MCAP recordings (profile "ros2") holding real ROS 2 CDR messages built from records.

Each record type's CDR (little-endian, encapsulation 00 01 00 00, fields aligned from the end of
that header) is packed by one precompiled struct.Struct per layout: constant parts (frame ids,
formats, joint names) are encoded once and cached, and image payloads are never copied before
the chunk is assembled. The MCAP container is laid out here, record for record as mcap's own
Writer lays it out (chunks with message indexes, the summary with schemas, channels, statistics,
chunk indexes and summary offsets, CRCs): a file has the bytes mcap.writer.Writer writes for the
same calls (tests/io/test_writer.py checks it), and the same calls give the same bytes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from stages.core import interrupts
from stages.core.errors import RecordingError
from stages.io.msgdefs import msgdef
from stages.io.records import (
    CameraInfo,
    CompressedImage,
    Image,
    JointState,
    Record,
    Text,
    TFMessage,
)

LIBRARY = "reachcast"  # fixed, so the bytes do not depend on library versions
COMPRESSIONS = ("lz4", "none", "zstd")
ZSTD_LEVEL = 3  # zstandard.compress's default, the level mcap's Writer uses
_NS = 1_000_000_000

Buffers = tuple[bytes, ...]  # one message's CDR, in pieces (an image payload is its own piece)

# ---------------------------------------------------------------------------------------------
# CDR

_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: CDR, little-endian, no options
_U32 = struct.Struct("<I")
_TEXT_HEAD = struct.Struct("<4sI")  # std_msgs/String: header, string length (with its NUL)
_SIZES = {"s": 1, "B": 1, "?": 1, "i": 4, "I": 4, "d": 8}

# A layout: (struct code, count, alignment) per field; "s" is a pre-encoded blob passed whole.
Layout = tuple[tuple[str, int, int], ...]


@lru_cache(maxsize=512)
def _compiled(layout: Layout) -> struct.Struct:
    """Return the Struct packing the encapsulation header then `layout` with CDR alignment.

    Offsets count from the end of the 4-byte header; a field of count 0 writes nothing and so
    is not aligned (as an empty sequence's elements are not). Padding bytes are zeros.
    """
    fmt, off = ["<4s"], 0
    for code, count, align in layout:
        if count:
            pad = -off % align
            if pad:
                fmt.append(f"{pad}x")
            off += pad + count * _SIZES[code]
        fmt.append(f"{count}{code}")
    return struct.Struct("".join(fmt))


@lru_cache(maxsize=1024)
def _string(s: str) -> bytes:
    """Return a CDR string (uint32 length with the NUL, UTF-8 bytes, NUL); starts 4-aligned."""
    b = s.encode()
    return _U32.pack(len(b) + 1) + b + b"\0"


@lru_cache(maxsize=256)
def _strings(names: tuple[str, ...]) -> bytes:
    """Return the elements of a CDR string[] (after its count): each string 4-aligned."""
    out = b""
    for n in names:
        out += b"\0" * (-len(out) % 4) + _string(n)
    return out


def _stamp(stamp: int) -> tuple[int, int]:
    """Split integer ns into builtin_interfaces/Time (sec, nanosec)."""
    return divmod(int(stamp), _NS)


def _payload(data: Any) -> bytes:
    """Return image bytes as they are (bytes are immutable) or a copy of any other buffer."""
    return data if type(data) is bytes else bytes(data)


_HEADER: Layout = (("i", 1, 4), ("I", 1, 4))  # the stamp; the frame id blob follows


def _compressed_image(r: CompressedImage) -> Buffers:
    fid, fmt = _string(r.frame_id), _string(r.format)
    data = _payload(r.data)
    s = _compiled((*_HEADER, ("s", len(fid), 4), ("s", len(fmt), 4), ("I", 1, 4)))
    return s.pack(_CDR_LE, *_stamp(r.stamp), fid, fmt, len(data)), data


def _image(r: Image) -> Buffers:
    fid, enc = _string(r.frame_id), _string(r.encoding)
    data = _payload(r.data)
    s = _compiled(
        (*_HEADER, ("s", len(fid), 4), ("I", 2, 4), ("s", len(enc), 4), ("B", 1, 1), ("I", 2, 4))
    )
    head = s.pack(
        _CDR_LE, *_stamp(r.stamp), fid, r.height, r.width, enc, r.is_bigendian, r.step, len(data)
    )
    return head, data


def _camera_info(r: CameraInfo) -> Buffers:
    fid, model = _string(r.frame_id), _string(r.distortion_model)
    if (len(r.k), len(r.r), len(r.p)) != (9, 9, 12):
        raise ValueError(f"CameraInfo k, r, p need 9, 9, 12 values: {len(r.k), len(r.r), len(r.p)}")
    nd = len(r.d)
    s = _compiled(
        (*_HEADER, ("s", len(fid), 4), ("I", 2, 4), ("s", len(model), 4), ("I", 1, 4),
         ("d", nd, 8), ("d", 30, 8), ("I", 6, 4), ("?", 1, 1))
    )  # fmt: skip
    sec, nanosec = _stamp(r.stamp)
    # binning_x, binning_y, roi (x_offset, y_offset, height, width) 0, do_rectify False
    return (
        s.pack(_CDR_LE, sec, nanosec, fid, r.height, r.width, model, nd,
               *r.d, *r.k, *r.r, *r.p, 0, 0, 0, 0, 0, 0, False),
    )  # fmt: skip


_EMPTY_ID = _string("")  # JointState carries no frame id


def _joint_state(r: JointState) -> Buffers:
    names = _strings(tuple(r.name))
    p, v, e = r.position, r.velocity, r.effort
    s = _compiled(
        (*_HEADER, ("s", len(_EMPTY_ID), 4), ("I", 1, 4), ("s", len(names), 4),
         ("I", 1, 4), ("d", len(p), 8), ("I", 1, 4), ("d", len(v), 8),
         ("I", 1, 4), ("d", len(e), 8))
    )  # fmt: skip
    sec, nanosec = _stamp(r.stamp)
    return (
        s.pack(_CDR_LE, sec, nanosec, _EMPTY_ID, len(r.name), names,
               len(p), *p, len(v), *v, len(e), *e),
    )  # fmt: skip


def _text(r: Text) -> Buffers:
    b = r.data.encode()
    return _TEXT_HEAD.pack(_CDR_LE, len(b) + 1), b, b"\0"


def _tf_message(r: TFMessage) -> Buffers:
    layout: list[tuple[str, int, int]] = [("I", 1, 4)]
    args: list[Any] = [_CDR_LE, len(r.transforms)]
    for t in r.transforms:
        parent, child = _string(t.parent), _string(t.child)
        layout += [*_HEADER, ("s", len(parent), 4), ("s", len(child), 4), ("d", 7, 8)]
        args += [*_stamp(t.stamp), parent, child, *t.translation, *t.rotation]
    return (_compiled(tuple(layout)).pack(*args),)


# record class -> (ROS 2 type name, record -> CDR pieces)
_TYPES: dict[type, tuple[str, Callable[[Any], Buffers]]] = {
    CompressedImage: ("sensor_msgs/msg/CompressedImage", _compressed_image),
    Image: ("sensor_msgs/msg/Image", _image),
    CameraInfo: ("sensor_msgs/msg/CameraInfo", _camera_info),
    JointState: ("sensor_msgs/msg/JointState", _joint_state),
    Text: ("std_msgs/msg/String", _text),
    TFMessage: ("tf2_msgs/msg/TFMessage", _tf_message),
}


def ros2_type(record: Record) -> str:
    """Return the ROS 2 type name a record is written as."""
    try:
        return _TYPES[type(record)][0]
    except KeyError:
        raise TypeError(f"not a writable record: {type(record).__name__}") from None


def serialize_cdr(record: Record) -> bytes:
    """Return a record's ROS 2 CDR message bytes (what write() stores as the message data)."""
    if type(record) not in _TYPES:
        ros2_type(record)  # raises TypeError
    return b"".join(_TYPES[type(record)][1](record))


# ---------------------------------------------------------------------------------------------
# MCAP

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT_INDEX, _OP_STATISTICS = 7, 8, 0x0A, 0x0B
_OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0D, 0x0E, 0x0F
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log, publish time
_MESSAGE_HEAD = 2 + 4 + 8 + 8
_OPLEN = struct.Struct("<BQ")
_SUMMARY_OFFSET = struct.Struct("<BQBQQ")
_FOOTER_HEAD = struct.Struct("<BQQQ")


def _prefixed(s: str | bytes) -> bytes:
    b = s.encode() if isinstance(s, str) else s
    return _U32.pack(len(b)) + b


def _record(opcode: int, *fields: bytes) -> bytes:
    body = b"".join(fields)
    return _OPLEN.pack(opcode, len(body)) + body


def _compressor(compression: str) -> tuple[str, Callable[[bytes], bytes] | None]:
    """Return the chunk compression name MCAP records and its one-shot compressor."""
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == "lz4":
        import lz4.frame

        return "lz4", lz4.frame.compress
    return "", None


class RecordingWriter:
    """Stream records into an MCAP file; same calls give the same bytes."""

    def __init__(
        self, path: str | Path, *, chunk_size: int = 1 << 20, compression: str = "zstd"
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}: {compression!r}")
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._compression, self._compress = _compressor(compression)
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        except OSError as err:
            raise RecordingError(self.path, f"cannot create file: {err.strerror}") from err
        self._pos = 0  # bytes written to the file
        self._schemas: dict[str, int] = {}  # schema key -> schema id
        self._schema_records: list[bytes] = []
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type)
        self._channel_records: list[bytes] = []
        self._sequence: dict[str, int] = {}  # topic -> next sequence number
        # the chunk being built: its records' pieces, size, message count, times, indexes
        self._parts: list[bytes] = []
        self._size = 0
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._index: dict[int, list[int]] = {}  # channel id -> [log time, offset, ...]
        # statistics and the chunk indexes
        self._messages = 0
        self._start = self._end = 0
        self._counts: dict[int, int] = {}  # channel id -> messages
        self._chunk_indexes: list[bytes] = []
        self._closed = False
        self._emit(MAGIC, _record(_OP_HEADER, _prefixed("ros2"), _prefixed(LIBRARY)))

    def _emit(self, *pieces: bytes) -> None:
        for p in pieces:
            self._file.write(p)
            self._pos += len(p)

    def _add_to_chunk(self, record: bytes) -> None:
        """Add a schema or channel record to the chunk (as mcap's Writer does)."""
        self._parts.append(record)
        self._size += len(record)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _schema(self, key: str, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._schemas[key] = len(self._schemas) + 1
            rec = _record(
                _OP_SCHEMA, struct.pack("<H", sid), _prefixed(name), _prefixed(encoding),
                _prefixed(data),
            )  # fmt: skip
            self._schema_records.append(rec)
            self._add_to_chunk(rec)
        return sid

    def _channel(self, topic: str, key: str, encoding: str, sid: int) -> int:
        cid = len(self._channels) + 1
        self._channels[topic] = (cid, key)
        # no channel metadata: its map is empty (byte length 0)
        rec = _record(
            _OP_CHANNEL, struct.pack("<HH", cid, sid), _prefixed(topic), _prefixed(encoding),
            _U32.pack(0),
        )  # fmt: skip
        self._channel_records.append(rec)
        self._add_to_chunk(rec)
        return cid

    def _ros2_channel(self, topic: str, msgtype: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msgtype:
                raise ValueError(f"topic {topic} already carries {known[1]}, not {msgtype}")
            return known[0]
        sid = self._schema(msgtype, msgtype, "ros2msg", msgdef(msgtype).encode())
        return self._channel(topic, msgtype, "cdr", sid)

    def _add(self, topic: str, cid: int, log_time: int, data: Buffers) -> None:
        interrupts.check()  # inside a staged write, a held signal ends it here, between messages
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        n = sum(map(len, data))
        if self._messages == 0 or log_time < self._start:
            self._start = log_time
        if log_time > self._end:
            self._end = log_time
        self._counts[cid] = self._counts.get(cid, 0) + 1
        self._messages += 1
        if self._chunk_messages == 0 or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        self._chunk_messages += 1
        index = self._index.get(cid)
        if index is None:
            index = self._index[cid] = []
        index += (log_time, self._size)
        self._parts.append(
            _MESSAGE.pack(_OP_MESSAGE, _MESSAGE_HEAD + n, cid, seq, log_time, log_time)
        )
        self._parts += data
        self._size += 9 + _MESSAGE_HEAD + n
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Write the chunk (one compressor call) and its message indexes; start a new one."""
        if self._chunk_messages == 0:
            return  # schema and channel records wait for the chunk of the next message
        data = b"".join(self._parts)
        packed = data if self._compress is None else self._compress(data)
        name = self._compression.encode()
        head = struct.pack(
            f"<BQQQQII{len(name)}sQ", _OP_CHUNK, 40 + len(name) + len(packed),
            self._chunk_start, self._chunk_end, len(data), zlib.crc32(data), len(name), name,
            len(packed),
        )  # fmt: skip
        chunk_offset = self._pos
        self._emit(head, packed)
        index_offset = self._pos
        offsets, indexes = [], []
        at = index_offset
        for cid, flat in self._index.items():
            offsets.append(struct.pack("<HQ", cid, at))
            rec = struct.pack(
                f"<BQHI{len(flat)}Q", _OP_MESSAGE_INDEX, 6 + 8 * len(flat), cid, 8 * len(flat),
                *flat,
            )  # fmt: skip
            indexes.append(rec)
            at += len(rec)
        self._emit(b"".join(indexes))
        times = (self._chunk_start, self._chunk_end, chunk_offset, index_offset - chunk_offset)
        self._chunk_indexes.append(
            _record(
                _OP_CHUNK_INDEX,
                struct.pack("<QQQQI", *times, 10 * len(offsets)),
                *offsets,
                struct.pack("<Q", at - index_offset),
                _prefixed(name),
                struct.pack("<QQ", len(packed), len(data)),
            )
        )
        self._parts, self._size, self._index = [], 0, {}
        self._chunk_messages = self._chunk_start = self._chunk_end = 0

    def write(self, topic: str, record: Record, *, log_time: int | None = None) -> None:
        """Write one record as its ROS 2 type; log_time (int ns) defaults to record.log_time."""
        kind = _TYPES.get(type(record))
        if kind is None:
            raise TypeError(f"not a writable record: {type(record).__name__}")
        cid = self._ros2_channel(topic, kind[0])
        log = int(record.log_time if log_time is None else log_time)
        self._add(topic, cid, log, kind[1](record))

    def write_json(
        self, topic: str, obj_bytes: bytes, *, log_time: int, schema_name: str = "json"
    ) -> None:
        """Write one JSON-encoded message (message_encoding "json"); log_time in int ns."""
        known = self._channels.get(topic)
        if known is None:
            key = "json:" + schema_name
            sid = self._schema(key, schema_name, "jsonschema", b"{}")
            known = (self._channel(topic, key, "json", sid), key)
        elif not known[1].startswith("json:"):
            raise ValueError(f"topic {topic} already carries {known[1]}, not JSON")
        self._add(topic, known[0], int(log_time), (_payload(obj_bytes),))

    def _summary(self, start: int) -> tuple[bytes, int]:
        """Return the summary section starting at file offset `start` and its offsets' start."""
        groups = [
            (_OP_SCHEMA, b"".join(self._schema_records)),
            (_OP_CHANNEL, b"".join(self._channel_records)),
            (_OP_STATISTICS, _record(
                _OP_STATISTICS,
                struct.pack("<QHIIIIQQI", self._messages, len(self._schemas), len(self._channels),
                            0, 0, len(self._chunk_indexes), self._start, self._end,
                            10 * len(self._counts)),
                *(struct.pack("<HQ", cid, n) for cid, n in self._counts.items()),
            )),
            (_OP_CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (_OP_ATTACHMENT_INDEX, b""),  # none: an empty group, still given its offset
            (_OP_METADATA_INDEX, b""),
        ]  # fmt: skip
        at, offsets = start, []
        for opcode, body in groups:
            offsets.append(_SUMMARY_OFFSET.pack(_OP_SUMMARY_OFFSET, 17, opcode, at, len(body)))
            at += len(body)
        return b"".join(body for _, body in groups) + b"".join(offsets), at

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish_chunk()
            self._emit(_record(_OP_DATA_END, _U32.pack(0)))  # no data section CRC
            start = self._pos
            summary, offsets_start = self._summary(start)
            crc = zlib.crc32(_FOOTER_HEAD.pack(_OP_FOOTER, 20, start, offsets_start),
                             zlib.crc32(summary))  # fmt: skip
            footer = _FOOTER_HEAD.pack(_OP_FOOTER, 20, start, offsets_start) + _U32.pack(crc)
            self._emit(summary, footer, MAGIC)
        finally:
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
