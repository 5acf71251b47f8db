"""Head pose (roll, pitch, yaw) per camera-a frame: FaceMesh landmarks, PnP, neutral offset."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.camera import frames, stream
from stages.core import geometry, tf
from stages.core.errors import MissingRoleError, ParamsError, RecordingError
from stages.core.params import at_least, choice, fraction, param, positive
from stages.io.base import salvage_seen
from stages.io.reader import open_recording
from stages.io.records import Text
from stages.io.roles import Roles
from stages.runner import RecordingStage
from stages.vision import face


@dataclass(frozen=True)
class HeadPoseParams:
    """params.yaml `head_pose`."""

    workers: int = at_least(0, default=0)  # worker processes; 0: every core
    chunk_frames: int = at_least(1, default=64)  # frames per task; tracking restarts per chunk
    # chunks a task tracks side by side, their landmark crops run as one batch of the model:
    # the same results as one chunk at a time (tests/vision/test_face_batch.py); 1-4 % less CPU
    landmark_batch: int = at_least(1, default=4)
    track_score: float = fraction(0.5)  # face score (0..1) below which tracking is lost
    detect_score: float = fraction(0.6)  # BlazeFace score threshold
    jump_deg: float = positive(15.0)  # a frame this far (any angle) from its neighbours' median
    jump_window: int = at_least(1, default=2)  # neighbours on each side for the jump test
    neutral: str = choice(  # before_first_trial (else first_seconds) | first_seconds | none
        "before_first_trial", "first_seconds", "none"
    )
    neutral_window_s: float = positive(2.0)  # first_seconds window length (also the fallback), s
    intrinsics: tuple[float, ...] | None = param(None, gt=0, length=4)  # [fx, fy, cx, cy] px
    focal_range: tuple[float, float] = param((0.1, 20.0), gt=0, length=2)  # fx, fy / max(w, h)
    max_image_pixels: int = at_least(1, 4096 * 4096)  # larger frames: dropped, image_too_large
    runtime: str = choice(*face.RUNTIMES)  # auto (fastest installed) | cv2 | litert | openvino
    camera_frame: str = "camera_a_optical"  # the face camera's frame in /tf_static or /tf
    base_frame: str = "base_link"  # frame the camera's pose is recorded in (metrics)
    extrinsics: tf.Extrinsics | None = None  # camera_frame's pose in base_frame, if not in tf


NEUTRAL_METHODS = ("before_first_trial", "first_seconds", "none")
_F, _B = pl.Float64, pl.Boolean
# one worker result row: (time ns, arrival index, found, angles deg, error px, score, ..., metres)
_ROW = {
    "time_ns": pl.Int64,
    "_i": pl.Int64,
    "face_found": _B,
    "roll_raw": _F,
    "pitch_raw": _F,
    "yaw_raw": _F,
    "reproj_err_px": _F,
    "face_score": _F,
    "redetected": _B,
    "head_x_m": _F,
    "head_y_m": _F,
    "head_z_m": _F,
}

_WORKER: dict[str, Any] = {}


def _init_worker(p: dict[str, Any], k: np.ndarray, d: np.ndarray) -> None:
    import cv2

    cv2.setNumThreads(1)  # one core per worker process
    key = (p["track_score"], p["detect_score"], p["runtime"], p["landmark_batch"])
    if _WORKER.get("key") != key:  # a process that runs several recordings loads the models once
        _WORKER["tracker"] = face.FaceTracker(
            track_score=key[0], detect_score=key[1], runtime=key[2], batch=key[3]
        )
        _WORKER["key"] = key
    _WORKER["k"], _WORKER["d"], _WORKER["chunk"] = k, d, p["chunk_frames"]


def _process_chunk(task: list[stream.Frame]) -> list[tuple[Any, ...]]:
    """Decode and track a task's chunks side by side; return one result per frame (or a drop).

    A task is landmark_batch chunks of chunk_frames frames; tracking restarts at each chunk's
    first frame, so the results are those of the chunks tracked one after another.
    """
    tracker: face.FaceTracker = _WORKER["tracker"]
    n = _WORKER["chunk"]
    chunks = [task[a : a + n] for a in range(0, len(task), n)]
    out: list[list[tuple[Any, ...]]] = [[] for _ in chunks]
    rois: list[face.Roi | None] = [None] * len(chunks)
    for j in range(max((len(c) for c in chunks), default=0)):
        live: list[int] = []
        images: list[np.ndarray] = []
        for c, chunk in enumerate(chunks):
            if j >= len(chunk):
                continue
            img, reason = frames.decode(chunk[j][2])
            if img is None:
                out[c].append(("drop", reason))
                continue
            live.append(c)
            images.append(img)
        results, nxt = tracker.step_many(images, [rois[c] for c in live])
        for c, (lm, score, redetected), roi in zip(live, results, nxt, strict=True):
            rois[c] = roi
            t, i, _rec = chunks[c][j]
            out[c].append(_row(t, i, lm, score, redetected))
    return [r for rows in out for r in rows]


def _row(
    t: int, i: int, lm: np.ndarray | None, score: float, redetected: bool
) -> tuple[Any, ...]:
    """One frame's result row (see _ROW): the head pose of its landmarks, or not found."""
    pose = None if lm is None else face.solve_head_pose(lm, _WORKER["k"], _WORKER["d"])
    if pose is None:
        return ("row", t, i, False, None, None, None, None, score, redetected, None, None, None)
    x, y, z = (float(v) / 100.0 for v in pose.t_cm)
    return (
        "row", t, i, True, pose.roll, pose.pitch, pose.yaw, pose.reproj_err_px, score,
        redetected, x, y, z,
    )  # fmt: skip


