"""Read MCAP files record by record: indexed in log-time order, or streamed, salvaging damage."""

from __future__ import annotations

import itertools
import struct
import zlib
from collections.abc import Collection, Iterator
from operator import attrgetter
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from stages.core.errors import RecordingError
from stages.io.base import ChannelInfo, Recording, Salvage, normalise_type
from stages.io.chunks import MAX_CHUNK_BYTES, Buffer, ChunkError, decompress, merge_ordered
from stages.io.records import RawMessage

MAGIC = b"\x89MCAP0\r\n"
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + (1 << 20)  # read whole: an incompressible chunk + header
COMPRESSIONS = ("", "zstd", "lz4")  # what the MCAP spec allows in a chunk
MAX_SUMMARY_BYTES = 64 << 20  # a larger "summary" means a corrupt footer: stream instead

_HDR = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<HIQQ")  # channel_id, sequence, log_time (ns), publish_time (ns)
_CHUNK = struct.Struct("<QQQI")  # message start/end time (ns), uncompressed size, CRC32
_FOOTER = struct.Struct("<QQI")  # summary_start, summary_offset_start, summary_crc
_FOOTER_LEN = 9 + _FOOTER.size + len(MAGIC)

FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, CHUNK_INDEX, STATISTICS = 2, 3, 4, 5, 6, 8, 11
_NAMES = {1: "Header", 2: "Footer", 3: "Schema", 4: "Channel", 5: "Message", 6: "Chunk",
          7: "MessageIndex", 8: "ChunkIndex", 9: "Attachment", 11: "Statistics", 15: "DataEnd"}
_READ_OPS = frozenset({FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK})  # others are skipped by seek


class _Bad(ChunkError):
    """A record's content is inconsistent (the framing around it may still be sound)."""

    def __init__(self, detail: str, key: str = "malformed_record") -> None:
        super().__init__(key, detail)


class _ChunkRef(NamedTuple):
    start: int  # message_start_time, ns
    end: int  # message_end_time, ns
    offset: int  # of the chunk record in the file
    length: int  # record length incl. opcode and length prefix
    channel_ids: frozenset[int]  # empty when the file has no message indexes


class _Fields:
    """Bounds-checked little-endian field reader over one record body."""

    __slots__ = ("b", "p")

    def __init__(self, body: Buffer, pos: int = 0) -> None:
        self.b = body
        self.p = pos

    def num(self, fmt: str) -> int:
        s = struct.calcsize(fmt)
        if self.p + s > len(self.b):
            raise _Bad("record ends inside a field")
        (v,) = struct.unpack_from("<" + fmt, self.b, self.p)
        self.p += s
        return int(v)

    def blob(self, len_fmt: str = "I") -> bytes:
        n = self.num(len_fmt)
        if self.p + n > len(self.b):
            raise _Bad(f"a {n}-byte field runs past the record end")
        out = self.b[self.p : self.p + n]
        self.p += n
        return bytes(out)

    def view(self, len_fmt: str = "Q") -> memoryview:
        """Return a length-prefixed field as a view of the body (no copy: chunk data)."""
        n = self.num(len_fmt)
        if self.p + n > len(self.b):
            raise _Bad(f"a {n}-byte field runs past the record end")
        out = memoryview(self.b)[self.p : self.p + n]
        self.p += n
        return out

    def text(self) -> str:
        try:
            return self.blob().decode("utf-8")
        except UnicodeDecodeError as err:
            raise _Bad("a string field is not UTF-8") from err


