"""What every opened recording offers: channels, raw messages, decoded records, salvage notes."""

from __future__ import annotations

import os
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from stages.core.errors import RecordingError
from stages.io.decode import DECODABLE_ENCODINGS, DECODE_ERRORS, Decoder, decoder_for
from stages.io.records import RawMessage, Record

MAX_PROBLEMS = 20  # problems kept verbatim in a salvage record; the total is always counted

# The fixed vocabulary of loss: keys of Salvage.skipped_by_reason (chunks) and .dropped (messages
# or rows). Keys never carry values (offsets, ids, bytes); the details go to the capped problems.
CHUNK_REASONS = frozenset({
    "crc_mismatch",  # the chunk's CRC32 does not match its uncompressed bytes
    "bad_compression",  # the compressed stream is corrupt or cut short
    "unsupported_compression",  # a compression reachcast does not read (e.g. bz2 in MCAP)
    "size_lies",  # the declared uncompressed size differs from what the data holds
    "too_large",  # a chunk claiming more than the per-chunk memory budget
    "malformed_record",  # a record inside the chunk runs past its end or is cut short
    "index_mismatch",  # the file's index points at something that is not that chunk
    "unreadable",  # the chunk's own header cannot be read
})  # fmt: skip
DROP_REASONS = frozenset({
    "time_beyond_int64",  # a log or publish time past 2**63 - 1 ns
    "undeclared_channel",  # a message on a channel (connection) the file never declared
    "orphan_topic_id",  # a rosbag2 row whose topic_id names no topic
    "row_data_not_blob",  # a rosbag2 row whose data is NULL, TEXT, a number
    "row_timestamp_not_integer",  # a rosbag2 row whose timestamp is NULL, TEXT, a float
})  # fmt: skip


class ChannelInfo(NamedTuple):
    """One topic of a recording; times are integer ns, None where the file does not say."""

    topic: str
    msgtype: str  # ROS 2 style, e.g. "sensor_msgs/msg/JointState"
    encoding: str  # "cdr", "ros1", "json", or whatever the file declares
    count: int | None  # type: ignore[assignment]  # (shadows tuple.count on purpose)
    first_log_time: int | None = None
    last_log_time: int | None = None


def _counts(d: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(d.items()))


