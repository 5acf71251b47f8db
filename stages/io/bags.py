"""Read rosbag2 bags (sqlite3 .db3 and .mcap storage, split or not); ROS 1 is in ros1file."""

from __future__ import annotations

import heapq
import re
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Collection, Iterator
from operator import attrgetter
from pathlib import Path

import yaml

from stages.core.errors import RecordingError
from stages.io.base import ChannelInfo, Recording, Salvage, merge_channels, normalise_type
from stages.io.mcapfile import McapRecording
from stages.io.records import RawMessage
from stages.io.ros1file import Ros1Recording

__all__ = ["Ros1Recording", "Rosbag2Recording", "merge_channels"]

_STORAGE_SUFFIXES = (".db3", ".mcap")
_SPLIT_NAME = re.compile(r"^(?P<name>.+)_(?P<index>\d+)\.(?P<ext>mcap|db3)$")


def _split_index(p: Path) -> tuple[int, str]:
    m = _SPLIT_NAME.match(p.name)
    return (int(m.group("index")) if m else -1, p.name)


def _one_bag(folder: Path, files: list[Path]) -> None:
    """Refuse a folder whose storage files are not one split bag (`<name>_<index>.ext`, 0..n-1).

    rosbag2 names a split bag's files `<bag>_0.db3`, `<bag>_1.db3`, ...; a folder of files named
    otherwise (four session .mcap files, say) holds several recordings, not one bag.
    """
    if len(files) < 2:
        return
    matches = [_SPLIT_NAME.match(f.name) for f in files]
    keys = {(m.group("name"), m.group("ext")) for m in matches if m}
    indices = sorted(int(m.group("index")) for m in matches if m)
    if all(matches) and len(keys) == 1 and indices == list(range(len(files))):
        return
    names = ", ".join(f.name for f in files[:4]) + (", ..." if len(files) > 4 else "")
    why = ""
    if all(matches) and len(keys) == 1:
        why = f" (split-style names, but indices {indices} are not 0..{len(files) - 1})"
    raise RecordingError(
        folder,
        f"holds {len(files)} recordings ({names}), not one rosbag2 bag{why}: a split bag "
        "without metadata.yaml names its files <name>_0, <name>_1, ...; give one file at a "
        "time, or point dataset.raw_dir at this folder to process each as a session",
    )


def _db3_pages(path: Path) -> tuple[int, int, int] | None:
    """Return (pages declared, pages present, page size) when a .db3 file is cut short."""
    try:
        with open(path, "rb") as f:
            head = f.read(100)
        size = path.stat().st_size
    except OSError:
        return None
    if len(head) < 100:
        return None
    (page,) = struct.unpack_from(">H", head, 16)
    page = 65536 if page == 1 else page
    (declared,) = struct.unpack_from(">I", head, 28)
    valid = head[24:28] == head[92:96]  # the header's page count is trusted only then
    if not valid or page < 512 or declared * page <= size:
        return None
    return declared, size // page, page


