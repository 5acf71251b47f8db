"""Read ROS 1 v2.0 bags chunk by chunk: a damaged chunk is skipped and counted, never fatal.

A bag is a header record (op 3: index_pos, conn_count, chunk_count), then chunk records (op 5,
bz2 / lz4 / none) each followed by index records (op 4), then at index_pos the connection
(op 7) and chunk-info (op 6) records. With a sound index, chunks are read in start-time order
and merged into log-time order; without one (a bag never closed, a damaged index) the file is
walked record by record in file order. Every record is bounds-checked here (no third-party
parser holds the file), and a chunk's decompression is bounded (stages.io.chunks).
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from operator import attrgetter
from pathlib import Path
from typing import BinaryIO, NamedTuple

from stages.core.errors import RecordingError
from stages.io.base import ChannelInfo, Recording, Salvage, merge_channels, normalise_type
from stages.io.chunks import MAX_CHUNK_BYTES, Buffer, ChunkError, decompress, merge_ordered
from stages.io.records import RawMessage

MAGIC = b"#ROSBAG V2.0\n"
MSGDATA, BAGHEADER, IDXDATA, CHUNK, CHUNK_INFO, CONNECTION = 2, 3, 4, 5, 6, 7
MAX_HEADER_BYTES = 1 << 20  # a record header (field list) larger than this is damage
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + (1 << 20)
_COMPRESSION = {"none": "", "bz2": "bz2", "lz4": "lz4"}
_U32 = struct.Struct("<I")


class _Info(NamedTuple):
    pos: int  # of the chunk record in the file
    start: int  # ns
    end: int  # ns
    conns: frozenset[int]


def _topic(name: str) -> str:
    """Return the topic as rosbags names it: a leading '/' kept, empty segments dropped."""
    return "/" * name.startswith("/") + "/".join(x for x in name.split("/") if x)


def _fields(buf: Buffer, pos: int, end: int) -> dict[bytes, bytes]:
    """Parse a header's `len name=value` fields in buf[pos:end]; raise ChunkError if broken."""
    out: dict[bytes, bytes] = {}
    while pos < end:
        if pos + 4 > end:
            raise ChunkError("malformed_record", "header field length cut short")
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + n > end:
            raise ChunkError("malformed_record", "header field runs past its header")
        name, sep, value = bytes(buf[pos : pos + n]).partition(b"=")
        if not sep:
            raise ChunkError("malformed_record", "header field without '='")
        out[name] = value
        pos += n
    return out


def _int(fields: dict[bytes, bytes], name: str, size: int) -> int:
    v = fields.get(name.encode())
    if v is None or len(v) != size:
        raise ChunkError("malformed_record", f"header field '{name}' missing or not {size} bytes")
    return int.from_bytes(v, "little")


def _time(fields: dict[bytes, bytes], name: str) -> int:
    v = fields.get(name.encode())
    if v is None or len(v) != 8:
        raise ChunkError("malformed_record", f"time field '{name}' missing or not 8 bytes")
    sec, nsec = struct.unpack("<II", v)
    return sec * 1_000_000_000 + nsec


def _text(fields: dict[bytes, bytes], name: str) -> str:
    v = fields.get(name.encode())
    if v is None:
        raise ChunkError("malformed_record", f"header field '{name}' missing")
    try:
        return v.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ChunkError("malformed_record", f"header field '{name}' is not UTF-8") from err


def _op(fields: dict[bytes, bytes]) -> int:
    return _int(fields, "op", 1)


def _conn(rec: dict[bytes, bytes], data: bytes) -> tuple[int, tuple[str, str]]:
    """Return (conn id, (topic, ROS 2 type)) of a connection record."""
    topic = _topic(_text(rec, "topic"))
    return _int(rec, "conn", 4), (topic, normalise_type(_text(_fields(data, 0, len(data)), "type")))