@dataclass
class Salvage:
    """What reading a damaged recording lost; complete once an iteration has finished."""

    truncated: bool = False
    reason: str | None = None  # why reading stopped, then the reasons chunks were skipped
    messages_read: int = 0
    last_good_log_time: int | None = None  # integer ns: the latest log time read
    bytes_total: int = 0
    bytes_unread: int = 0  # bytes after the last complete record, plus skipped chunks
    skipped_chunks: int = 0  # chunks refused: CRC mismatch, bad compression, absurd size
    lost_time_ranges: list[tuple[int, int]] = field(default_factory=list)  # [start, end] ns
    problems: list[str] = field(default_factory=list)  # the first MAX_PROBLEMS, verbatim
    problems_total: int = 0  # every problem noted, also those past MAX_PROBLEMS
    skipped_by_reason: dict[str, int] = field(default_factory=dict)  # CHUNK_REASONS -> chunks
    dropped: dict[str, int] = field(default_factory=dict)  # DROP_REASONS -> messages or rows

    @property
    def damaged(self) -> bool:
        """Return True when anything was lost or skipped."""
        return (
            self.truncated
            or self.skipped_chunks > 0
            or bool(self.dropped)
            or self.problems_total > 0
            or bool(self.problems)
        )

    def note(self, problem: str, *, lost_bytes: int = 0) -> None:
        """Record one problem that did not stop reading (kept verbatim while under the cap)."""
        self.problems_total += 1
        if len(self.problems) < MAX_PROBLEMS:
            self.problems.append(problem)
        self.bytes_unread += lost_bytes

    def _add_reason(self, text: str) -> None:
        if self.reason is None:
            self.reason = text
        elif text not in self.reason.split("; "):
            self.reason = f"{self.reason}; {text}"

    def stop(self, reason: str, *, lost_bytes: int = 0) -> None:
        """Record that reading stopped early (a truncated or damaged tail) and why."""
        self.truncated = True
        self.bytes_unread += lost_bytes
        self._add_reason(reason)

    def skip_chunk(
        self,
        key: str,
        detail: str,
        *,
        lost_bytes: int = 0,
        time_range: tuple[int, int] | None = None,
    ) -> None:
        """Record one chunk refused for `key` (one of CHUNK_REASONS); `detail` says where, how."""
        assert key in CHUNK_REASONS, key
        self.skipped_chunks += 1
        self.skipped_by_reason[key] = self.skipped_by_reason.get(key, 0) + 1
        if time_range is not None:
            self.lost_time_ranges.append(time_range)
        self._add_reason(key)
        self.note(detail, lost_bytes=lost_bytes)

    def drop(self, key: str, n: int = 1, detail: str | None = None) -> None:
        """Count `n` messages or rows dropped for `key` (one of DROP_REASONS)."""
        assert key in DROP_REASONS, key
        if n <= 0:
            return
        self.dropped[key] = self.dropped.get(key, 0) + n
        if detail is not None:
            self.note(detail)

    def absorb(self, other: Salvage, prefix: str) -> None:
        """Add another part's losses (a split bag's storage file) under `prefix`."""
        self.truncated |= other.truncated
        if other.reason:
            self._add_reason(f"{prefix}: {other.reason}")
        self.bytes_unread += other.bytes_unread
        self.skipped_chunks += other.skipped_chunks
        self.lost_time_ranges += other.lost_time_ranges
        for key, n in other.skipped_by_reason.items():
            self.skipped_by_reason[key] = self.skipped_by_reason.get(key, 0) + n
        for key, n in other.dropped.items():
            self.dropped[key] = self.dropped.get(key, 0) + n
        for p in other.problems:
            self.note(f"{prefix}: {p}")
        self.problems_total += other.problems_total - len(other.problems)

    def record(self) -> dict[str, Any]:
        """Return the JSON-safe salvage record that manifests and stage metrics carry."""
        return {
            "damaged": self.damaged,
            "truncated": self.truncated,
            "reason": self.reason,
            "messages_read": self.messages_read,
            "last_good_log_time": self.last_good_log_time,
            "bytes_total": self.bytes_total,
            "bytes_unread": self.bytes_unread,
            "skipped_chunks": self.skipped_chunks,
            "skipped_by_reason": dict(sorted(self.skipped_by_reason.items())),
            "dropped": dict(sorted(self.dropped.items())),
            "lost_time_ranges": [list(r) for r in self.lost_time_ranges[:MAX_PROBLEMS]],
            "lost_time_ranges_total": len(self.lost_time_ranges),
            "problems": self.problems[:MAX_PROBLEMS],
            "problems_total": max(self.problems_total, len(self.problems)),
        }

    def describe(self) -> str | None:
        """Return one line saying what was lost, or None when nothing was."""
        return describe_record(self.record())


def describe_record(s: dict[str, Any]) -> str | None:
    """Return one line saying what a salvage record (Salvage.record()) lost, or None."""
    if not (s.get("damaged") or s.get("truncated")):
        return None
    parts = [f"{s.get('messages_read', 0)} message(s) read"]
    if s.get("truncated"):
        parts.append(f"truncated ({s['reason']})" if s.get("reason") else "truncated")
    if s.get("skipped_chunks"):
        why = _counts(s.get("skipped_by_reason") or {})
        parts.append(f"{s['skipped_chunks']} chunk(s) skipped" + (f" ({why})" if why else ""))
    if s.get("dropped"):
        n = sum(s["dropped"].values())
        parts.append(f"{n} message(s) dropped ({_counts(s['dropped'])})")
    ranges = s.get("lost_time_ranges") or []
    if ranges:
        lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
        parts.append(f"time lost within {lo}..{hi} ns")
    if s.get("bytes_unread"):
        parts.append(f"{s['bytes_unread']} of {s.get('bytes_total')} bytes unread")
    problems = s.get("problems") or []
    if problems:
        total = s.get("problems_total", len(problems))
        parts.append(str(problems[0]) + (f" (+{total - 1} more)" if total > 1 else ""))
    return "; ".join(parts)


