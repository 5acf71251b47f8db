"""Read rosbag2 bags (sqlite3 .db3 and .mcap storage, split or not) and ROS 1 .bag files."""

from __future__ import annotations

import heapq
import re
import sqlite3
import struct
from collections.abc import Collection, Iterator
from operator import attrgetter
from pathlib import Path

import yaml
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import ReaderError as Ros1ReaderError

from stages.core.errors import RecordingError
from stages.io.base import ChannelInfo, Recording, Salvage, normalise_type
from stages.io.mcapfile import McapRecording
from stages.io.records import RawMessage

_STORAGE_SUFFIXES = (".db3", ".mcap")
# What rosbags' ROS 1 reader raises on a damaged bag besides its own ReaderError.
_ROS1_ERRORS = (Ros1ReaderError, struct.error, ValueError, KeyError, IndexError, EOFError,
                RuntimeError, OSError, AssertionError, TypeError)


def _split_index(p: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", p.stem)
    return (int(m.group(1)) if m else -1, p.name)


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


class _Db3:
    """One rosbag2 sqlite3 storage file, opened read-only (immutable: no locks, no WAL writes)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            con = self._connect()
            try:
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
                if not {"topics", "messages"} <= tables:
                    raise RecordingError(path, "sqlite file without rosbag2 topics/messages tables")
                rows = con.execute("SELECT id, name, type, serialization_format FROM topics")
                self.topics = {}
                for tid, name, msgtype, fmt in rows:
                    if not all(isinstance(v, str) for v in (name, msgtype, fmt)):
                        raise RecordingError(path, f"malformed row {tid!r} in the topics table")
                    self.topics[tid] = (name, normalise_type(msgtype), fmt)
                self.stats = {
                    r[0]: (r[1], r[2], r[3])
                    for r in con.execute(
                        "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) "
                        "FROM messages GROUP BY topic_id"
                    )
                }
            finally:
                con.close()
        except (sqlite3.Error, UnicodeDecodeError) as err:
            raise RecordingError(path, f"unreadable rosbag2 database: {err}") from err
        self.orphans = sum(n for tid, (n, _, _) in self.stats.items() if tid not in self.topics)

    def _connect(self) -> sqlite3.Connection:
        return sqlite3.connect(self.path.resolve().as_uri() + "?immutable=1", uri=True)

    def channels(self) -> list[ChannelInfo]:
        out = []
        for tid, key in self.topics.items():
            n, t0, t1 = self.stats.get(tid, (0, None, None))
            out.append(ChannelInfo(*key, n, t0, t1))
        return merge_channels([out])

    def messages(self, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        ids = [t for t, key in self.topics.items() if wanted is None or key[0] in wanted]
        if not ids:
            return
        topics = self.topics
        query = "SELECT topic_id, timestamp, data FROM messages"
        query += f" WHERE topic_id IN ({','.join('?' * len(ids))})"
        try:
            con = self._connect()
            try:
                rows = con.execute(query + " ORDER BY timestamp, id", ids)
                for tid, ts, data in rows:
                    key = topics[tid]
                    if type(ts) is not int or type(data) is not bytes:
                        raise RecordingError(self.path, f"malformed message row (topic id {tid})")
                    yield RawMessage(key[0], key[1], key[2], ts, ts, 0, data)
            finally:
                con.close()
        except (sqlite3.Error, UnicodeDecodeError) as err:
            raise RecordingError(self.path, f"rosbag2 database read failed: {err}") from err


class Rosbag2Recording(Recording):
    """A rosbag2 bag: a folder (metadata.yaml optional) or one .db3 file; split files merged."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        files = self._storage_files(path) if path.is_dir() else [path]
        self._parts: list[_Db3 | McapRecording] = [
            _Db3(f) if f.suffix == ".db3" else McapRecording(f) for f in files
        ]
        self.log_time_ordered = all(
            isinstance(p, _Db3) or p.log_time_ordered for p in self._parts
        )

    @staticmethod
    def _storage_files(folder: Path) -> list[Path]:
        """Return the storage files in split order: metadata.yaml's list, else the folder's."""
        meta = folder / "metadata.yaml"
        listed: list[Path] = []
        if meta.is_file():
            try:
                doc = yaml.safe_load(meta.read_text(encoding="utf-8"))
                info = doc["rosbag2_bagfile_information"]
                if not isinstance(info, dict):
                    raise TypeError("rosbag2_bagfile_information is not a mapping")
                # only scalars: str() of YAML aliases nested in themselves grows exponentially
                names = [str(n) for n in info.get("relative_file_paths") or []
                         if isinstance(n, str | int)]
                raw_mode = info.get("compression_mode") or ""
                mode = str(raw_mode).lower() if isinstance(raw_mode, str | int) else "not a name"
            except (yaml.YAMLError, OSError, UnicodeDecodeError, TypeError, KeyError) as err:
                raise RecordingError(meta, f"unreadable rosbag2 metadata: {err}") from err
            if mode not in ("", "none"):
                raise RecordingError(folder, f"compressed rosbag2 (mode {mode}) is not supported")
            inside = folder.resolve()
            for name in names:
                for cand in (folder / name, folder / Path(name).name):
                    if cand.resolve().is_relative_to(inside) and cand.is_file():  # not ../other
                        listed.append(cand)
                        break
        if listed:
            return listed
        found = sorted(
            (f for f in folder.iterdir() if f.suffix in _STORAGE_SUFFIXES and f.is_file()),
            key=_split_index,
        )
        if not found:
            what = "metadata.yaml names no existing file and " if meta.is_file() else ""
            raise RecordingError(folder, f"not a recording: {what}no .db3 or .mcap storage file")
        return found

    def channels(self) -> list[ChannelInfo]:
        """Return the topics of all storage files, counts summed."""
        return merge_channels([p.channels() for p in self._parts])

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Yield raw messages in log-time order across split files (damaged MCAP: file order)."""
        wanted = None if topics is None else frozenset(topics)
        self.salvage = Salvage(bytes_total=sum(p.path.stat().st_size for p in self._parts))
        streams = [p.messages(wanted) for p in self._parts]
        merged = (
            streams[0] if len(streams) == 1 else heapq.merge(*streams, key=attrgetter("log_time"))
        )
        s = self.salvage
        for p in self._parts:
            if isinstance(p, _Db3) and p.orphans:
                s.note(f"{p.path.name}: {p.orphans} messages refer to no topic: not read")
        for m in merged:
            s.messages_read += 1
            if s.last_good_log_time is None or m.log_time > s.last_good_log_time:
                s.last_good_log_time = m.log_time
            yield m
        for p in self._parts:
            if isinstance(p, McapRecording) and p.salvage.damaged:
                ps = p.salvage
                s.truncated |= ps.truncated
                if ps.reason:
                    s.reason = "; ".join(filter(None, [s.reason, f"{p.path.name}: {ps.reason}"]))
                s.bytes_unread += ps.bytes_unread
                s.skipped_chunks += ps.skipped_chunks
                s.lost_time_ranges += ps.lost_time_ranges
                s.problems += [f"{p.path.name}: {x}" for x in ps.problems]


class Ros1Recording(Recording):
    """A ROS 1 .bag file read through rosbags (bz2/lz4 chunks, unsorted chunks)."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        try:
            self._reader = Ros1Reader(path)
            self._reader.open()
        except _ROS1_ERRORS as err:
            raise RecordingError(path, f"unreadable ROS 1 bag: {err}") from err
        self.log_time_ordered = True

    def channels(self) -> list[ChannelInfo]:
        """Return one entry per topic and type, counts from the bag's index."""
        return merge_channels([
            [ChannelInfo(c.topic, normalise_type(c.msgtype), "ros1", c.msgcount)
             for c in self._reader.connections]
        ])

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Yield raw messages in time order; publish_time = log_time, sequence 0."""
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        types = {c.id: normalise_type(c.msgtype) for c in conns}
        self.salvage = Salvage(bytes_total=self.path.stat().st_size)
        s = self.salvage
        try:
            for c, ts, data in self._reader.messages(conns):
                s.messages_read += 1
                s.last_good_log_time = ts
                yield RawMessage(c.topic, types[c.id], "ros1", ts, ts, 0, bytes(data))
        except _ROS1_ERRORS as err:
            raise RecordingError(self.path, f"damaged ROS 1 bag: {err}") from err

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()
