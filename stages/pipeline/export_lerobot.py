"""Export the reach and hand_motion datasets as LeRobot v3.0 folders, videos included.

Writes OUT/reach/ (one episode per reaching trial the reach dataset keeps, the face and hand
cameras as video) and OUT/hand_motion/ (one episode per pose repetition; video only where every
session has the cameras) with pyarrow and PyAV alone (stages.export), plus metrics: episodes,
frames, camera frames repeated or dropped by the 1/fps grid, episodes dropped by reason, and what
damaged recordings lost. The same inputs and params give the same bytes.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.core.errors import ParamsError, ReachcastError
from stages.core.outputs import replace_folder
from stages.core.parallel import parallel_map, resolve_workers
from stages.core.params import (
    at_least,
    choice,
    load_section,
    load_yaml,
    param,
    pattern,
    positive,
)
from stages.core.recordings import DatasetParams, find_recordings, session_name
from stages.core.schema import read_json, write_json
from stages.core.trials import session_matches
from stages.export import episodes as eps
from stages.export.cameras import CameraJob, CameraResult, encode_key
from stages.export.layout import INFO_PATH, VideoPlace, video_feature, write_dataset
from stages.export.video import CANONICAL, PIX_FMT, VideoSettings
from stages.io.base import describe_record
from stages.io.roles import Roles

OUTPUT_IS_FOLDER = True  # --out is a folder (stages.cli checks it as one)
CAMERAS = {"face_image": "observation.images.face", "hand_image": "observation.images.hand"}
DATASETS = ("reach", "hand_motion")


@dataclass(frozen=True)
class ExportParams:
    """params.yaml `export`: see the comments there."""

    fps: int = at_least(1, default=30)
    codec: str = choice("av1", "h264")
    crf: int = param(30, ge=0, le=63)
    preset: int = param(12, ge=0, le=13)
    gop: int = at_least(1, default=2)
    downscale: int = param(1, ge=1, le=8)
    session_regex: str = pattern("")
    tolerance_s: float = positive(0.025)
    max_frame_gap_s: float = positive(0.2)
    workers: int = at_least(0, default=0)

    def video(self) -> VideoSettings:
        """Return the encoder settings."""
        return VideoSettings(self.codec, self.crf, self.gop, self.preset)


def _check(p: ExportParams) -> None:
    if p.codec == "h264" and p.preset > 8:
        raise ParamsError(f"export.preset: h264 presets are 0 (ultrafast) to 8 (veryslow), "
                          f"got {p.preset}")


def _read(path: Path, what: str) -> pl.DataFrame:
    try:
        return pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as err:
        raise ReachcastError(f"{path}: cannot read {what} ({err})") from err


def _matching(df: pl.DataFrame, regex: str) -> pl.DataFrame:
    """Keep the rows of the sessions export.session_regex selects."""
    keep = [s for s in sorted(set(df["session"].to_list())) if session_matches(s, regex)]
    return df.filter(pl.col("session").is_in(keep))


def _images(interim: Path, session: str) -> dict[str, np.ndarray]:
    """Return {video key: sorted unique frame times} of the session's cameras (image index)."""
    out = {}
    for role, key in CAMERAS.items():
        path = interim / session / f"{role}.parquet"
        if path.exists():
            out[key] = np.unique(_read(path, "image index")["time_ns"].to_numpy())
    return out