class McapRecording(Recording):
    """An MCAP file: indexed files yield in log-time order, others in file order."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        try:
            self.size = path.stat().st_size
            with open(path, "rb") as f:
                magic = f.read(8)
                if magic != MAGIC:
                    what = "empty file (0 bytes)" if self.size == 0 else "no MCAP magic"
                    raise RecordingError(path, f"not an MCAP file: {what}")
                self._schemas: dict[int, str] = {}  # schema id -> ROS 2 style type name
                self._channels: dict[int, tuple[str, str, str]] = {}  # id -> topic, type, enc
                self._counts: dict[int, int] | None = None  # from Statistics
                self._chunks: list[_ChunkRef] = []
                self._open_notes: list[str] = []  # problems met while opening
                self._iterating = False
                self._redefined: set[tuple[str, int]] = set()  # ("channel"|"schema", id) noted
                self._summary_ok = self._read_summary(f)
        except OSError as err:
            raise RecordingError(path, f"cannot read file: {err.strerror or err}") from err
        self.log_time_ordered = bool(self._chunks)
        self._scanned: list[ChannelInfo] | None = None

    # --- records -----------------------------------------------------------------------------

    def _note(self, problem: str) -> None:
        if self._iterating:
            self.salvage.note(problem)
        else:
            self._open_notes.append(problem)

    def _schema(self, body: Buffer) -> None:
        r = _Fields(body)
        sid = r.num("H")
        name = normalise_type(r.text())
        r.text()  # encoding
        self._define("schema", sid, name, self._schemas)

    def _channel(self, body: Buffer) -> None:
        r = _Fields(body)
        cid, sid = r.num("H"), r.num("H")
        topic, encoding = r.text(), r.text()
        self._define("channel", cid, (topic, self._schemas.get(sid, ""), encoding), self._channels)

    def _define(self, what: str, rid: int, value: Any, table: dict[int, Any]) -> None:
        """Keep the first definition of an id: a redefinition mid-file is noted, never applied.

        Re-attributing a channel's later messages to another topic or type would silently
        mix two streams; keeping the first keeps what the file said first, and the problem
        record says that the file disagrees with itself.
        """
        old = table.get(rid)
        refines = (  # the same channel seen again once its schema (type) is known
            what == "channel" and isinstance(old, tuple) and isinstance(value, tuple)
            and old[1] == "" and (old[0], old[2]) == (value[0], value[2])
        )  # fmt: skip
        if old is None or refines:
            table[rid] = value
        elif old != value and (what, rid) not in self._redefined:
            self._redefined.add((what, rid))
            self._note(f"{what} id {rid} redefined as {value!r} (first: {old!r}): first kept")

    def _read_summary(self, f: BinaryIO) -> bool:
        """Load schemas, channels, chunk indexes, statistics; False without a sound summary."""
        if self.size < 8 + _FOOTER_LEN:
            return False
        f.seek(self.size - _FOOTER_LEN)
        tail = f.read(_FOOTER_LEN)
        op, length = _HDR.unpack_from(tail)
        if op != FOOTER or length != _FOOTER.size or tail[-8:] != MAGIC:
            return False
        start, _offsets, crc = _FOOTER.unpack_from(tail, 9)
        footer_pos = self.size - _FOOTER_LEN
        if start == 0:
            return True
        if not 8 <= start <= footer_pos or footer_pos - start > MAX_SUMMARY_BYTES:
            return False
        f.seek(start)
        summary = f.read(footer_pos - start)
        if crc != 0 and zlib.crc32(tail[: 9 + 16], zlib.crc32(summary)) != crc:
            self._note("summary CRC mismatch: summary ignored, file streamed")
            return False
        chunks: list[_ChunkRef] = []
        try:
            pos = 0
            while pos < len(summary):
                op, length = _HDR.unpack_from(summary, pos)
                body = summary[pos + 9 : pos + 9 + length]
                if len(body) != length:
                    return False
                pos += 9 + length
                if op == SCHEMA:
                    self._schema(body)
                elif op == CHANNEL:
                    self._channel(body)
                elif op == CHUNK_INDEX:
                    r = _Fields(body)
                    t0, t1, off, clen = r.num("Q"), r.num("Q"), r.num("Q"), r.num("Q")
                    m = _Fields(r.blob())
                    ids = []
                    while m.p < len(m.b):
                        ids.append(m.num("H"))
                        m.num("Q")
                    if not (off >= 8 and off + clen <= start and clen >= 9 + _CHUNK.size):
                        return False
                    chunks.append(_ChunkRef(t0, t1, off, clen, frozenset(ids)))
                elif op == STATISTICS:
                    r = _Fields(body, 8 + 2 + 4 * 4 + 16)
                    m = _Fields(r.blob())
                    counts = {}
                    while m.p < len(m.b):
                        cid = m.num("H")
                        counts[cid] = m.num("Q")
                    self._counts = counts
        except (_Bad, struct.error):
            self._chunks, self._counts = [], None
            return False
        self._chunks = sorted(chunks, key=attrgetter("start", "offset"))
        return True

    def _chunk_messages(
        self, f: BinaryIO, length: int, wanted: frozenset[str] | None
    ) -> tuple[int, int, list[RawMessage]]:
        """Read the chunk body of `length` bytes at f's position; return (start, end ns, messages).

        The body is read here, not by the caller, so that its compressed bytes are let go
        once decompressed (held only while the uncompressed copy is built). Raise ChunkError.
        """
        body = f.read(length)
        if len(body) < _CHUNK.size:
            raise _Bad("chunk header cut short")
        t0, t1, size, crc = _CHUNK.unpack_from(body)
        r = _Fields(body, _CHUNK.size)
        compression = r.text()
        if compression not in COMPRESSIONS:
            raise _Bad(f"unsupported chunk compression '{compression}'", "unsupported_compression")
        data = r.view("Q")
        buf = decompress(compression, data, size)  # bounded; raises ChunkError
        if compression:
            data.release()
            del body, r  # the compressed bytes are not needed any more
        if crc and zlib.crc32(buf) != crc:
            raise _Bad("CRC mismatch", "crc_mismatch")
        out: list[RawMessage] = []
        undeclared = 0
        chans = self._channels
        pos, n = 0, len(buf)
        view = memoryview(buf)  # one copy per message, not two
        unpack_hdr, unpack_msg = _HDR.unpack_from, _MSG.unpack_from
        while pos < n:
            if pos + 9 > n:
                raise _Bad("record header runs past the chunk end")
            op, length = unpack_hdr(buf, pos)
            pos += 9
            end = pos + length
            if end > n:
                raise _Bad(f"a record of {length} bytes runs past the chunk end")
            if op == MESSAGE:
                if length < _MSG.size:
                    raise _Bad("message record too short")
                cid, seq, log, pub = unpack_msg(buf, pos)
                ch = chans.get(cid)
                if ch is None:  # that message only: the chunk's framing and CRC are sound
                    undeclared += 1
                elif wanted is None or ch[0] in wanted:
                    payload = bytes(view[pos + 22 : end])
                    out.append(RawMessage(ch[0], ch[1], ch[2], log, pub, seq, payload))
            elif op in (SCHEMA, CHANNEL):
                try:
                    (self._schema if op == SCHEMA else self._channel)(buf[pos:end])
                except _Bad as err:  # its messages then count as undeclared
                    self._note(f"{_NAMES[op]} record inside a chunk ignored: {err}")
            pos = end
        if undeclared:
            self.salvage.drop("undeclared_channel", undeclared,
                              f"{undeclared} message(s) on an undeclared channel: dropped")
        return t0, t1, out

    def _skip(self, s: Salvage, where: int, length: int, err: ChunkError,
              t: tuple[int, int] | None) -> None:  # fmt: skip
        s.skip_chunk(err.key, f"chunk at byte {where} skipped: {err.key}: {err}",
                     lost_bytes=length, time_range=t)  # fmt: skip

    # --- iteration ---------------------------------------------------------------------------

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Yield raw messages; indexed files in log-time order, others in file order."""
        wanted = None if topics is None else frozenset(topics)
        self.salvage = s = Salvage(bytes_total=self.size)
        for problem in self._open_notes:
            s.note(problem)
        self._iterating = True
        self._redefined = set()  # noted once per pass
        inner = self._indexed(wanted) if self._chunks else self._streamed(wanted)
        beyond = 0  # MCAP times are uint64; records promise int64 ns
        try:
            for m in inner:
                if (m.log_time | m.publish_time) >> 63:
                    beyond += 1
                    continue
                s.messages_read += 1
                if s.last_good_log_time is None or m.log_time > s.last_good_log_time:
                    s.last_good_log_time = m.log_time
                yield m
        except OSError as err:
            raise RecordingError(self.path, f"read failed: {err.strerror or err}") from err
        if beyond:
            s.drop("time_beyond_int64", beyond,
                   f"{beyond} message(s) with a log or publish time beyond int64 ns: skipped")

    def _indexed(self, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        chunks = self._chunks
        if wanted is not None:
            known = {cid for cid, ch in self._channels.items() if ch[0] not in wanted}
            chunks = [c for c in chunks if not c.channel_ids or not c.channel_ids <= known]
        yield from merge_ordered(self._indexed_chunks(chunks, wanted))

    def _indexed_chunks(
        self, chunks: list[_ChunkRef], wanted: frozenset[str] | None
    ) -> Iterator[tuple[int | None, list[RawMessage]]]:
        """Yield (next chunk's start ns, sorted messages) per usable chunk; skip the others."""
        s = self.salvage
        with open(self.path, "rb") as f:
            for i, ref in enumerate(chunks):
                bound = chunks[i + 1].start if i + 1 < len(chunks) else None
                f.seek(ref.offset)
                hdr = f.read(9)
                op, length = _HDR.unpack(hdr) if len(hdr) == 9 else (0, 0)
                span = (ref.start, ref.end)
                if op != CHUNK or length + 9 != ref.length:
                    err = _Bad("chunk index points elsewhere", "index_mismatch")
                    self._skip(s, ref.offset, ref.length, err, span)
                    continue
                if length > MAX_RECORD_BYTES:
                    err = _Bad(f"chunk record of {length} bytes (over {MAX_RECORD_BYTES}): "
                               "refused", "too_large")  # fmt: skip
                    self._skip(s, ref.offset, ref.length, err, span)
                    continue
                try:
                    _, _, msgs = self._chunk_messages(f, length, wanted)
                except ChunkError as err:
                    self._skip(s, ref.offset, ref.length, err, span)
                    continue
                except struct.error as err:
                    self._skip(s, ref.offset, ref.length, _Bad(str(err)), span)
                    continue
                if any(a.log_time > b.log_time for a, b in itertools.pairwise(msgs)):
                    msgs.sort(key=attrgetter("log_time"))
                yield bound, msgs

    def _streamed(self, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        s, size = self.salvage, self.size
        with open(self.path, "rb") as f:
            f.seek(8)
            pos = 8
            while True:
                hdr = f.read(9)
                if len(hdr) < 9:
                    s.stop(
                        f"file ends without a footer at byte {size}"
                        if not hdr
                        else f"file ends inside a record header at byte {pos}",
                        lost_bytes=size - pos,
                    )
                    return
                op, length = _HDR.unpack(hdr)
                left = size - pos - 9
                if length > left:
                    name = _NAMES.get(op, f"opcode-0x{op:02x}")
                    s.stop(
                        f"file ends inside a {name} record at byte {pos} "
                        f"(record needs {length} bytes, {left} remain)",
                        lost_bytes=size - pos,
                    )
                    if op == CHUNK and left >= 16:
                        t0, t1 = struct.unpack("<QQ", f.read(16))
                        s.lost_time_ranges.append((t0, t1))
                    return
                if op not in _READ_OPS:
                    f.seek(length, 1)
                    pos += 9 + length
                    continue
                if length > MAX_RECORD_BYTES:  # the framing holds: step over it, read on
                    detail = f"{_NAMES[op]} of {length} bytes (over {MAX_RECORD_BYTES}): refused"
                    if op == CHUNK:
                        t = struct.unpack("<QQ", f.read(16)) if length >= 16 else None
                        self._skip(s, pos, 9 + length, _Bad(detail, "too_large"), t)
                    else:
                        s.note(f"record at byte {pos} skipped: {detail}", lost_bytes=9 + length)
                    f.seek(pos + 9 + length)
                    pos += 9 + length
                    continue
                where, pos = pos, pos + 9 + length
                if op == CHUNK:  # read by _chunk_messages, which lets its compressed bytes go
                    try:
                        _, _, msgs = self._chunk_messages(f, length, wanted)
                    except ChunkError as err:
                        f.seek(where + 9)
                        head = f.read(16)
                        t = struct.unpack("<QQ", head) if len(head) == 16 else None
                        self._skip(s, where, 9 + length, err, t)
                        msgs = []
                    f.seek(pos)
                    yield from msgs
                    del msgs  # not held while the next chunk is decompressed
                    continue
                body = f.read(length)
                try:
                    if op == MESSAGE:
                        if length < _MSG.size:
                            raise _Bad("message record too short")
                        cid, seq, log, pub = _MSG.unpack_from(body)
                        ch = self._channels.get(cid)
                        if ch is None:
                            s.drop("undeclared_channel", 1,
                                   f"message at byte {where} on undeclared channel {cid}: dropped")
                        elif wanted is None or ch[0] in wanted:
                            yield RawMessage(ch[0], ch[1], ch[2], log, pub, seq, body[22:])
                    elif op == SCHEMA:
                        self._schema(body)
                    elif op == CHANNEL:
                        self._channel(body)
                    elif op == FOOTER:
                        return
                except (_Bad, struct.error) as err:
                    s.note(f"{_NAMES[op]} record at byte {where} ignored: {err}",
                           lost_bytes=9 + length)

    def channels(self) -> list[ChannelInfo]:
        """Return one entry per (topic, type, encoding); counts from Statistics, else one scan."""
        if self._counts is not None and self._summary_ok and self._channels:
            merged: dict[tuple[str, str, str], int] = {}
            for cid, ch in self._channels.items():
                merged[ch] = merged.get(ch, 0) + self._counts.get(cid, 0)
            return sorted(ChannelInfo(*k, n) for k, n in merged.items())
        if self._scanned is None:
            stats: dict[tuple[str, str, str], list[int]] = {}
            for m in self.messages():
                st = stats.get((m.topic, m.msgtype, m.encoding))
                if st is None:
                    stats[(m.topic, m.msgtype, m.encoding)] = [1, m.log_time, m.log_time]
                else:
                    st[0] += 1
                    st[1] = min(st[1], m.log_time)
                    st[2] = max(st[2], m.log_time)
            for ch in self._channels.values():
                stats.setdefault(ch, [0, -1, -1])
            self._scanned = sorted(
                ChannelInfo(*k, n, t0 if n else None, t1 if n else None)
                for k, (n, t0, t1) in stats.items()
            )
        return list(self._scanned)