def jump_flags(
    angles: np.ndarray, found: np.ndarray, threshold_deg: float, window: int
) -> np.ndarray:
    """Flag found frames whose (N, 3) angles differ from the median of found neighbours."""
    idx = np.flatnonzero(found)
    flags = np.zeros(len(found), dtype=bool)
    for j, i in enumerate(idx):
        nb = np.concatenate([idx[max(0, j - window) : j], idx[j + 1 : j + 1 + window]])
        if nb.size < 2:
            continue
        med = np.median(angles[nb], axis=0)
        flags[i] = bool(np.max(np.abs(angles[i] - med)) > threshold_deg)
    return flags


def neutral_rotation(angles: np.ndarray, usable: np.ndarray) -> np.ndarray | None:
    """Return the neutral head rotation: the median (roll, pitch, yaw) of usable frames, or None."""
    if not usable.any():
        return None
    roll, pitch, yaw = np.median(angles[usable], axis=0)
    return geometry.head_rotation(float(roll), float(pitch), float(yaw))


def relative_angles(angles: np.ndarray, r_neutral: np.ndarray) -> np.ndarray:
    """Return (N, 3) (roll, pitch, yaw) of R @ R_neutral^T: the turn away from the neutral pose."""
    out = np.full_like(angles, np.nan)
    for i, (r, p, y) in enumerate(angles):
        if np.isfinite(r):
            out[i] = geometry.head_angles(geometry.head_rotation(r, p, y) @ r_neutral.T)
    return out


