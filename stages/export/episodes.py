"""Build the reach and hand_motion episodes (per-frame arrays) from reachcast's tables.

reach: one episode per trial the reach dataset keeps, over its /trial window (or, for a trial
cut from hand speed, onset to end), on an exact 1/fps grid. Each grid time takes the nearest
sample within `tolerance_s`: joint states (observation.state, tool0 in observation.ee_position),
the marker (observation.hand_position, NaN where unseen, and observation.hand_seen) and the head
pose (observation.head_pose, NaN without a face). No `action`: the robot did not act on the
person. The trial's end-point label (tool0 at the reach end) goes in the episode's metadata.

hand_motion: one episode per pose repetition of the motion dataset, at its own (glove) rate:
observation.state the 24 Shadow joint angles in degrees, action the next step's angles (the last
step holds its own).

Each camera key takes, per grid time, the nearest frame of ingest's image index; an episode whose
nearest frame lies more than `max_frame_gap_s` from some grid time is dropped (camera_gap).
"""

from __future__ import annotations

from collections import Counter
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stages.core.errors import ReachcastError
from stages.core.trials import pair_events
from stages.export.grid import NS_PER_S, FrameBooks, frame_books, grid_ns, nearest
from stages.export.layout import Episode, vector
from stages.kinematics.rokoko import SHADOW_JOINTS

REACH_TASK = "reach to the robot's end-effector"
DROP_REASONS = ("camera_gap",)  # a camera has no frame near some grid time
NOT_JOINTS = ("time_ns", "x", "y", "z")  # the ee table's other columns


class Planned(NamedTuple):
    """One episode ready to write: its frames, and per camera key the frame time of each slot."""

    session: str
    episode: Episode
    frames: dict[str, np.ndarray]  # video key -> (n,) chosen frame times, ns
    books: dict[str, FrameBooks]  # video key -> repeats and drops


class ReachSession(NamedTuple):
    """One reaching session's tables (ns times) and its cameras' frame times."""

    trials: pl.DataFrame | None  # schemas/trials.yaml events
    hand: pl.DataFrame  # schemas/hand_track.yaml
    head: pl.DataFrame  # schemas/head_pose.yaml
    ee: pl.DataFrame  # schemas/ee.yaml
    images: dict[str, np.ndarray]  # video key -> sorted frame times (image index)


def joint_names(ee: pl.DataFrame) -> list[str]:
    """Return the arm's joint names: the ee table's joint columns (the URDF's names)."""
    return [c for c in ee.columns if c not in NOT_JOINTS]


def sample(times: np.ndarray, values: np.ndarray, grid: np.ndarray, tol_ns: float) -> np.ndarray:
    """Return values (m, d) of the nearest of sorted `times` per grid time; NaN beyond tol_ns."""
    idx, dist = nearest(times, grid)
    out = np.full((grid.size, values.shape[1]), np.nan)
    ok = dist <= tol_ns
    out[ok] = values[idx[ok]]
    return out


def _table(df: pl.DataFrame, cols: list[str]) -> tuple[np.ndarray, np.ndarray]:
    df = df.sort("time_ns")
    return df["time_ns"].to_numpy(), df.select(cols).to_numpy().astype(np.float64)


def _cameras(images: dict[str, np.ndarray], grid: np.ndarray, max_gap_ns: float
             ) -> tuple[dict[str, np.ndarray], dict[str, FrameBooks]] | None:
    """Return each key's chosen frame times and books, or None when a camera has a gap."""
    chosen, books = {}, {}
    for key, times in sorted(images.items()):
        idx, dist = nearest(times, grid)
        if idx.size and (idx[0] < 0 or dist.max() > max_gap_ns):
            return None
        chosen[key] = times[idx]
        books[key] = frame_books(times, grid, idx, dist)
    return chosen, books


