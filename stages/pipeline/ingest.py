"""Decode each topic role of a recording into a typed Parquet table, plus a manifest."""

from __future__ import annotations

import json
import math
import sys
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa

from stages.core.errors import printable
from stages.core.outputs import replace_folder
from stages.core.params import load_section, param
from stages.core.recordings import session_name
from stages.core.schema import empty, load_schema, write_json, write_table
from stages.io.decode import DECODABLE_ENCODINGS
from stages.io.reader import open_recording
from stages.io.records import CameraInfo, CompressedImage, Image, JointState, Text, TFMessage
from stages.io.roles import Roles, message_time

# role -> (output file stem, schema table, record types accepted)
ROLE_TABLES: dict[str, tuple[str, type | tuple[type, ...]]] = {
    "face_image": ("image_index", (CompressedImage, Image)),
    "hand_image": ("image_index", (CompressedImage, Image)),
    "face_info": ("camera_info", CameraInfo),
    "hand_info": ("camera_info", CameraInfo),
    "joints": ("joints", JointState),
    "glove": ("glove_frames", Text),
    "trials": ("trials", Text),
    "tf_static": ("tf_static", TFMessage),
    "tf": ("tf_static", TFMessage),  # the same columns: one row per transform, stamped
}


# drop reasons of joint states (keys of a role's `dropped` in the manifest)
NAME_POSITION_MISMATCH = "joint_names_positions_mismatch"
NAME_VELOCITY_MISMATCH = "joint_names_velocities_mismatch"
NON_FINITE_POSITION = "non_finite_position"
NON_FINITE_VELOCITY = "non_finite_velocity"

OPTIONAL_ROLES = {"tf"}  # camera poses over time: only a fallback for /tf_static, never "missing"
OUTPUT_IS_FOLDER = True  # `-o` names a folder, replaced as a whole (stages.cli.run_command)


@dataclass(frozen=True)
class IngestParams:
    """params.yaml `ingest`."""

    gap_factor: float = param(3.0, gt=1)  # an interval over gap_factor x the median period: a gap


@dataclass
class _Role:
    """Rows and counts collected for one role while streaming."""

    topic: str
    msgtype: str = ""
    messages: int = 0
    rows: list[tuple[Any, ...]] = field(default_factory=list)  # in schema column order
    keys: list[tuple[int, ...]] = field(default_factory=list)  # (time, crc, size, part) per row
    dropped: Counter[str] = field(default_factory=Counter)
    out_of_order: int = 0
    last_time: int | None = None


def _row(role: str, rec: Any, t: int) -> list[dict[str, Any]]:
    """Return the table rows of one decoded record (TFMessage gives one per transform)."""
    if isinstance(rec, CompressedImage):
        return [
            dict(
                time_ns=t,
                log_time_ns=rec.log_time,
                frame_id=rec.frame_id,
                format=rec.format,
                width=0,
                height=0,
                nbytes=len(rec.data),
            )
        ]
    if isinstance(rec, Image):
        return [
            dict(
                time_ns=t,
                log_time_ns=rec.log_time,
                frame_id=rec.frame_id,
                format=rec.encoding,
                width=rec.width,
                height=rec.height,
                nbytes=len(rec.data),
            )
        ]
    if isinstance(rec, CameraInfo):
        return [
            dict(
                time_ns=t,
                frame_id=rec.frame_id,
                width=rec.width,
                height=rec.height,
                distortion_model=rec.distortion_model,
                d=list(rec.d),
                k=list(rec.k),
                p=list(rec.p),
            )
        ]
    if isinstance(rec, JointState):
        _check_joints(rec)
        return [
            dict(
                time_ns=t,
                log_time_ns=rec.log_time,
                name=list(rec.name),
                position=[float(v) for v in rec.position],
                velocity=[float(v) for v in rec.velocity],
            )
        ]
    if isinstance(rec, TFMessage):
        return [
            dict(
                time_ns=message_time(tf.stamp, t, "header"),
                parent=tf.parent,
                child=tf.child,
                tx=tf.translation[0],
                ty=tf.translation[1],
                tz=tf.translation[2],
                qx=tf.rotation[0],
                qy=tf.rotation[1],
                qz=tf.rotation[2],
                qw=tf.rotation[3],
            )
            for tf in rec.transforms
        ]
    if isinstance(rec, Text) and role == "glove":
        return [dict(time_ns=t, nbytes=len(rec.data))]
    if isinstance(rec, Text) and role == "trials":
        return [_trial_row(rec.data, t)]
    raise ValueError(f"unexpected record {type(rec).__name__}")


def _check_joints(rec: JointState) -> None:
    """Refuse a JointState whose values cannot be right (ee_labels drops the same ones)."""
    if len(rec.position) != len(rec.name):
        raise ValueError(NAME_POSITION_MISMATCH)
    if rec.velocity and len(rec.velocity) != len(rec.name):
        raise ValueError(NAME_VELOCITY_MISMATCH)
    if not all(math.isfinite(v) for v in rec.position):
        raise ValueError(NON_FINITE_POSITION)
    if not all(math.isfinite(v) for v in rec.velocity):
        raise ValueError(NON_FINITE_VELOCITY)


