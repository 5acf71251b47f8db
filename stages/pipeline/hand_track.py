"""Hand trajectory per camera-b frame: glove ArUco marker -> IPPE pose -> base_link metres."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.camera import frames, stream
from stages.core import tf
from stages.core.errors import MissingRoleError
from stages.core.params import at_least, choice, param, positive
from stages.io.base import salvage_seen
from stages.io.reader import open_recording
from stages.io.roles import Roles
from stages.runner import RecordingStage
from stages.vision import board, marker
from stages.vision.board import BoardParams


@dataclass(frozen=True)
class HandTrackParams:
    """params.yaml `hand_track`."""

    workers: int = at_least(0, default=0)  # worker processes; 0: every core
    chunk_frames: int = at_least(1, default=16)  # frames per task sent to a worker
    dictionary: str = choice(*marker.DICTIONARIES)  # cv2.aruco predefined dictionary
    marker_id: int = at_least(0, default=7)  # the glove's marker
    marker_size_m: float = positive(0.05)  # side of the marker's black square, metres
    edge_refine: bool = True  # re-fit corners from the four edges after cornerSubPix
    roi_search: bool = True  # search near the previous frame's marker first (then whole frame)
    board: BoardParams | None = None  # a grid or ChArUco board instead of one marker
    camera_frame: str = "camera_b_optical"  # the hand camera's frame in /tf_static or /tf
    base_frame: str = "base_link"  # output frame (UR5 base)
    extrinsics: tf.Extrinsics | None = None  # camera_frame's pose in base_frame, if not in tf
    max_speed_m_s: float = positive(3.0)  # faster than this between accepted points: impossible
    jump_tolerance_m: float = at_least(0, default=0.03)  # noise allowance on top of the speed limit
    reanchor_frames: int = at_least(1, default=5)  # consistent rejected points restart the filter
    intrinsics: tuple[float, ...] | None = param(None, gt=0, length=4)  # [fx, fy, cx, cy] px
    focal_range: tuple[float, float] = param((0.1, 20.0), gt=0, length=2)  # fx, fy / max(w, h)
    max_image_pixels: int = at_least(1, 4096 * 4096)  # larger frames: dropped, image_too_large


_WORKER: dict[str, Any] = {}


def _init_worker(p: dict[str, Any], k: np.ndarray, d: np.ndarray) -> None:
    import cv2

    cv2.setNumThreads(1)  # one core per worker process
    _WORKER.update(p=p, k=k, d=d, det=marker.make_detector(p["dictionary"]))
    _WORKER["board"] = board.make_finder(p["board"], p["dictionary"]) if p["board"] else None


def _process_chunk(chunk: list[stream.Frame]) -> list[tuple[Any, ...]]:
    """Decode frames and find the marker; one result tuple per frame (a row or a drop).

    Within a chunk the previous frame's corners narrow the next search (roi_search); each chunk
    starts afresh, so the output does not depend on the number of workers.
    """
    p = _WORKER["p"]
    out: list[tuple[Any, ...]] = []
    near = None
    for t, i, rec in chunk:
        img, reason = frames.decode(rec, gray=True)  # the detector works on grey
        if img is None:
            out.append(("drop", reason))
            continue
        if _WORKER["board"] is not None:  # tvec: the board's reported point
            m = board.find_board(_WORKER["board"], img, _WORKER["k"], _WORKER["d"],
                                 edge_refine=p["edge_refine"], near=near)  # fmt: skip
        else:
            m = marker.find_marker(
                _WORKER["det"], img, p["marker_id"], p["marker_size_m"], _WORKER["k"],
                _WORKER["d"], edge_refine=p["edge_refine"], near=near,
            )  # fmt: skip
        if m is None:
            near = None
            out.append(("row", t, i, False, None, None, None, None, None))
        else:
            near = m.corners if p["roi_search"] else None
            x, y, z = (float(v) for v in m.tvec)
            out.append(("row", t, i, True, m.marker_id, x, y, z, m.reproj_err_px))
    return out


def speed_filter(
    t_ns: np.ndarray, xyz: np.ndarray, detected: np.ndarray, p: HandTrackParams
) -> np.ndarray:
    """Return a mask of detections that move impossibly fast from the last accepted point.

    A run of `reanchor_frames` rejected points that agree with each other means the anchor was
    the outlier: the filter restarts at the newest of them (the earlier ones stay rejected).
    """
    rejected = np.zeros(len(t_ns), dtype=bool)
    last: tuple[int, np.ndarray] | None = None
    streak: list[int] = []
    for i in np.flatnonzero(detected):
        if last is None:
            last = (int(t_ns[i]), xyz[i])
            continue

        def ok(a: tuple[int, np.ndarray], j: int = int(i)) -> bool:
            dt = max(t_ns[j] - a[0], 0) / 1e9
            return bool(np.linalg.norm(xyz[j] - a[1]) <= p.max_speed_m_s * dt + p.jump_tolerance_m)

        if ok(last):
            last, streak = (int(t_ns[i]), xyz[i]), []
            continue
        rejected[i] = True
        if streak and not ok((int(t_ns[streak[-1]]), xyz[streak[-1]])):
            streak = []
        streak.append(int(i))
        if len(streak) >= p.reanchor_frames:
            rejected[i] = False
            last, streak = (int(t_ns[i]), xyz[i]), []
    return rejected


_F = pl.Float64
_ROW = {
    "time_ns": pl.Int64,
    "_i": pl.Int64,
    "detected": pl.Boolean,
    "marker_id": pl.Int64,
    "cam_x": _F,
    "cam_y": _F,
    "cam_z": _F,
    "reproj_err_px": _F,
}


def hand_track_table(
    rows: list[tuple[Any, ...]], t_base_cam: np.ndarray | tf.CameraPose, p: HandTrackParams
) -> pl.DataFrame:
    """Sort rows by time, move positions to the base frame, flag impossible jumps.

    t_base_cam: the camera's pose (4x4, metres), or a CameraPose looked up at each frame time
    (a frame before the camera's first /tf pose keeps its camera-frame point, x, y, z null).
    """
    rows = sorted(rows, key=lambda r: (r[0], r[1]))
    df = pl.DataFrame(rows, schema=_ROW, orient="row").drop("_i")
    cam = df.select("cam_x", "cam_y", "cam_z").to_numpy().astype(np.float64)
    if isinstance(t_base_cam, tf.CameraPose):
        m = t_base_cam.at(df["time_ns"].to_numpy())  # (N, 4, 4)
        base = np.einsum("nij,nj->ni", m[:, :3, :3], cam) + m[:, :3, 3]
    else:
        base = cam @ t_base_cam[:3, :3].T + t_base_cam[:3, 3]
    det = df["detected"].to_numpy().astype(bool) & np.isfinite(base).all(axis=1)
    rejected = speed_filter(df["time_ns"].to_numpy(), base, det, p)
    base[rejected] = np.nan
    return df.with_columns(
        pl.Series("x", base[:, 0]).fill_nan(None),
        pl.Series("y", base[:, 1]).fill_nan(None),
        pl.Series("z", base[:, 2]).fill_nan(None),
        pl.Series("rejected", rejected),
    )


def hand_track(path: Path, p: HandTrackParams, roles: Roles) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Run the stage on one recording; return (table, metrics)."""
    board.check_target(p.dictionary, p.marker_id, asdict(p.board) if p.board else None)
    counts: Counter[str] = Counter()
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
        if roles.hand_image not in topics:
            raise MissingRoleError(path, "hand_image", roles.hand_image, topics)
        k, d, source = stream.role_camera(rec, path, topics, roles, "hand", p, "hand_track")
        t_base_cam = stream.role_pose(rec, path, topics, roles, p, "hand_track")
        rows = stream.role_rows(rec, path, roles, "hand", p, _process_chunk, counts=counts,
                                initializer=_init_worker, initargs=(asdict(p), k, d),
                                label="hand-track")
    df = hand_track_table(rows, t_base_cam, p)
    n_det = int(df["detected"].sum()) if df.height else 0
    metrics = {
        "recording": str(path),
        "salvage": salvage_seen(path),  # what reading a damaged file lost
        "rows_in": counts["messages_in"],
        "rows_kept": df.height,
        "dropped": stream.dropped(counts),
        "detected": n_det,
        "detected_fraction": round(n_det / df.height, 6) if df.height else 0.0,
        "rejected_by_speed_limit": int(df["rejected"].sum()) if df.height else 0,
        "median_reproj_err_px": (
            round(float(np.nanmedian(df["reproj_err_px"].to_numpy())), 4) if n_det else None
        ),
        "intrinsics_source": source,
        "extrinsics_source": t_base_cam.source,  # tf_static | tf | params
        "camera_pose": t_base_cam.describe(int(df["time_ns"][0]) if df.height else None),
        "no_camera_pose": (  # detections before the camera's first /tf pose: x, y, z null
            int((df["detected"] & ~df["rejected"] & df["x"].is_null()).sum()) if df.height else 0
        ),
    }
    return df, metrics


def _summary(df: pl.DataFrame, m: dict[str, Any], p: HandTrackParams) -> str:
    return (f"hand-track: {df.height} rows, marker in {m['detected']}, "
            f"{m['rejected_by_speed_limit']} rejected, "
            f"{sum(m['dropped'].values())} frame(s) dropped")


# `reachcast hand-track RECORDING -o OUT.parquet` (+ OUT.metrics.json); stages/runner.py
STAGE = RecordingStage("hand_track", HandTrackParams, "hand_track", hand_track, _summary)
