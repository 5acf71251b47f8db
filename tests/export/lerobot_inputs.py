"""Small synthetic sessions for the LeRobot export: real MCAP recordings written with the
project's writer and ingested by the real ingest stage; the feature tables and datasets the
export reads are written through their schemas with known values.

One reaching session (two cameras with frames dropped, jittered stamps, three trials) and one
poses session without cameras.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import polars as pl
import yaml

from stages.core.schema import write_json, write_table
from stages.io.records import CompressedImage, JointState, Text
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.kinematics.ur5 import JOINT_NAMES
from stages.pipeline.ingest import IngestParams, ingest_to

ROOT = Path(__file__).resolve().parents[2]
S = 1_000_000_000
T0 = 1_700_000_000 * S
W, H = 96, 64
N_FRAMES = 120  # 4 s at 30 fps
DROPPED = {40, 41, 77}  # camera frames never written (the grid repeats a neighbour)
EXTRA = 100  # a second frame 15 ms after this one (one of the two is not shown)
TRIALS = [(0.5, 1.4), (1.8, 2.6), (3.0, 3.8)]  # s from T0
CAMERAS = {"/camera_a/image/compressed": 0, "/camera_b/image/compressed": 1}


def frame_time(i: int) -> int:
    """Return camera frame i's header stamp (ns): 30 fps with a +-2 ms seeded jitter."""
    jitter = np.random.default_rng(i).integers(-2_000_000, 2_000_000)
    return T0 + round(i * S / 30) + int(jitter)


def picture(i: int, cam: int) -> np.ndarray:
    """Return frame i of camera cam as (H, W, 3) uint8 BGR: a gradient and a moving square."""
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([(x * 2 + 40 * cam) % 256, (y * 3) % 256, np.full_like(x, 90 + 60 * cam)],
                   axis=-1).astype(np.uint8)
    c = 8 + (i * 3) % (W - 24)
    img[20:40, c:c + 16] = (250, 250, 250)
    return np.ascontiguousarray(img)