def _trial_row(text: str, t: int) -> dict[str, Any]:
    """Parse one trial event {"trial": int, "event": "start"|"end", ["pose", "repetition"]}."""
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as err:  # RecursionError: nesting too deep
        raise ValueError("malformed trial JSON") from err
    if not isinstance(obj, dict) or obj.get("event") not in ("start", "end"):
        raise ValueError("trial event without start/end")
    ints = {}
    for key in ("trial", "pose", "repetition"):
        v = obj.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"trial event with non-integer {key}")
        if v is not None and not -(2**63) <= v < 2**63:  # the trials table holds Int64
            raise ValueError(f"trial event with {key} outside the int64 range")
        ints[key] = v
    if ints["trial"] is None:
        raise ValueError("trial event without trial number")
    return dict(
        time_ns=t,
        trial=ints["trial"],
        event=obj["event"],
        pose=ints["pose"],
        repetition=ints["repetition"],
    )


def _frame(rows: list[tuple[Any, ...]], table: str) -> pl.DataFrame:
    """Build a table column by column through Arrow (polars converts list cells row by row)."""
    schema = load_schema(table).polars()
    arrays = {name: pa.array([row[j] for row in rows]) for j, name in enumerate(schema)}
    df = pl.from_arrow(pa.table(arrays))
    assert isinstance(df, pl.DataFrame)
    return df.cast(pl.Schema(schema))


class _Compact:
    """Store rows as tuples and share repeated values, so memory grows slowly with messages.

    Only the String and List[String] columns of a table are looked at (`shared`): the others
    hold numbers, and asking each of their values whether it is a string was a tenth of ingest.
    """

    def __init__(self) -> None:
        self.seen: dict[Any, Any] = {}
        self._plans: dict[str, tuple[tuple[str, ...], frozenset[int]]] = {}

    def plan(self, role: str, columns: list[str], dtypes: dict[str, str]) -> None:
        """Say which columns of `role`'s rows are strings or lists of strings."""
        shared = frozenset(i for i, c in enumerate(columns)
                           if dtypes[c] in ("String", "List[String]"))
        self._plans[role] = (tuple(columns), shared)

    def share(self, v: Any) -> Any:
        if isinstance(v, str):
            return sys.intern(v) if len(v) < 256 else v
        if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            key = tuple(v)  # joint names: one list object for every identical message
            return self.seen.setdefault(key, v)
        return v

    def row(self, role: str, row: dict[str, Any]) -> tuple[Any, ...]:
        columns, shared = self._plans[role]
        share = self.share
        return tuple(share(row[c]) if i in shared else row[c] for i, c in enumerate(columns))