class Ros1Recording(Recording):
    """A ROS 1 .bag file: chunks in time order through the index, or walked when it is lost."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self._conns: dict[int, tuple[str, str]] = {}  # conn id -> (topic, ROS 2 type)
        self._counts: dict[int, int] = {}  # conn id -> messages, from the chunk infos
        self._infos: list[_Info] = []
        self._open_notes: list[str] = []
        self._indexed = False
        self._scanned: list[ChannelInfo] | None = None
        self._redefined: set[int] = set()  # connection ids noted as redefined (this pass)
        self._iterating = False
        try:
            self.size = path.stat().st_size
            self._f: BinaryIO = open(path, "rb")  # noqa: SIM115  (closed by close())
        except OSError as err:
            raise RecordingError(path, f"cannot read file: {err.strerror or err}") from err
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise
        self.log_time_ordered = self._indexed

    def _read(self, at: int, n: int) -> bytes:
        self._f.seek(at)
        return self._f.read(n)

    def _record(self, pos: int) -> tuple[dict[bytes, bytes], int, int]:
        """Return (header fields, data offset, data length) of the record at pos."""
        size = self.size
        raw = self._read(pos, 4)
        if len(raw) < 4:
            raise ChunkError("malformed_record", f"file ends inside a record header at byte {pos}")
        (n,) = _U32.unpack(raw)
        if n > MAX_HEADER_BYTES or pos + 4 + n + 4 > size:
            raise ChunkError("malformed_record",
                             f"record header at byte {pos} claims {n} bytes, "
                             f"{max(size - pos - 8, 0)} remain")  # fmt: skip
        head = self._f.read(n)
        fields = _fields(head, 0, n)
        (dlen,) = _U32.unpack(self._f.read(4))
        data_at = pos + 8 + n
        if data_at + dlen > size:
            raise ChunkError("malformed_record",
                             f"record at byte {pos} needs {dlen} data bytes, "
                             f"{size - data_at} remain")  # fmt: skip
        return fields, data_at, dlen

    def _open(self) -> None:
        if self._read(0, len(MAGIC)) != MAGIC:
            raise RecordingError(self.path, "not a ROS 1 v2.0 bag (bad magic line)")
        try:
            fields, at, n = self._record(len(MAGIC))
            if _op(fields) != BAGHEADER:
                raise ChunkError("malformed_record", "the first record is not the bag header")
            index_pos = _int(fields, "index_pos", 8)
            conn_count = _int(fields, "conn_count", 4)
            chunk_count = _int(fields, "chunk_count", 4)
        except ChunkError as err:
            raise RecordingError(self.path, f"damaged ROS 1 bag header: {err}") from err
        if fields.get(b"encryptor"):
            raise RecordingError(self.path, "encrypted ROS 1 bag: not supported")
        self._first = at + n  # the first record after the bag header
        if conn_count == chunk_count == 0 and len(MAGIC) < index_pos <= self.size:
            self._indexed = True  # an empty bag, closed cleanly
            return
        if index_pos == 0 or index_pos >= self.size:
            self._open_notes.append("bag has no index (recording not closed?): read record "
                                    "by record")  # fmt: skip
            return
        try:
            self._read_index(index_pos, conn_count, chunk_count)
        except ChunkError as err:
            self._conns.clear()
            self._counts.clear()
            self._open_notes.append(f"bag index damaged ({err}): read record by record")
            return
        self._indexed = True

    def _read_index(self, pos: int, conn_count: int, chunk_count: int) -> None:
        for _ in range(conn_count):
            fields, at, n = self._record(pos)
            if _op(fields) != CONNECTION:
                raise ChunkError("malformed_record", f"record at byte {pos} is not a connection")
            cid, ch = _conn(fields, self._read(at, n))
            self._define(cid, ch)
            pos = at + n
        infos = []
        for _ in range(chunk_count):
            fields, at, n = self._record(pos)
            if _op(fields) != CHUNK_INFO or _int(fields, "ver", 4) != 1:
                raise ChunkError("malformed_record", f"record at byte {pos} is not a chunk info")
            count = _int(fields, "count", 4)
            if n != 8 * count:
                raise ChunkError("malformed_record", f"chunk info at byte {pos}: bad length")
            pairs = struct.unpack(f"<{2 * count}I", self._read(at, n))
            for cid, k in zip(pairs[::2], pairs[1::2], strict=True):
                self._counts[cid] = self._counts.get(cid, 0) + k
            start = _time(fields, "start_time") if count else 0
            end = _time(fields, "end_time") if count else 0
            infos.append(_Info(_int(fields, "chunk_pos", 8), start, end, frozenset(pairs[::2])))
            pos = at + n
        self._infos = sorted(infos, key=attrgetter("start", "pos"))

    def _define(self, cid: int, ch: tuple[str, str]) -> None:
        """Keep a connection's first definition; a different one later is noted, not applied.

        Re-attributing later messages to another topic or type would mix two streams silently.
        """
        old = self._conns.setdefault(cid, ch)
        if old != ch and cid not in self._redefined:
            self._redefined.add(cid)
            note = f"connection {cid} redefined as {ch!r} (first: {old!r}): first kept"
            if self._iterating:
                self.salvage.note(note)
            else:
                self._open_notes.append(note)

    def _chunk(self, pos: int, fields: dict[bytes, bytes], at: int, n: int,
               wanted: frozenset[str] | None) -> list[RawMessage]:  # fmt: skip
        """Return the sorted messages (of connections in wanted) of the chunk record at pos."""
        if _op(fields) != CHUNK:
            raise ChunkError("index_mismatch", f"record at byte {pos} is not a chunk")
        if n > MAX_RECORD_BYTES:
            raise ChunkError("too_large", f"chunk of {n} bytes (over {MAX_RECORD_BYTES}): refused")
        name = _text(fields, "compression")
        if name not in _COMPRESSION:
            raise ChunkError("unsupported_compression", f"chunk compression '{name}'")
        raw = self._read(at, n)
        buf = decompress(_COMPRESSION[name], raw, _int(fields, "size", 4))
        del raw  # compressed bytes let go before the messages are copied out
        out: list[RawMessage] = []
        undeclared = 0
        p, end = 0, len(buf)
        view = memoryview(buf)  # one copy per message, not two
        while p < end:
            if p + 4 > end:
                raise ChunkError("malformed_record", "a record header runs past the chunk end")
            (hn,) = _U32.unpack_from(buf, p)
            hend = p + 4 + hn
            if hend + 4 > end:
                raise ChunkError("malformed_record", "a record runs past the chunk end")
            rec = _fields(buf, p + 4, hend)
            (dn,) = _U32.unpack_from(buf, hend)
            dat, p = hend + 4, hend + 4 + dn
            if p > end:
                raise ChunkError("malformed_record", "record data runs past the chunk end")
            op = _op(rec)
            if op == CONNECTION:
                cid, ch = _conn(rec, bytes(buf[dat:p]))
                self._define(cid, ch)
            elif op == MSGDATA:
                cid = _int(rec, "conn", 4)
                known = self._conns.get(cid)
                if known is None:
                    undeclared += 1
                elif wanted is None or known[0] in wanted:
                    t = _time(rec, "time")
                    out.append(RawMessage(*known, "ros1", t, t, 0, bytes(view[dat:p])))
        if undeclared:
            self.salvage.drop("undeclared_channel", undeclared,
                              f"chunk at byte {pos}: {undeclared} message(s) on an undeclared "
                              "connection: dropped")  # fmt: skip
        out.sort(key=attrgetter("log_time"))
        return out

    def _skip(self, pos: int, err: ChunkError, lost: int, t: tuple[int, int] | None) -> None:
        self.salvage.skip_chunk(err.key, f"chunk at byte {pos} skipped: {err.key}: {err}",
                                lost_bytes=lost, time_range=t)  # fmt: skip

    # --- iteration -------------------------------------------------------------------------

    def _by_index(
        self, wanted: frozenset[str] | None
    ) -> Iterator[tuple[int | None, list[RawMessage]]]:
        ids = None if wanted is None else {c for c, (t, _) in self._conns.items() if t in wanted}
        infos = [i for i in self._infos if ids is None or i.conns & ids]
        for k, info in enumerate(infos):
            bound = infos[k + 1].start if k + 1 < len(infos) else None
            lost = 0
            try:
                fields, at, n = self._record(info.pos)
                lost = at + n - info.pos
                msgs = self._chunk(info.pos, fields, at, n, wanted)
            except ChunkError as err:
                self._skip(info.pos, err, lost, (info.start, info.end))
                continue
            yield bound, msgs

    def _walk(self, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        s, pos = self.salvage, self._first
        while pos < self.size:
            try:
                fields, at, n = self._record(pos)
                op = _op(fields)
            except ChunkError as err:
                s.stop(f"{err}: stopped", lost_bytes=self.size - pos)
                return
            if op == CHUNK:
                try:
                    yield from self._chunk(pos, fields, at, n, wanted)
                except ChunkError as err:
                    self._skip(pos, err, at + n - pos, None)
            elif op == CONNECTION:
                try:
                    cid, ch = _conn(fields, self._read(at, n))
                    self._define(cid, ch)
                except ChunkError as err:
                    s.note(f"connection record at byte {pos} ignored: {err}",
                           lost_bytes=at + n - pos)
            pos = at + n

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Yield raw messages (publish_time = log_time, sequence 0); log-time order if indexed."""
        self.salvage = s = Salvage(bytes_total=self.size)
        for problem in self._open_notes:
            s.note(problem)
        self._iterating, self._redefined = True, set()
        wanted = None if topics is None else frozenset(topics)
        inner = merge_ordered(self._by_index(wanted)) if self._indexed else self._walk(wanted)
        try:
            for m in inner:
                s.messages_read += 1
                if s.last_good_log_time is None or m.log_time > s.last_good_log_time:
                    s.last_good_log_time = m.log_time
                yield m
        except OSError as err:
            raise RecordingError(self.path, f"read failed: {err.strerror or err}") from err

    def channels(self) -> list[ChannelInfo]:
        """Return one entry per topic and type, counts from the index (else from one scan)."""
        if self._indexed:
            return merge_channels([[
                ChannelInfo(t, ty, "ros1", self._counts.get(cid, 0))
                for cid, (t, ty) in self._conns.items()
            ]])  # fmt: skip
        if self._scanned is None:
            counts: dict[tuple[str, str], list[int]] = {}
            for m in self.messages():
                st = counts.setdefault((m.topic, m.msgtype), [0, m.log_time, m.log_time])
                st[0] += 1
                st[1], st[2] = min(st[1], m.log_time), max(st[2], m.log_time)
            for t, ty in self._conns.values():
                counts.setdefault((t, ty), [0, -1, -1])
            self._scanned = merge_channels([[
                ChannelInfo(t, ty, "ros1", n, a if n else None, b if n else None)
                for (t, ty), (n, a, b) in counts.items()
            ]])  # fmt: skip
        return list(self._scanned)

    def close(self) -> None:
        """Close the bag."""
        self._f.close()
