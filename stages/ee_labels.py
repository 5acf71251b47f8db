"""UR5 tool0 position per joint state, in base_link (the reach end-point labels' source)."""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.core.errors import MissingRoleError
from stages.core.params import load_section
from stages.core.schema import write_json, write_table
from stages.io.reader import open_recording
from stages.io.records import JointState
from stages.io.roles import Roles
from stages.kinematics import ur5

NONFINITE = "nonfinite_joint"
OUT_OF_LIMITS = "out_of_limits"
DUPLICATE = "duplicate_time"
LENGTH = "names_positions_mismatch"


@dataclass(frozen=True)
class EeParams:
    """params.yaml `ee_labels`."""

    check_limits: bool = True  # drop states with a joint outside the URDF's position limits


def ee_table(
    times_ns: np.ndarray, q: np.ndarray, p: EeParams
) -> tuple[pl.DataFrame, dict[str, int]]:
    """Return the ee table of joint states (N,) ns and (N, 6) rad, and {drop reason: count}."""
    t = np.asarray(times_ns, dtype=np.int64)
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 6)
    drops: Counter[str] = Counter()
    ok = np.all(np.isfinite(qa), axis=1)
    drops[NONFINITE] += int((~ok).sum())
    if p.check_limits:
        m = ur5.model()
        inside = np.all((qa >= m.lowerPositionLimit) & (qa <= m.upperPositionLimit), axis=1)
        drops[OUT_OF_LIMITS] += int((ok & ~inside).sum())
        ok &= inside
    t, qa = t[ok], qa[ok]
    order = np.argsort(t, kind="stable")
    t, qa = t[order], qa[order]
    first = np.ones(len(t), dtype=bool)
    first[1:] = t[1:] != t[:-1]
    drops[DUPLICATE] += int((~first).sum())
    t, qa = t[first], qa[first]
    xyz = ur5.fk(qa) if len(qa) else np.zeros((0, 3))
    cols: dict[str, Any] = {"time_ns": pl.Series(t, dtype=pl.Int64)}
    cols.update({axis: xyz[:, k] for k, axis in enumerate("xyz")})
    cols.update({name: qa[:, k] for k, name in enumerate(ur5.JOINT_NAMES)})
    return pl.DataFrame(cols), {k: v for k, v in sorted(drops.items()) if v}


def read_joints(path: Path, roles: Roles) -> tuple[np.ndarray, np.ndarray, Counter[str]]:
    """Return (times ns, (N, 6) rad, drop counts) of the joints role of a recording.

    Joints are matched by name; a state lacking a UR5 joint raises KinematicsError (wrong topic or
    robot, not noise).
    """
    drops: Counter[str] = Counter()
    times: list[int] = []
    rows: list[np.ndarray] = []
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
        if roles.joints not in topics:
            raise MissingRoleError(path, "joints", roles.joints, topics)
        for raw, record, error in rec.decoded([roles.joints]):
            if not isinstance(record, JointState):
                drops[error or f"unexpected type {raw.msgtype}"] += 1
                continue
            if len(record.name) != len(record.position):
                drops[LENGTH] += 1
                continue
            try:
                rows.append(ur5.joint_vector(record.name, record.position))
            except ur5.KinematicsError as err:
                raise ur5.KinematicsError(f"{path}: {roles.joints}: {err}") from err
            use_header = roles.time_source == "header" and record.stamp
            times.append(int(record.stamp if use_header else raw.log_time))
    q = np.stack(rows) if rows else np.zeros((0, 6))
    return np.array(times, dtype=np.int64), q, drops


def ee_labels(path: Path, p: EeParams, roles: Roles) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Run the stage on one recording; return (table, metrics)."""
    times, q, read_drops = read_joints(path, roles)
    df, drops = ee_table(times, q, p)
    dropped = dict(sorted((read_drops + Counter(drops)).items()))
    metrics = {
        "recording": str(path),
        "frame": ur5.BASE_FRAME,
        "states_in": len(times) + sum(read_drops.values()),
        "states_kept": df.height,
        "dropped": dropped,
    }
    return df, metrics


def metrics_path(out: str | Path) -> Path:
    """Return OUT's metrics JSON path: same stem, .metrics.json."""
    o = Path(out)
    return o.with_name(o.stem + ".metrics.json")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("recording", type=Path, help="MCAP file or bag")
    parser.add_argument("-o", "--output", type=Path, required=True, help="OUT.parquet")


def write(recording: Path, out: Path, p: EeParams, roles: Roles) -> dict[str, Any]:
    """Label one recording into OUT.parquet and OUT.metrics.json; return the metrics."""
    df, metrics = ee_labels(recording, p, roles)
    write_table(df, "ee", out)
    write_json(metrics, metrics_path(out))
    return metrics


def run(args: argparse.Namespace) -> int:
    """`reachcast ee-labels RECORDING -o OUT.parquet` (+ OUT.metrics.json)."""
    p = load_section(EeParams, "ee_labels", args.params)
    roles = load_section(Roles, "roles", args.params)
    m = write(args.recording, args.output, p, roles)
    print(f"ee-labels: {m['states_kept']} of {m['states_in']} states -> {args.output}")
    return 0