def _finish(name: str, r: _Role, gap_factor: float) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Sort by time, drop exact duplicates, and describe the stream."""
    table, _ = ROLE_TABLES[name]
    order = sorted(range(len(r.rows)), key=lambda i: (r.keys[i][0], r.keys[i][1], i))
    kept, duplicates, prev = [], 0, None
    for i in order:
        if r.keys[i] == prev:
            duplicates += 1
            continue
        prev = r.keys[i]
        kept.append(r.rows[i])
    df = _frame(kept, table) if kept else empty(table)
    times = df["time_ns"].to_numpy()
    info: dict[str, Any] = {
        "topic": r.topic,
        "msgtype": r.msgtype,
        "messages": r.messages,
        "rows": df.height,
        "dropped": dict(sorted(r.dropped.items())),
        "out_of_order": r.out_of_order,
        "duplicates": duplicates,
    }
    if len(times):
        info["first_ns"], info["last_ns"] = int(times[0]), int(times[-1])
    if len(times) > 1:
        dt = np.diff(times)
        span = (times[-1] - times[0]) / 1e9
        med = float(np.median(dt[dt > 0])) if (dt > 0).any() else 0.0
        gaps = dt > gap_factor * med if med else np.zeros(len(dt), bool)
        info["rate_hz"] = round((len(times) - 1) / span, 6) if span > 0 else None
        info["gaps"] = int(gaps.sum())
        info["max_gap_s"] = round(float(dt.max()) / 1e9, 9)
    return df, info


def ingest(path: Path, roles: Roles, p: IngestParams) -> tuple[dict[str, pl.DataFrame], dict]:
    """Read one recording; return {role: table} and its manifest (pure apart from reading)."""
    by_topic = {topic: role for role, topic in roles.by_role().items()}
    collected: dict[str, _Role] = {}
    compact = _Compact()
    for role, (table, _) in ROLE_TABLES.items():
        cols = load_schema(table).columns
        compact.plan(role, [c.name for c in cols], {c.name: c.dtype for c in cols})
    other: Counter[str] = Counter()
    undecodable: dict[str, dict[str, Any]] = {}
    with open_recording(path) as rec:
        channels = rec.channels()
        for ch in channels:
            if ch.topic not in by_topic:
                continue
            if ch.encoding not in DECODABLE_ENCODINGS:  # this role is lost, the others are not
                undecodable[by_topic[ch.topic]] = {
                    "topic": ch.topic, "msgtype": ch.msgtype, "encoding": ch.encoding,
                    "messages": ch.count,
                }  # fmt: skip
                continue
            collected[by_topic[ch.topic]] = _Role(topic=ch.topic, msgtype=ch.msgtype)
        wanted = [c.topic for c in collected.values()]
        for raw, record, error in rec.decoded(wanted) if wanted else ():
            r = collected[by_topic[raw.topic]]
            r.messages += 1
            if record is None:
                r.dropped[error or f"undecodable {raw.msgtype}"] += 1
                continue
            _, accepted = ROLE_TABLES[by_topic[raw.topic]]
            if not isinstance(record, accepted):
                r.dropped[f"unexpected type {raw.msgtype}"] += 1
                continue
            t = message_time(record.stamp, raw.log_time, roles.time_source)
            try:
                rows = _row(by_topic[raw.topic], record, t)
            except ValueError as err:
                r.dropped[str(err)] += 1
                continue
            if r.last_time is not None and t < r.last_time:
                r.out_of_order += 1
            r.last_time = t if r.last_time is None else max(r.last_time, t)
            crc, size = zlib.crc32(raw.data), len(raw.data)
            role = by_topic[raw.topic]
            for part, row in enumerate(rows):  # a TFMessage gives several rows
                r.rows.append(compact.row(role, row))
                r.keys.append((row["time_ns"], crc, size, part))
        salvage = rec.salvage
    for ch in channels:
        if ch.topic not in by_topic:
            other[ch.topic] += ch.count or 0
    tables, role_info = {}, {}
    for name in sorted(collected):
        tables[name], role_info[name] = _finish(name, collected[name], p.gap_factor)
    manifest = {
        "session": session_name(path),
        "recording": str(path),
        "roles": role_info,
        "roles_missing": sorted(
            set(roles.by_role()) - set(collected) - set(undecodable) - OPTIONAL_ROLES
        ),
        "roles_undecodable": dict(sorted(undecodable.items())),
        "other_topics": {
            c.topic: {"msgtype": c.msgtype, "messages": c.count}
            for c in sorted(channels, key=lambda c: c.topic)
            if c.topic not in by_topic
        },
        "salvage": salvage.record(),
    }
    return tables, manifest


def write_outputs(tables: dict[str, pl.DataFrame], manifest: dict, out_dir: Path) -> None:
    """Write one Parquet per role and manifest.json as a new folder swapped in whole.

    The manifest lists the files; a folder holding anything else (files ingest did not write)
    is refused, never emptied.
    """
    files = sorted([f"{role}.parquet" for role in tables] + ["manifest.json"])

    def fill(tmp: Path) -> None:
        for role, df in tables.items():
            write_table(df, ROLE_TABLES[role][0], tmp / f"{role}.parquet")
        write_json({**manifest, "files": files}, tmp / "manifest.json")

    replace_folder(out_dir, fill, ours=_is_ingest_output)


def _is_ingest_output(folder: Path) -> bool:
    """Return whether every entry of `folder` is a file an earlier ingest listed as its own."""
    try:
        listed = json.loads((folder / "manifest.json").read_text()).get("files")
    except (OSError, ValueError, AttributeError):
        return False
    if not isinstance(listed, list):  # a manifest from before `files`: the names ingest writes
        listed = [f"{role}.parquet" for role in ROLE_TABLES] + ["manifest.json"]
    return {p.name for p in folder.iterdir()} <= set(map(str, listed))


def _load(params_path: str | Path) -> tuple[Roles, IngestParams]:
    return (load_section(Roles, "roles", params_path),
            load_section(IngestParams, "ingest", params_path))


def ingest_to(recording: Path, out_dir: Path, roles: Roles, p: IngestParams) -> dict:
    """Ingest one recording into out_dir; return its manifest."""
    tables, manifest = ingest(recording, roles, p)
    write_outputs(tables, manifest, out_dir)
    return manifest


def run_recording(recording: Path, output: Path, params_path: str | Path) -> None:
    """Ingest one recording (`reachcast ingest REC -o DIR`, and the DVC stage's per recording)."""
    roles, p = _load(params_path)
    _warn(ingest_to(recording, output, roles, p))


def _warn(manifest: dict) -> None:
    """Print one `warning:` line per role that could not be read."""
    rec = printable(str(manifest["recording"]))  # damage itself is announced by stages.cli
    for role, u in manifest.get("roles_undecodable", {}).items():
        print(f"warning: {rec}: role '{role}' ({printable(u['topic'])}) has message encoding "
              f"'{printable(str(u['encoding']))}', which reachcast cannot decode: role skipped",
              file=sys.stderr)