def jpeg(i: int, cam: int) -> bytes:
    return cv2.imencode(".jpg", picture(i, cam), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


def write_reach_recording(path: Path) -> None:
    """Write the reaching session: both cameras, UR5 joints at 125 Hz, trial events."""
    with RecordingWriter(path, chunk_size=1 << 16) as w:
        for i in range(N_FRAMES):
            stamps = [] if i in DROPPED else [frame_time(i)]
            if i == EXTRA:
                stamps.append(frame_time(i) + 15_000_000)
            for t in stamps:
                for topic, cam in CAMERAS.items():
                    frame = "camera_a_optical" if cam == 0 else "camera_b_optical"
                    w.write(topic, CompressedImage(t, t + 1_000_000, frame, "jpeg",
                                                   jpeg(i, cam)), log_time=t + 1_000_000)
            for k in range(4):  # joints at 120 Hz between this frame and the next
                tj = T0 + (i * 4 + k) * 8_333_333
                q = (0.01 * i, -1.2, 1.0, -1.4, -1.57, 0.001 * k)
                w.write("/joint_states", JointState(tj, tj, JOINT_NAMES, q, (0.0,) * 6, ()),
                        log_time=tj + 1)
            for n, (a, b) in enumerate(TRIALS, start=1):
                for ev, ts in (("start", a), ("end", b)):
                    te = T0 + round(ts * S)
                    if T0 + round(i * S / 30) <= te < T0 + round((i + 1) * S / 30):
                        w.write("/trial", Text(te, te, json.dumps({"trial": n, "event": ev})),
                                log_time=te + 2)


def write_poses_recording(path: Path, *, cameras: bool = False) -> None:
    """Write the poses session: trial events with pose and repetition ids (and the cameras)."""
    with RecordingWriter(path) as w:
        for i in range(N_FRAMES if cameras else 0):
            t = frame_time(i)
            for topic, cam in CAMERAS.items():
                w.write(topic, CompressedImage(t, t, "camera", "jpeg", jpeg(i, cam)), log_time=t)
        k = 0
        for pose in (1, 2):
            for rep in (1, 2):
                a = T0 + k * S
                for ev, ts in (("start", a), ("end", a + 600_000_000)):
                    text = json.dumps({"trial": k + 1, "event": ev, "pose": pose,
                                       "repetition": rep})
                    w.write("/trial", Text(ts, ts, text), log_time=ts)
                k += 1


def _masked(values: np.ndarray, keep: np.ndarray, dtype: Any = pl.Float64) -> pl.Series:
    """Return values as a series with nulls where `keep` is false."""
    return pl.Series([v if k else None for v, k in zip(values.tolist(), keep.tolist(),
                                                       strict=True)], dtype=dtype)


def write_features(work: Path, session: str) -> None:
    """Write hand_track, head_pose and ee tables for the reaching session from ingest's index."""
    interim = work / "interim" / session
    hand_t = pl.read_parquet(interim / "hand_image.parquet")["time_ns"].to_numpy()
    face_t = pl.read_parquet(interim / "face_image.parquet")["time_ns"].to_numpy()
    n = hand_t.size
    seen = np.ones(n, bool)
    seen[10:14] = False  # the marker unseen for four frames
    hand = pl.DataFrame({
        "time_ns": hand_t, "detected": seen, "marker_id": _masked(np.full(n, 7), seen, pl.Int64),
        "cam_x": _masked(0.3 + 0.001 * np.arange(n), seen), "cam_y": _masked(np.full(n, 0.1), seen),
        "cam_z": _masked(np.full(n, 0.9), seen), "reproj_err_px": _masked(np.full(n, 0.3), seen),
        "x": _masked(0.3 + 0.001 * np.arange(n), seen), "y": _masked(np.full(n, 0.2), seen),
        "z": _masked(np.full(n, 0.1), seen), "rejected": np.zeros(n, bool)})
    write_table(hand, "hand_track", work / "features/hand_track" / f"{session}.parquet")
    m = face_t.size
    found = np.ones(m, bool)
    found[5] = False
    ang = _masked(np.linspace(-10, 10, m), found)
    head = pl.DataFrame({
        "time_ns": face_t, "face_found": found, "roll_raw": ang, "pitch_raw": ang,
        "yaw_raw": ang, "reproj_err_px": _masked(np.full(m, 1.0), found),
        "face_score": found.astype(float), "redetected": np.zeros(m, bool),
        "head_x_m": _masked(np.zeros(m), found), "head_y_m": _masked(np.zeros(m), found),
        "head_z_m": _masked(np.full(m, 0.8), found), "roll": ang, "pitch": ang, "yaw": ang,
        "jump": np.zeros(m, bool)})
    write_table(head, "head_pose", work / "features/head_pose" / f"{session}.parquet")
    j = pl.read_parquet(interim / "joints.parquet")
    pos = np.array(j["position"].to_list())
    ee = pl.DataFrame({"time_ns": j["time_ns"], "x": pos[:, 0], "y": pos[:, 1] + 1.0,
                       "z": pos[:, 2], **{name: pos[:, k] for k, name in enumerate(JOINT_NAMES)}})
    write_table(ee, "ee", work / "features/ee" / f"{session}.parquet")


def write_datasets(work: Path, reach_session: str, poses_session: str,
                   trials: list[int]) -> None:
    """Write reach.parquet (the given trials, fraction 1), hand_motion.parquet and its norm."""
    rows = []
    for n in trials:
        a, b = TRIALS[n - 1]
        rows.append({"session": reach_session, "participant": "p01", "trial": n,
                     "fraction": 1.0, "n_points": 2, "traj": [0.0] * 6, "t_obs_s": 0.5,
                     "gaze_roll": 0.0, "gaze_pitch": 0.0, "gaze_yaw": 0.0,
                     "gaze_mean_roll": 0.0, "gaze_mean_pitch": 0.0, "gaze_mean_yaw": 0.0,
                     "label_x": 0.5, "label_y": -0.1 * n, "label_z": 0.2, "robot_moved": False,
                     "onset_ns": T0 + round((a + 0.1) * S), "end_ns": T0 + round((b - 0.1) * S),
                     "gap_s": 0.0, "samples": 2, "staleness_s": 0.0, "end_source": "hand",
                     "longest_gap_s": 0.0, "marker_share": 1.0, "lost_at_end": False,
                     "face_lost": False})
    write_table(pl.DataFrame(rows), "reach", work / "datasets/reach.parquet")
    motion = []
    k = 0
    for pose in (1, 2):
        for rep in (1, 2):
            for step in range(5):
                motion.append({"session": poses_session, "participant": "p01", "pose": pose,
                               "repetition": rep, "step": step, "segment": 0,
                               "time_ns": T0 + k * S + 100_000_000 * (step + 1),
                               **{jn: (10.0 * pose + step + i) / 360.0
                                  for i, jn in enumerate(SHADOW_JOINTS)}})
            k += 1
    write_table(pl.DataFrame(motion), "hand_motion", work / "datasets/hand_motion.parquet")
    write_json({"method": "divide360", "mean": {j: 0.0 for j in SHADOW_JOINTS},
                "std": {j: 360.0 for j in SHADOW_JOINTS}}, work / "datasets/hand_motion.norm.json")


def params_file(work: Path, **export: Any) -> Path:
    """Write the repository's params.yaml with raw_dir and the export section set for tests."""
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    data["dataset"]["raw_dir"] = str(work / "raw")
    data["export"] |= {"workers": 1, **export}
    path = work / f"params-{len(list(work.glob('params-*')))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def build_inputs(work: Path, *, trials: list[int] | None = None,
                 poses_cameras: bool = False) -> Path:
    """Write the two recordings, ingest them and write the tables; return the work folder."""
    raw = work / "raw"
    raw.mkdir(parents=True)
    write_reach_recording(raw / "p01-reach.mcap")
    write_poses_recording(raw / "p01-poses.mcap", cameras=poses_cameras)
    for s in ("p01-reach", "p01-poses"):
        ingest_to(raw / f"{s}.mcap", work / "interim" / s, Roles(), IngestParams())
    write_features(work, "p01-reach")
    write_datasets(work, "p01-reach", "p01-poses", trials or [1, 2, 3])
    return work


def export(work: Path, out: Path, params: Path, metrics: Path | None = None) -> int:
    """Run the export stage as DVC does; return its exit status."""
    from stages.pipeline import export_lerobot

    return export_lerobot.main([
        "--params", str(params), "lerobot", "--out", str(out), "--interim", str(work / "interim"),
        "--features", str(work / "features"), "--datasets", str(work / "datasets"),
        "--metrics", str(metrics or out.parent / f"{out.name}.metrics.json")])