class _Db3:
    """One rosbag2 sqlite3 storage file, opened read-only (immutable: no locks, no WAL writes).

    A file cut short (its header declares more pages than it holds) is read from a copy whose
    header declares the pages present (sqlite refuses the original outright); a damaged page
    met while reading ends the read there, keeping every row before it.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.salvage = Salvage()
        self.open_notes: list[str] = []
        self.cut: str | None = None  # why the file is known to be cut short
        self._copy: Path | None = None
        pages = _db3_pages(path)
        if pages is not None:
            self.cut = f"file holds {pages[1]} of the {pages[0]} pages its header declares"
            self._copy = self._patched_copy(pages[1], pages[2])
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
            finally:
                con.close()
        except (sqlite3.Error, UnicodeDecodeError) as err:
            self.close()
            raise RecordingError(path, f"unreadable rosbag2 database: {err}") from err
        except BaseException:
            self.close()
            raise
        self.stats: dict[object, tuple[int, int | None, int | None]] = {}
        self.counted = self._count()
        self.orphans = sum(n for tid, (n, _, _) in self.stats.items() if tid not in self.topics)

    def _patched_copy(self, pages: int, page: int) -> Path:
        """Copy the file (streamed) with its header's page count set to the pages present."""
        tmp = Path(tempfile.mkdtemp(prefix="reachcast-db3-"))
        out = tmp / "salvage.db3"
        try:
            with open(self.path, "rb") as src, open(out, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
                dst.truncate(pages * page)
                dst.seek(28)
                dst.write(struct.pack(">I", pages))
        except OSError as err:
            shutil.rmtree(tmp, ignore_errors=True)
            raise RecordingError(self.path, f"cannot salvage a cut-short database: {err}") from err
        return out

    def _count(self) -> bool:
        """Read per-topic counts and time ranges; False (counts unknown) on a damaged page."""
        query = (
            "SELECT topic_id, COUNT(*), "
            "MIN(CASE WHEN typeof(timestamp) = 'integer' THEN timestamp END), "
            "MAX(CASE WHEN typeof(timestamp) = 'integer' THEN timestamp END) "
            "FROM messages GROUP BY topic_id"
        )
        try:
            con = self._connect()
            try:
                self.stats = {r[0]: (r[1], r[2], r[3]) for r in con.execute(query)}
            finally:
                con.close()
        except sqlite3.Error as err:
            self.stats = {}
            self.open_notes.append(f"message counts unreadable ({err}): counts unknown")
            return False
        return True

    def _connect(self) -> sqlite3.Connection:
        path = self._copy or self.path
        return sqlite3.connect(path.resolve().as_uri() + "?immutable=1", uri=True)

    def channels(self) -> list[ChannelInfo]:
        out = []
        for tid, key in self.topics.items():
            if self.counted:
                n, t0, t1 = self.stats.get(tid, (0, None, None))
                out.append(ChannelInfo(*key, n, t0, t1))
            else:
                out.append(ChannelInfo(*key, None))
        return merge_channels([out])

    def messages(self, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        """Yield rows in time order; bad rows are counted drops, a damaged page ends the read."""
        self.salvage = s = Salvage(bytes_total=self.path.stat().st_size)
        for problem in self.open_notes:
            s.note(problem)
        if self.orphans:
            s.drop("orphan_topic_id", self.orphans,
                   f"{self.orphans} message row(s) refer to no topic: not read")  # fmt: skip
        if self.cut:
            s.stop(f"{self.cut}: read up to the damage")
        ids = [t for t, key in self.topics.items() if wanted is None or key[0] in wanted]
        if not ids:
            return
        topics = self.topics
        query = (  # typeof() first: no TEXT is ever decoded, no value of the wrong type used
            "SELECT topic_id, CASE WHEN typeof(timestamp) = 'integer' THEN timestamp END, "
            "CASE WHEN typeof(data) = 'blob' THEN data END FROM messages"
            f" WHERE topic_id IN ({','.join('?' * len(ids))})"
        )
        read = 0
        for order in ("timestamp, id", "id"):  # unsorted when sorting meets the damage first
            try:
                con = self._connect()
                try:
                    for tid, ts, data in con.execute(f"{query} ORDER BY {order}", ids):
                        read += 1
                        if ts is None:
                            s.drop("row_timestamp_not_integer")
                        elif data is None:
                            s.drop("row_data_not_blob")
                        else:
                            key = topics[tid]
                            yield RawMessage(key[0], key[1], key[2], ts, ts, 0, data)
                finally:
                    con.close()
                return
            except sqlite3.Error as err:
                if read or order == "id":
                    s.stop(f"database damaged after {read} row(s): {err}")
                    return

    def close(self) -> None:
        if self._copy is not None:
            shutil.rmtree(self._copy.parent, ignore_errors=True)
            self._copy = None


class Rosbag2Recording(Recording):
    """A rosbag2 bag: a folder (metadata.yaml optional) or one .db3 file; split files merged."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        files = self._storage_files(path) if path.is_dir() else [path]
        self._parts: list[_Db3 | McapRecording] = []
        try:
            for f in files:
                self._parts.append(_Db3(f) if f.suffix == ".db3" else McapRecording(f))
        except BaseException:
            self.close()
            raise
        self.log_time_ordered = all(
            p.cut is None if isinstance(p, _Db3) else p.log_time_ordered for p in self._parts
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
        _one_bag(folder, found)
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
        for m in merged:
            s.messages_read += 1
            if s.last_good_log_time is None or m.log_time > s.last_good_log_time:
                s.last_good_log_time = m.log_time
            yield m
        for p in self._parts:
            if p.salvage.damaged:
                s.absorb(p.salvage, p.path.name)

    def close(self) -> None:
        """Remove any salvage copy of a cut-short database."""
        for p in self._parts:
            p.close()