def _common(images: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
    """Keep the video keys every session has (a feature is in every frame or none)."""
    keys = set.intersection(*(set(v) for v in images.values())) if images else set()
    return {s: {k: v[k] for k in sorted(keys)} for s, v in images.items()}


def _salvage(interim: Path, session: str) -> str | None:
    path = interim / session / "manifest.json"
    if not path.exists():
        return None
    manifest = read_json(path)
    return describe_record(manifest.get("salvage") or {}) if isinstance(manifest, dict) else None


def load_reach(args: argparse.Namespace, p: ExportParams
               ) -> tuple[pl.DataFrame, dict[str, eps.ReachSession]]:
    """Read the reach dataset and each of its sessions' tables."""
    reach = _read(args.datasets / "reach.parquet", "reach dataset")
    reach = _matching(reach, p.session_regex)
    f = args.features
    sessions = {}
    images = {}
    for s in sorted(set(reach["session"].to_list())):
        tp = args.interim / s / "trials.parquet"
        images[s] = _images(args.interim, s)
        sessions[s] = eps.ReachSession(
            _read(tp, "trial events") if tp.exists() else None,
            _read(f / "hand_track" / f"{s}.parquet", "hand track"),
            _read(f / "head_pose" / f"{s}.parquet", "head pose"),
            _read(f / "ee" / f"{s}.parquet", "end-effector table"), {})
    common = _common(images)
    return reach, {s: v._replace(images=common[s]) for s, v in sessions.items()}


def _recordings(raw_dir: str) -> dict[str, Path]:
    return {session_name(r): r for r in find_recordings(raw_dir)}


def robot_type(params: str | Path) -> str | None:
    """Return the arm's name for info.json: ee_labels.robot (ur5, or a URDF file's stem)."""
    robot = (load_yaml(params).get("ee_labels") or {}).get("robot")
    return Path(robot).stem if isinstance(robot, str) and robot else None


def export_one(name: str, root: Path, planned: list[eps.Planned], features: dict[str, Any],
               fps: int, p: ExportParams, roles: Roles, raw_dir: str,
               robot: str | None) -> dict[str, Any]:
    """Write one dataset folder (videos first, then the tables); return its metrics."""
    keys = sorted(planned[0].frames) if planned else []
    recs = _recordings(raw_dir) if keys else {}
    jobs = []
    for key in keys:
        role = next(r for r, k in CAMERAS.items() if k == key)
        by_session: dict[str, list[np.ndarray]] = {}
        for e in planned:
            by_session.setdefault(e.session, []).append(e.frames[key])
        missing = sorted(set(by_session) - set(recs))
        if missing:
            raise ReachcastError(f"{raw_dir}: no recording for session {missing[0]} (its "
                                 f"{role} frames are needed for {key})")
        jobs.append(CameraJob(key, root, getattr(roles, role), roles.time_source, fps,
                              p.video(), p.downscale,
                              [(recs[s], v) for s, v in sorted(by_session.items())]))
    results: list[CameraResult] = list(parallel_map(
        encode_key, jobs, workers=min(len(jobs), resolve_workers(p.workers or None)) or 1))
    cams = {r.key: video_feature(r.height, r.width, fps, CANONICAL[p.codec], PIX_FMT)
            for r in results}
    feats = {**cams, **features}
    videos: dict[str, list[VideoPlace]] = {r.key: r.places for r in results}
    totals = write_dataset(root, fps=fps, features=feats, episodes=[e.episode for e in planned],
                           videos=videos, image_stats={r.key: r.stats for r in results},
                           robot_type=robot)
    cameras = {}
    for r in results:
        books = [e.books[r.key] for e in planned]
        cameras[r.key] = {"repeated": sum(b.repeated for b in books),
                          "dropped": sum(b.dropped for b in books),
                          "undecodable": r.undecodable, "height": r.height, "width": r.width,
                          "max_gap_s": max((b.max_gap_ns for b in books), default=0) / 1e9}
    salvaged = {Path(rec).stem: d for r in results for rec, s in sorted(r.salvage.items())
                if (d := describe_record(s))}
    return {**totals, "fps": fps, "video_keys": keys, "cameras": cameras,
            "salvaged_while_encoding": salvaged,
            # a float: the encoder's bytes differ across CPU families (make compare: a tolerance)
            "size_mb": round(sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
                             / 2**20, 3)}


def _ours(folder: Path) -> bool:
    info = folder / INFO_PATH
    try:
        return read_json(info).get("codebase_version") == "v3.0"
    except (ReachcastError, AttributeError):
        return False


def run(args: argparse.Namespace) -> int:
    """Write OUT/reach and OUT/hand_motion and the export metrics."""
    p = load_section(ExportParams, "export", args.params)
    _check(p)
    roles = load_section(Roles, "roles", args.params)
    raw_dir = load_section(DatasetParams, "dataset", args.params).raw_dir
    reach, sessions = load_reach(args, p)
    planned_r, dropped_r = eps.reach_episodes(reach, sessions, fps=p.fps,
                                              tolerance_s=p.tolerance_s,
                                              max_frame_gap_s=p.max_frame_gap_s)
    names = {s: eps.joint_names(v.ee) for s, v in sessions.items()}
    joints = next(iter(names.values()), [])
    if other := next((s for s, n in names.items() if n != joints), None):
        raise ReachcastError(f"{args.features / 'ee' / other}.parquet: joints {names[other]}, "
                             f"while other sessions have {joints}: one reach dataset, one arm")
    motion = _read(args.datasets / "hand_motion.parquet", "hand-motion dataset")
    motion = _matching(motion, p.session_regex)
    norm = read_json(args.datasets / "hand_motion.norm.json")
    m_images = _common({s: _images(args.interim, s) for s in sorted(set(motion["session"]))})
    planned_m, dropped_m = eps.motion_episodes(motion, norm if isinstance(norm, dict) else {},
                                               m_images, max_frame_gap_s=p.max_frame_gap_s)
    fps_m = eps.motion_fps(motion)
    metrics: dict[str, Any] = {}
    robots = {"reach": robot_type(args.params), "hand_motion": "shadow_hand"}
    plan = {
        "reach": (planned_r, dropped_r, eps.reach_features(joints, {}), p.fps,
                  reach.select("session", "trial").unique().height),
        "hand_motion": (planned_m, dropped_m, eps.motion_features({}), fps_m,
                        motion.select("session", "pose", "repetition").unique().height),
    }
    for name, (planned, dropped, features, fps, n_in) in plan.items():
        out: dict[str, Any] = {}

        def fill(tmp: Path, planned: list[eps.Planned] = planned, features: dict[str, Any] =
                 features, fps: int = fps, name: str = name, out: dict[str, Any] = out) -> None:
            out.update(export_one(name, tmp, planned, features, fps, p, roles, raw_dir,
                                  robots[name]))

        replace_folder(args.output / name, fill, ours=_ours)
        books = {k: dropped.get(k, 0) for k in eps.DROP_REASONS}
        sessions_in = sorted({e.session for e in planned})
        metrics[name] = {"episodes_in": n_in, **out, "dropped": books,
                         "salvaged": {s: d for s in sessions_in
                                      if (d := _salvage(args.interim, s))}}
    write_json(metrics, args.metrics)
    for name, m in metrics.items():
        cams = ", ".join(f"{k.rsplit('.', 1)[-1]} {c['repeated']} repeated/{c['dropped']} dropped"
                         for k, c in m["cameras"].items()) or "no video"
        print(f"export_lerobot: {name}: {m['episodes']} of {m['episodes_in']} episodes, "
              f"{m['frames']} frames at {m['fps']} fps, {cams} -> {args.output / name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """DVC entry: `python -m stages.pipeline.export_lerobot lerobot --out DIR ...`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.export_lerobot", argv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