def head_pose_table(
    rows: list[tuple[Any, ...]], p: HeadPoseParams, first_trial_ns: int | None
) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Sort rows by time, flag jumps, subtract the neutral pose; return (table, neutral summary)."""
    rows = sorted(rows, key=lambda r: (r[0], r[1]))
    df = pl.DataFrame(rows, schema=_ROW, orient="row").drop("_i")
    angles = df.select("roll_raw", "pitch_raw", "yaw_raw").to_numpy().astype(np.float64)
    found = df["face_found"].to_numpy().astype(bool)
    jump = jump_flags(angles, found, p.jump_deg, p.jump_window)
    t = df["time_ns"].to_numpy()
    good = found & ~jump
    method, usable = "none", np.zeros(t.size, dtype=bool)
    if p.neutral == "before_first_trial" and first_trial_ns is not None:
        method, usable = p.neutral, good & (t < first_trial_ns)
    if p.neutral != "none" and not usable.any() and t.size:  # no trial events: first seconds
        method, usable = "first_seconds", good & (t < t[0] + round(p.neutral_window_s * 1e9))
    r_n = neutral_rotation(angles, usable)
    rel = angles if r_n is None else relative_angles(angles, r_n)
    n_angles = geometry.head_angles(r_n) if r_n is not None else (0.0, 0.0, 0.0)
    df = df.with_columns(
        pl.Series("roll", rel[:, 0]).fill_nan(None),
        pl.Series("pitch", rel[:, 1]).fill_nan(None),
        pl.Series("yaw", rel[:, 2]).fill_nan(None),
        pl.Series("jump", jump),
    )
    summary = {
        "method": method if r_n is not None else "none",
        "frames": int(usable.sum()),
        "roll_deg": n_angles[0],
        "pitch_deg": n_angles[1],
        "yaw_deg": n_angles[2],
    }
    return df, summary


def _first_trial_start(rec: Any, topic: str) -> int | None:
    starts = []
    for _raw, r, _err in rec.decoded([topic]):
        if isinstance(r, Text):
            try:
                ev = json.loads(r.data)
            except (ValueError, RecursionError):  # RecursionError: nesting too deep
                continue
            if isinstance(ev, dict) and ev.get("event") == "start":
                starts.append(r.stamp)
    return min(starts) if starts else None


def _extrinsics(
    rec: Any, path: Path, roles: Roles, p: HeadPoseParams, topics: list[str]
) -> dict[str, Any]:
    """Describe the face camera's pose in base_frame for metrics; head pose stays camera-frame.

    Nothing downstream needs this pose, so a recording without one is not an error: the
    source is then null and the reason is recorded.
    """
    try:
        return stream.role_pose(rec, path, topics, roles, p, "head_pose").describe(None)
    except RecordingError as err:
        return {"source": None, "translation": None, "rotation_xyzw": None, "why": err.reason}


def head_pose(path: Path, p: HeadPoseParams, roles: Roles) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Run the stage on one recording; return (table, metrics)."""
    if p.neutral not in NEUTRAL_METHODS:
        raise ParamsError(f"head_pose.neutral must be one of {', '.join(NEUTRAL_METHODS)}")
    runtime = face.resolve_runtime(p.runtime)  # an error line here, not in a worker
    counts: Counter[str] = Counter()
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
        if roles.face_image not in topics:
            raise MissingRoleError(path, "face_image", roles.face_image, topics)
        k, d, source = stream.role_camera(rec, path, topics, roles, "face", p, "head_pose")
        first_trial = _first_trial_start(rec, roles.trials) if roles.trials in topics else None
        camera_pose = _extrinsics(rec, path, roles, p, topics)
        rows = stream.role_rows(rec, path, roles, "face", p, _process_chunk, counts=counts,
                                initializer=_init_worker,
                                initargs=({**asdict(p), "runtime": runtime}, k, d),
                                label="head-pose",
                                task_frames=p.chunk_frames * p.landmark_batch)
    df, neutral = head_pose_table(rows, p, first_trial)
    found = int(df["face_found"].sum()) if df.height else 0
    metrics = {
        "recording": str(path),
        "salvage": salvage_seen(path),  # what reading a damaged file lost
        "rows_in": counts["messages_in"],
        "rows_kept": df.height,
        "dropped": stream.dropped(counts),
        "face_found": found,
        "face_found_fraction": round(found / df.height, 6) if df.height else 0.0,
        "redetections": int(df["redetected"].sum()) if df.height else 0,
        "jumps": int(df["jump"].sum()) if df.height else 0,
        "median_reproj_err_px": (
            round(float(np.nanmedian(df["reproj_err_px"].to_numpy())), 4) if found else None
        ),
        "runtime": runtime,  # what ran the models: openvino | litert | cv2
        "intrinsics_source": source,
        "extrinsics_source": camera_pose["source"],  # tf_static | tf | params | null
        "camera_pose": camera_pose,  # T_base_camera; angles and head_* stay in the camera frame
        "neutral": {
            key: (round(v, 4) if isinstance(v, float) else v) for key, v in neutral.items()
        },
    }
    return df, metrics


def _summary(df: pl.DataFrame, m: dict[str, Any], p: HeadPoseParams) -> str:
    return (f"head-pose: {df.height} rows, face found in {m['face_found']}, "
            f"{sum(m['dropped'].values())} frame(s) dropped")


# `reachcast head-pose RECORDING -o OUT.parquet` (+ OUT.metrics.json); stages/runner.py
STAGE = RecordingStage("head_pose", HeadPoseParams, "head_pose", head_pose, _summary)
