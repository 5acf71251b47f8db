"""What every opened recording offers: channels, raw messages, decoded records, salvage notes."""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from stages.core.errors import RecordingError
from stages.io.decode import DECODABLE_ENCODINGS, DECODE_ERRORS, Decoder, decoder_for
from stages.io.records import RawMessage, Record


MAX_PROBLEMS = 20  # problems kept verbatim in a salvage record; the total is always counted


class ChannelInfo(NamedTuple):
    """One topic of a recording; times are integer ns, None where the file does not say."""

    topic: str
    msgtype: str  # ROS 2 style, e.g. "sensor_msgs/msg/JointState"
    encoding: str  # "cdr", "ros1", "json", or whatever the file declares
    count: int | None  # type: ignore[assignment]  # (shadows tuple.count on purpose)
    first_log_time: int | None = None
    last_log_time: int | None = None


@dataclass
class Salvage:
    """What reading a damaged recording lost; complete once an iteration has finished."""

    truncated: bool = False
    reason: str | None = None
    messages_read: int = 0
    last_good_log_time: int | None = None  # integer ns: the latest log time read
    bytes_total: int = 0
    bytes_unread: int = 0  # bytes after the last complete record, plus skipped chunks
    skipped_chunks: int = 0  # chunks refused: CRC mismatch, bad compression, absurd size
    lost_time_ranges: list[tuple[int, int]] = field(default_factory=list)  # [start, end] ns
    problems: list[str] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        """Return True when anything was lost or skipped."""
        return self.truncated or self.skipped_chunks > 0 or bool(self.problems)

    def note(self, problem: str, *, lost_bytes: int = 0) -> None:
        """Record one problem that did not stop reading."""
        self.problems.append(problem)
        self.bytes_unread += lost_bytes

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
            "lost_time_ranges": [list(r) for r in self.lost_time_ranges],
            "problems": self.problems[:MAX_PROBLEMS],
            "problems_total": len(self.problems),
        }

    def describe(self) -> str | None:
        """Return one line saying what was lost, or None when nothing was."""
        if not self.damaged:
            return None
        parts = []
        if self.truncated:
            parts.append(f"truncated ({self.reason})" if self.reason else "truncated")
        if self.skipped_chunks:
            parts.append(f"{self.skipped_chunks} chunk(s) skipped")
        if self.lost_time_ranges:
            lo = min(a for a, _ in self.lost_time_ranges)
            hi = max(b for _, b in self.lost_time_ranges)
            parts.append(f"time lost within {lo}..{hi} ns")
        if self.bytes_unread:
            parts.append(f"{self.bytes_unread} of {self.bytes_total} bytes unread")
        if self.problems:
            first = self.problems[0]
            more = f" (+{len(self.problems) - 1} more)" if len(self.problems) > 1 else ""
            parts.append(f"{first}{more}")
        return f"{self.messages_read} message(s) read; " + "; ".join(parts)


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
        self.salvage = Salvage()
        self.log_time_ordered = False  # True when messages() yields in log-time order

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
                yield raw, None, f"cannot decode {raw.msgtype}: {type(err).__name__}: {err}"
                continue
            yield raw, record, None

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
        self.close()
