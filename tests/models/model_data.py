"""Synthetic datasets that follow the dataset contracts (reach, hand_motion, norm, splits)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl

from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.pipeline.split import SplitParams, build_splits

FRACTIONS = [round(0.1 * i, 1) for i in range(1, 11)]


def min_jerk_path(x0: np.ndarray, xf: np.ndarray, t: np.ndarray, duration: float) -> np.ndarray:
    """Return minimum-jerk positions (len(t), 3) from x0 to xf over `duration` seconds."""
    s = np.clip(t / duration, 0, 1)[:, None]
    return x0 + (xf - x0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def make_reach(n_participants: int = 3, trials: int = 20, n_points: int = 20,
               noise_m: float = 0.002,
               fractions: list[float] | None = None, seed: int = 0) -> pl.DataFrame:
    """Return a reach table: minimum-jerk reaches to random targets, head turned toward them."""
    rng = np.random.default_rng(seed)
    fracs = FRACTIONS if fractions is None else fractions
    rows = []
    for p in range(n_participants):
        part = f"p{p + 1:02d}"
        shoulder = np.array([0.6, 0.0, 0.3]) + rng.normal(0, 0.03, 3)
        k = rng.uniform(0.2, 0.8)
        for trial in range(1, trials + 1):
            target = np.array([rng.uniform(0.2, 0.5), rng.uniform(-0.4, 0.4),
                               rng.uniform(0.1, 0.5)])
            offset = rng.normal(0, 1, 3)
            end = target + offset / np.linalg.norm(offset) * rng.uniform(0.01, 0.02)
            start = shoulder + rng.normal(0, 0.02, 3)
            dur = rng.uniform(0.8, 1.4)
            rel = target - shoulder
            yaw = k * np.degrees(np.arctan2(rel[1], -rel[0])) + rng.normal(0, 2)
            pitch = k * np.degrees(np.arctan2(rel[2], np.hypot(rel[0], rel[1]))) + rng.normal(0, 2)
            roll = rng.normal(0, 2)
            for f in fracs:
                t_obs = f * dur
                t = np.linspace(0, t_obs, n_points)
                pts = min_jerk_path(start, end, t, dur) + rng.normal(0, noise_m, (n_points, 3))
                rows.append({
                    "session": f"{part}-s1", "participant": part, "trial": trial, "fraction": f,
                    "n_points": n_points, "traj": pts.ravel().tolist(), "t_obs_s": t_obs,
                    "gaze_roll": roll, "gaze_pitch": pitch, "gaze_yaw": yaw,
                    "gaze_mean_roll": roll, "gaze_mean_pitch": pitch, "gaze_mean_yaw": yaw,
                    "label_x": target[0], "label_y": target[1], "label_z": target[2],
                    "robot_moved": False, "onset_ns": trial * 10**10,
                    "end_ns": trial * 10**10 + int(dur * 1e9),
                    # difficulty: every 4th trial has a 0.3 s gap bridged, every 6th is lost
                    # at its end (0.2 s), the rest are never lost (one frame apart at 30 fps)
                    "gap_s": 0.0, "samples": max(round(t_obs * 30), 1), "staleness_s": 0.0,
                    "end_source": "minimum_jerk" if trial % 6 == 0 else "hand",
                    "longest_gap_s": 0.2 if trial % 6 == 0 else 0.3 if trial % 4 == 0 else 1 / 30,
                    "marker_share": 0.8 if trial % 4 == 0 or trial % 6 == 0 else 1.0,
                    "lost_at_end": trial % 6 == 0, "face_lost": False,
                })
    return pl.DataFrame(rows, schema_overrides={"traj": pl.List(pl.Float64)})


def make_motion(n_participants: int = 2, poses: int = 5, reps: int = 5, steps: int = 40,
                seed: int = 0) -> pl.DataFrame:
    """Return a hand_motion table (divide360-normalized): smooth close-open cycles per pose."""
    rng = np.random.default_rng(seed)
    amp = rng.uniform(10, 80, (poses, 24)) * (rng.random((poses, 24)) < 0.6)
    rows = []
    for p in range(n_participants):
        part = f"p{p + 1:02d}"
        base = rng.normal(0, 3, 24)
        for pose in range(1, poses + 1):
            for rep in range(1, reps + 1):
                n = steps + int(rng.integers(-5, 6))
                phase = (1 - np.cos(2 * np.pi * np.arange(n) / (n - 1))) / 2
                deg = base + np.outer(phase, amp[pose - 1]) + rng.normal(0, 0.5, (n, 24))
                for step in range(n):
                    rows.append({"session": f"{part}-s1", "participant": part, "pose": pose,
                                 "repetition": rep, "step": step,
                                 "time_ns": step * 100_000_000,
                                 **{j: float(deg[step, i] / 360.0)
                                    for i, j in enumerate(SHADOW_JOINTS)}})
    return pl.DataFrame(rows)


def write_datasets(root: Path, reach: pl.DataFrame, motion: pl.DataFrame) -> Path:
    """Write reach.parquet, hand_motion.parquet, the divide360 norm file and splits.json."""
    d = root / "datasets"
    d.mkdir(parents=True, exist_ok=True)
    reach.write_parquet(d / "reach.parquet")
    motion.write_parquet(d / "hand_motion.parquet")
    norm = {"method": "divide360", "mean": dict.fromkeys(SHADOW_JOINTS, 0.0),
            "std": dict.fromkeys(SHADOW_JOINTS, 360.0)}
    (d / "hand_motion.norm.json").write_text(json.dumps(norm))
    poses = tuple(sorted(motion["pose"].unique().to_list()))
    splits = build_splits(reach, motion, SplitParams(motion_poses=poses))
    (d / "splits.json").write_text(json.dumps(splits))
    return d