def reach_features(joints: list[str], cameras: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Return the reach dataset's features (video keys first, as LeRobot lists cameras)."""
    return {
        **cameras,
        "observation.state": vector("float32", joints),
        "observation.ee_position": vector("float32", ["x", "y", "z"]),
        "observation.hand_position": vector("float32", ["x", "y", "z"]),
        "observation.hand_seen": {"dtype": "bool", "shape": [1], "names": None},
        "observation.head_pose": vector("float32", ["roll", "pitch", "yaw"]),
    }


def reach_episodes(reach: pl.DataFrame, sessions: dict[str, ReachSession], *, fps: int,
                   tolerance_s: float, max_frame_gap_s: float
                   ) -> tuple[list[Planned], Counter[str]]:
    """Return the reach episodes in (session, trial) order and the trials dropped by reason."""
    tol, gap = tolerance_s * NS_PER_S, max_frame_gap_s * NS_PER_S
    trials = (reach.sort("fraction").group_by(["session", "trial"], maintain_order=True)
              .last().sort(["session", "trial"]))
    out: list[Planned] = []
    dropped: Counter[str] = Counter()
    for name in sorted(set(trials["session"].to_list())):
        s = sessions[name]
        windows = {}
        if s.trials is not None and s.trials.height:
            w, _ = pair_events(s.trials)
            windows = {int(r["trial"]): (int(r["start_ns"]), int(r["end_ns"]))
                       for r in w.iter_rows(named=True)}
        joints = joint_names(s.ee)
        ee_t, ee_v = _table(s.ee, [*joints, "x", "y", "z"])
        hand = s.hand.filter(pl.col("x").is_not_null() & pl.col("detected") & ~pl.col("rejected"))
        hand_t, hand_v = _table(hand, ["x", "y", "z"])
        head = s.head.filter(pl.col("face_found") & pl.col("roll").is_not_null())
        head_t, head_v = _table(head, ["roll", "pitch", "yaw"])
        for r in trials.filter(pl.col("session") == name).iter_rows(named=True):
            start, end = windows.get(int(r["trial"]), (int(r["onset_ns"]), int(r["end_ns"])))
            grid = grid_ns(start, end, fps)
            cams = _cameras(s.images, grid, gap)
            if cams is None:
                dropped["camera_gap"] += 1
                continue
            ee = sample(ee_t, ee_v, grid, tol)
            hand_xyz = sample(hand_t, hand_v, grid, tol)
            cols = {
                "observation.state": ee[:, : len(joints)].astype(np.float32),
                "observation.ee_position": ee[:, len(joints):].astype(np.float32),
                "observation.hand_position": hand_xyz.astype(np.float32),
                "observation.hand_seen": np.isfinite(hand_xyz[:, 0]),
                "observation.head_pose": sample(head_t, head_v, grid, tol).astype(np.float32),
            }
            meta = {
                "reachcast/session": name, "reachcast/participant": r["participant"],
                "reachcast/trial": int(r["trial"]), "reachcast/start_ns": int(grid[0]),
                "reachcast/onset_s": (int(r["onset_ns"]) - int(grid[0])) / NS_PER_S,
                "reachcast/end_s": (int(r["end_ns"]) - int(grid[0])) / NS_PER_S,
                "reachcast/end_point": [float(r["label_x"]), float(r["label_y"]),
                                        float(r["label_z"])],
                "reachcast/robot_moved": bool(r["robot_moved"]),
            }
            out.append(Planned(name, Episode(REACH_TASK, cols, meta), *cams))
    return out, dropped


def _pieces(motion: pl.DataFrame) -> list[str]:
    """Return the columns that name one gap-free piece of a repetition (motion_dataset numbers
    the pieces of a repetition that spans a glove gap in `segment`)."""
    return ["session", "pose", "repetition", *(["segment"] if "segment" in motion.columns else [])]


def motion_fps(motion: pl.DataFrame) -> int:
    """Return the motion dataset's frame rate: its step, which must divide a second exactly."""
    d = (motion.sort([*_pieces(motion), "step"])
         .select(pl.col("time_ns").diff().over(_pieces(motion)))
         .drop_nulls()["time_ns"].unique().to_list())
    if not d:
        return 10
    if len(d) != 1 or NS_PER_S % int(d[0]):
        shown = ", ".join(str(v) for v in sorted(d)[:5])
        raise ReachcastError(f"export: hand_motion steps are not one whole fraction of a second "
                             f"(steps seen: {shown} ns)")
    return NS_PER_S // int(d[0])


def motion_features(cameras: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Return the hand_motion dataset's features."""
    return {**cameras, "observation.state": vector("float32", list(SHADOW_JOINTS)),
            "action": vector("float32", list(SHADOW_JOINTS))}


def motion_episodes(motion: pl.DataFrame, norm: dict[str, Any],
                    images: dict[str, dict[str, np.ndarray]], *, max_frame_gap_s: float
                    ) -> tuple[list[Planned], Counter[str]]:
    """Return the hand_motion episodes in (session, pose, repetition) order, and the drops.

    A repetition that spans a glove gap becomes one episode per gap-free piece: LeRobot's frames
    lie on one exact 1/fps grid from each episode's start, so a gap cannot sit inside one.
    """
    try:
        mean = np.array([float(norm["mean"][j]) for j in SHADOW_JOINTS])
        std = np.array([float(norm["std"][j]) for j in SHADOW_JOINTS])
    except (KeyError, TypeError, ValueError) as err:
        raise ReachcastError(f"export: hand_motion.norm.json lacks a joint's mean or std ({err})"
                             ) from err
    out: list[Planned] = []
    dropped: Counter[str] = Counter()
    keys = _pieces(motion)
    for key, g in motion.sort([*keys, "step"]).group_by(keys, maintain_order=True):
        name, pose, rep = key[:3]
        grid = g["time_ns"].to_numpy()
        cams = _cameras(images.get(str(name), {}), grid, max_frame_gap_s * NS_PER_S)
        if cams is None:
            dropped["camera_gap"] += 1
            continue
        deg = (g.select(list(SHADOW_JOINTS)).to_numpy() * std + mean).astype(np.float32)
        action = np.concatenate([deg[1:], deg[-1:]])
        meta = {"reachcast/session": name, "reachcast/participant": g["participant"][0],
                "reachcast/pose": int(pose), "reachcast/repetition": int(rep),
                "reachcast/segment": int(key[3]) if len(key) > 3 else 0,
                "reachcast/start_ns": int(grid[0])}
        task = f"hold glove pose {int(pose)}"
        out.append(Planned(str(name), Episode(task, {"observation.state": deg, "action": action},
                                              meta), *cams))
    return out, dropped