def merge_channels(parts: list[list[ChannelInfo]]) -> list[ChannelInfo]:
    """Merge per-file channel lists: counts add up, time ranges widen (None stays unknown)."""
    out: dict[tuple[str, str, str], ChannelInfo] = {}
    for infos in parts:
        for c in infos:
            key = (c.topic, c.msgtype, c.encoding)
            prev = out.get(key)
            if prev is None:
                out[key] = c
                continue
            count = None if prev.count is None or c.count is None else prev.count + c.count
            firsts = [t for t in (prev.first_log_time, c.first_log_time) if t is not None]
            lasts = [t for t in (prev.last_log_time, c.last_log_time) if t is not None]
            out[key] = ChannelInfo(*key, count, min(firsts, default=None), max(lasts, default=None))
    return sorted(out.values())


def normalise_type(name: str) -> str:
    """Return a ROS 2 style type name: "pkg/Name" (ROS 1, Dashing) becomes "pkg/msg/Name"."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


class Recording:
    """An opened recording (context manager); subclasses implement channels() and messages()."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._salvages: list[Salvage] = []  # one per pass over the messages
        self.salvage = Salvage()
        self.log_time_ordered = False  # True when messages() yields in log-time order
        self.decode_problems: list[str] = []  # the first MAX_PROBLEMS payloads that did not decode

    def channels(self) -> list[ChannelInfo]:
        """Return the recording's topics, sorted by topic name."""
        raise NotImplementedError

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Yield raw messages of the given topics (all when None), streaming."""
        raise NotImplementedError

    def decoded(
        self, topics: Collection[str] | None = None
    ) -> Iterator[tuple[RawMessage, Record | None, str | None]]:
        """Yield (raw, record, None), or (raw, None, None) for other types, (raw, None, why) if bad.

        `why` is a fixed key, "undecodable:<msgtype>" (a drop-reason key: no per-message values);
        the first MAX_PROBLEMS error texts go to `decode_problems`.

        Raises RecordingError when a requested topic has a message encoding other than
        cdr, ros1 or json (checked as its first message arrives).
        """
        decoders: dict[tuple[str, str], Decoder | None] = {}
        for raw in self.messages(topics):
            key = (raw.encoding, raw.msgtype)
            if key in decoders:
                dec = decoders[key]
            else:
                if raw.encoding not in DECODABLE_ENCODINGS:
                    raise RecordingError(
                        self.path,
                        f"topic {raw.topic} has message encoding '{raw.encoding}', which reachcast "
                        f"cannot decode (known: {', '.join(sorted(DECODABLE_ENCODINGS))})",
                    )
                dec = decoders[key] = decoder_for(raw.encoding, raw.msgtype)
            if dec is None:
                yield raw, None, None
                continue
            try:
                record = dec(raw.data, raw.log_time)
            except DECODE_ERRORS as err:  # a malformed payload is counted by the caller
                if len(self.decode_problems) < MAX_PROBLEMS:
                    self.decode_problems.append(
                        f"{raw.topic} at {raw.log_time} ns: {type(err).__name__}: {err}"
                    )
                yield raw, None, f"undecodable:{raw.msgtype}"
                continue
            yield raw, record, None

    @property
    def salvage(self) -> Salvage:
        """Return what the latest pass over the messages lost."""
        return self._salvage

    @salvage.setter
    def salvage(self, value: Salvage) -> None:
        self._salvage = value
        self._salvages.append(value)

    def close(self) -> None:
        """Release the files."""

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        _remember(self.path, self._salvages)
        self.close()


# recording path -> the worst salvage record seen by this process (stages.cli announces them)
_SEEN: dict[str, dict[str, Any]] = {}


def _severity(r: dict[str, Any]) -> tuple[int, ...]:
    lost = r["skipped_chunks"] + sum(r.get("dropped", {}).values())
    return (int(r["damaged"]), int(r["truncated"]), lost, r["bytes_unread"], r["problems_total"])


def _remember(path: Path, salvages: list[Salvage]) -> None:
    for s in salvages:
        r = s.record()
        key = os.path.abspath(path)
        if key not in _SEEN or _severity(r) >= _severity(_SEEN[key]):  # ties: the latest
            _SEEN[key] = r


def salvage_seen(path: str | Path) -> dict[str, Any]:
    """Return the salvage record of `path` (the worst pass read in this process; clean if none)."""
    return _SEEN.get(os.path.abspath(path)) or Salvage().record()


def salvages_seen() -> dict[str, dict[str, Any]]:
    """Return {recording path: salvage record} of every recording read in this process."""
    return dict(_SEEN)


def forget_salvages() -> None:
    """Start a new command's record of salvages."""
    _SEEN.clear()
