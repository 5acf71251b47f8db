"""End-effector position per joint state, in base_link (the reach end-point labels' source).

The arm is `ee_labels.robot`: a bundled UR3, UR5 or UR10 (example-robot-data) or a URDF file;
its chain from the URDF root to `ee_frame` must have six joints (the ee table's joint columns).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.core.errors import MissingRoleError, ParamsError
from stages.io.base import salvage_seen
from stages.io.reader import open_recording
from stages.io.records import JointState
from stages.io.roles import Roles, message_time
from stages.kinematics import arm, ur5
from stages.runner import RecordingStage

NONFINITE = "nonfinite_joint"
OUT_OF_LIMITS = "out_of_limits"
DUPLICATE = "duplicate_time"
LENGTH = "names_positions_mismatch"
MISSING_JOINT = "missing_joint"
# schemas/ee.yaml's joint columns: the chain's joints, root to ee_frame, named as on the UR arms
JOINT_COLUMNS = ur5.JOINT_NAMES


@dataclass(frozen=True)
class EeParams:
    """params.yaml `ee_labels`."""

    check_limits: bool = True  # drop states with a joint outside the URDF's position limits
    robot: str = "ur5"  # ur3 | ur5 | ur10 (example-robot-data) | a path to a .urdf file
    ee_frame: str = "tool0"  # URDF frame whose origin is the end-effector position
    base_frame: str = "base_link"  # URDF frame the positions are expressed in
    joint_prefix: str = ""  # JointState name = joint_prefix + URDF joint name ("ur_")


def load_arm(p: EeParams) -> arm.Arm:
    """Return the arm of `p` (robot, ee_frame, base_frame); its chain must have six joints."""
    try:
        a = arm.load(p.robot, p.ee_frame, p.base_frame)
    except arm.UrdfError:
        raise  # names the URDF file and the reason already
    except arm.KinematicsError as err:  # not a bundled arm's name nor a .urdf path
        raise ParamsError(f"ee_labels.robot: {err}") from err
    if len(a.joint_names) != len(JOINT_COLUMNS):
        raise arm.UrdfError(
            a.urdf,
            f"the chain {p.base_frame} -> {p.ee_frame} has {len(a.joint_names)} joints "
            f"({', '.join(a.joint_names) or 'none'}); the ee table holds {len(JOINT_COLUMNS)}",
        )
    return a


def ee_table(
    times_ns: np.ndarray, q: np.ndarray, p: EeParams, robot: arm.Arm | None = None
) -> tuple[pl.DataFrame, dict[str, int]]:
    """Return the ee table of joint states (N,) ns and (N, 6) chain values, and {drop: count}."""
    a = robot if robot is not None else load_arm(p)
    t = np.asarray(times_ns, dtype=np.int64)
    qa = np.asarray(q, dtype=np.float64).reshape(-1, len(JOINT_COLUMNS))
    drops: Counter[str] = Counter()
    ok = np.all(np.isfinite(qa), axis=1)
    drops[NONFINITE] += int((~ok).sum())
    if p.check_limits:
        inside = np.all((qa >= a.lower) & (qa <= a.upper), axis=1)
        drops[OUT_OF_LIMITS] += int((ok & ~inside).sum())
        ok &= inside
    t, qa = t[ok], qa[ok]
    order = np.argsort(t, kind="stable")
    t, qa = t[order], qa[order]
    first = np.ones(len(t), dtype=bool)
    first[1:] = t[1:] != t[:-1]
    drops[DUPLICATE] += int((~first).sum())
    t, qa = t[first], qa[first]
    xyz = a.fk(qa) if len(qa) else np.zeros((0, 3))
    cols: dict[str, Any] = {"time_ns": pl.Series(t, dtype=pl.Int64)}
    cols.update({axis: xyz[:, k] for k, axis in enumerate("xyz")})
    cols.update({name: qa[:, k] for k, name in enumerate(JOINT_COLUMNS)})
    return pl.DataFrame(cols), {k: v for k, v in sorted(drops.items()) if v}


def read_joints(
    path: Path, roles: Roles, robot: arm.Arm | None = None, prefix: str = ""
) -> tuple[np.ndarray, np.ndarray, Counter[str], Counter[str]]:
    """Return (times ns, (N, k) chain values, drop counts, {absent joint: states}) of a recording.

    Joints are matched by name (`prefix` + the URDF name), in any order, extras ignored; a state
    lacking a chain joint is dropped and counted as missing_joint.
    """
    a = robot if robot is not None else ur5.ur5()
    drops: Counter[str] = Counter()
    absent: Counter[str] = Counter()  # which chain joints the dropped states lacked
    lacking: dict[tuple[str, ...], tuple[str, ...]] = {}
    times: list[int] = []
    rows: list[np.ndarray] = []
    lookup: dict[tuple[str, ...], np.ndarray | None] = {}  # names -> indices (None: lacks one)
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
            names = tuple(record.name)
            if names not in lookup:
                try:
                    lookup[names] = a.joint_index(names, prefix)
                except arm.MissingJointError as err:
                    lookup[names], lacking[names] = None, err.missing
            index = lookup[names]
            if index is None:
                drops[MISSING_JOINT] += 1
                absent.update(lacking[names])
                continue
            rows.append(np.asarray(record.position, dtype=np.float64)[index])
            times.append(message_time(record.stamp, raw.log_time, roles.time_source))
    q = np.stack(rows) if rows else np.zeros((0, len(a.joint_names)))
    return np.array(times, dtype=np.int64), q, drops, absent


def ee_labels(path: Path, p: EeParams, roles: Roles) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Run the stage on one recording; return (table, metrics)."""
    a = load_arm(p)
    times, q, read_drops, absent = read_joints(path, roles, a, p.joint_prefix)
    df, drops = ee_table(times, q, p, a)
    dropped = dict(sorted((read_drops + Counter(drops)).items()))
    metrics = {
        "recording": str(path),
        "robot": p.robot,
        "ee_frame": p.ee_frame,
        "frame": p.base_frame,
        "joints": [p.joint_prefix + j for j in a.joint_names],
        "states_in": len(times) + sum(read_drops.values()),
        "states_kept": df.height,
        "dropped": dropped,
        "missing_joints": dict(sorted(absent.items())),  # joint -> states dropped lacking it
        "salvage": salvage_seen(path),  # what reading a damaged file lost
    }
    return df, metrics


def _summary(df: pl.DataFrame, m: dict[str, Any], p: EeParams) -> str:
    return f"ee-labels: {m['states_kept']} of {m['states_in']} states"


# `reachcast ee-labels RECORDING -o OUT.parquet` (+ OUT.metrics.json); stages/runner.py
STAGE = RecordingStage("ee_labels", EeParams, "ee", ee_labels, _summary)
