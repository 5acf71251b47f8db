"""Build the reach dataset: one row per reaching trial and observed fraction (schemas/reach.yaml).

Per session: cut reaches (inside /trial windows, or over the whole recording from hand speed),
then per reach the gaze features (head pose at onset, mean over a window before it), the label
(tool0 while the robot is at the target) and the observed part of the hand trajectory resampled
to N points with a smoothing spline, at each observed fraction. Trials that cannot be built are
dropped and counted by reason, so kept + dropped = trials in.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stages.core.errors import ParamsError, ReachcastError
from stages.core.parallel import parallel_map, resolve_workers
from stages.core.params import at_least, choice, load_section, param, pattern, positive
from stages.core.progress import Progress
from stages.core.schema import empty, write_json, write_table
from stages.core.timeseries import MIN_SPLINE_POINTS, NS_PER_S, asof_join, fit_spline, window_mean
from stages.core.trials import (
    Movement,
    Refine,
    SpeedCut,
    find_movements,
    hand_speed,
    pair_events,
    participant_of,
    refine_all,
    session_matches,
)

DROP_REASONS = (
    "no_hand_detections",  # no valid hand sample inside the trial window
    "no_reach_detected",  # hand samples, but no movement toward the robot in the window
    "hand_unseen_at_onset",  # no hand sample within hand_edge_tolerance_s of onset
    "hand_unseen_at_end",  # an observed part's last sample is farther from its end than that
    "too_few_hand_samples",  # an observed part has fewer than 5 samples
    "gaze_missing",  # no valid head pose within tolerance of onset
    "gaze_window_sparse",  # too few valid head poses in the window before onset
    "no_label",  # no tool0 sample within tolerance of the reach end
)


@dataclass(frozen=True)
class ReachDatasetParams:
    """params.yaml `reach_dataset`: see the comments there for units."""

    n_points: int = at_least(1, default=20)
    hand_max_reproj_px: float | None = positive(None)
    fractions: tuple[float, ...] = param((0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
                                         gt=0, le=1)
    session_regex: str = pattern("")
    participant_separator: str = "-"
    participants: dict[str, str] = field(default_factory=dict)
    onset_speed_mps: float = positive(0.1)
    stop_speed_mps: float = positive(0.1)
    min_peak_speed_mps: float = positive(0.25)
    min_duration_s: float = at_least(0, default=0.3)
    merge_gap_s: float = at_least(0, default=0.15)
    speed_lam: float = at_least(0, default=1e-4)
    speed_grid_s: float = positive(0.005)
    max_gap_s: float = positive(0.5)
    refine: str = choice("minimum_jerk", "none")
    refine_pad_s: float = at_least(0, default=0.5)
    max_submovements: int = param(2, ge=1, le=2)
    submovement_gain: float = at_least(0, default=30.0)
    min_submovement_m: float = at_least(0, default=0.02)
    spline_lam: float = at_least(0, default=1e-5)
    context_s: float = at_least(0, default=0.1)
    hand_edge_tolerance_s: float = at_least(0, default=0.07)
    gaze_tolerance_s: float = at_least(0, default=0.05)
    gaze_drop_jumps: bool = True
    gaze_window_s: float = at_least(0, default=0.5)
    min_gaze_samples: int = at_least(1, default=3)
    label_tolerance_s: float = at_least(0, default=0.02)
    robot_still_m: float = at_least(0, default=0.005)
    workers: int = at_least(0, default=0)  # sessions built side by side; 0: every core

    def refinement(self) -> Refine:
        """Return the minimum-jerk refinement settings."""
        return Refine(
            pad_s=self.refine_pad_s,
            max_submovements=self.max_submovements,
            gain=self.submovement_gain,
            min_amplitude_m=self.min_submovement_m,
        )

    def speed_cut(self) -> SpeedCut:
        """Return the speed-cut thresholds."""
        return SpeedCut(
            onset_speed=self.onset_speed_mps,
            stop_speed=self.stop_speed_mps,
            min_peak_speed=self.min_peak_speed_mps,
            min_duration_s=self.min_duration_s,
            merge_gap_s=self.merge_gap_s,
            lam=self.speed_lam,
            grid_s=self.speed_grid_s,
            max_gap_s=self.max_gap_s,
        )


class SessionTables(NamedTuple):
    """The inputs of one session: trial events, hand track, head pose, tool0 (ns times)."""

    session: str
    trials: pl.DataFrame | None  # schemas/trials.yaml; None or empty: cut from hand speed
    hand: pl.DataFrame  # schemas/hand_track.yaml
    head: pl.DataFrame  # schemas/head_pose.yaml
    ee: pl.DataFrame  # schemas/ee.yaml


class Reach(NamedTuple):
    """A cut reach: trial number and onset/end (int64 ns)."""

    trial: int
    onset_ns: int
    end_ns: int


def valid_hand(hand: pl.DataFrame, max_reproj_px: float | None = None) -> pl.DataFrame:
    """Return the detected, non-rejected hand samples sorted by time, one per stamp.

    With `max_reproj_px`, detections whose reprojection error exceeds it (pixels) are left out.
    """
    ok = pl.col("detected") & ~pl.col("rejected")
    if max_reproj_px is not None:
        ok = ok & (pl.col("reproj_err_px") <= max_reproj_px)
    cols = ["time_ns", "x", "y", "z"]
    h = hand.filter(ok & pl.all_horizontal(pl.col(c).is_not_null() for c in cols))
    return h.select(cols).sort("time_ns").unique("time_ns", keep="first", maintain_order=True)


def valid_head(head: pl.DataFrame, drop_jumps: bool) -> pl.DataFrame:
    """Return the head-pose rows with a face found (and no jump flag), sorted, one per stamp."""
    cols = ["time_ns", "roll", "pitch", "yaw"]
    ok = pl.col("face_found") & ~pl.col("jump") if drop_jumps else pl.col("face_found")
    h = head.filter(ok & pl.all_horizontal(pl.col(c).is_not_null() for c in cols))
    return h.select(cols).sort("time_ns").unique("time_ns", keep="first", maintain_order=True)


def _xyz(df: pl.DataFrame) -> np.ndarray:
    return df.select("x", "y", "z").to_numpy().astype(np.float64)


def _toward_robot(move: Movement, hand: pl.DataFrame, ee: pl.DataFrame, tol_ns: int) -> bool:
    """Return whether a movement ends nearer tool0 than it started, tool0 taken at its onset.

    tool0 at onset, not at the end: the robot leaves for its next target while the hand
    returns, so at the end of a return tool0 may be anywhere.
    """
    probe = pl.DataFrame({"time_ns": [move.onset_ns, move.end_ns]}, schema={"time_ns": pl.Int64})
    h = asof_join(probe, hand, tolerance_ns=10**12)
    e = asof_join(probe.head(1), ee.select("time_ns", "x", "y", "z"), tolerance_ns=tol_ns)
    if h["x"].null_count() or e["x"].null_count():
        return True  # cannot tell: keep it, the label check decides
    p = _xyz(h)
    tool = _xyz(e)[0]
    return bool(np.linalg.norm(p[1] - tool) < np.linalg.norm(p[0] - tool))


def cut_reaches(
    s: SessionTables, hand: pl.DataFrame, p: ReachDatasetParams
) -> tuple[list[Reach], Counter[str], dict[str, Any]]:
    """Cut the reaches of one session; return them, the dropped trials by reason, and cut info."""
    cut = p.speed_cut()
    t = hand["time_ns"].to_numpy()
    xyz = _xyz(hand)
    grid, speed = hand_speed(t, xyz, cut)
    raw = find_movements(grid, speed, cut)
    tol = round(p.label_tolerance_s * NS_PER_S)
    toward = [_toward_robot(m, hand, s.ee, tol) for m in raw]  # returns are not reaches
    if p.refine == "minimum_jerk":
        moves = refine_all(t, xyz, raw, p.refinement(), only=toward)
    else:
        moves = raw
    windows, problems = pair_events(s.trials if s.trials is not None else pl.DataFrame())
    dropped: Counter[str] = Counter()
    reaches: list[Reach] = []
    if windows.height == 0:
        info = {"cut": "speed", "movements": len(moves), "event_problems": problems}
        forward = [m for m, f in zip(moves, toward, strict=True) if f]
        reaches = [Reach(k + 1, m.onset_ns, m.end_ns) for k, m in enumerate(forward)]
        return reaches, dropped, info
    for row in windows.iter_rows(named=True):
        start, end = row["start_ns"], row["end_ns"]
        if not np.any((t >= start) & (t <= end)):
            dropped["no_hand_detections"] += 1
            continue
        inside = [i for i, m in enumerate(raw) if start <= m.onset_ns <= end and toward[i]]
        if not inside:
            dropped["no_reach_detected"] += 1
            continue
        m = moves[inside[0]]
        reaches.append(Reach(int(row["trial"]), m.onset_ns, m.end_ns))
    info = {"cut": "events", "movements": len(moves), "event_problems": problems}
    return reaches, dropped, info


def trajectory(
    hand: pl.DataFrame, r: Reach, fraction: float, p: ReachDatasetParams
) -> tuple[np.ndarray, float] | str:
    """Return the observed trajectory (N, 3) metres and its duration (s), or why there is none.

    The spline is fitted to the samples from `context_s` before onset to the end of the
    observed part (never later: no future leaks into a fraction) and evaluated at N times
    equally spaced from onset to onset + fraction * duration. It is never extrapolated by more
    than `hand_edge_tolerance_s`: a part whose first or last sample is farther from its ends
    has no trajectory.
    """
    t_obs_ns = round(fraction * (r.end_ns - r.onset_ns))
    stop = r.onset_ns + t_obs_ns
    lo = r.onset_ns - round(p.context_s * NS_PER_S)
    w = hand.filter((pl.col("time_ns") >= lo) & (pl.col("time_ns") <= stop))
    edge = round(p.hand_edge_tolerance_s * NS_PER_S)
    if w.height == 0 or w["time_ns"][0] > r.onset_ns + edge:
        return "hand_unseen_at_onset"
    if w["time_ns"][-1] < stop - edge:
        return "hand_unseen_at_end"
    if w.height < MIN_SPLINE_POINTS:
        return "too_few_hand_samples"
    ts = (w["time_ns"].to_numpy() - r.onset_ns) / NS_PER_S
    grid = np.linspace(0.0, t_obs_ns / NS_PER_S, p.n_points)
    pts = fit_spline(ts, _xyz(w), p.spline_lam)(grid)
    return pts, t_obs_ns / NS_PER_S


def build_session(s: SessionTables,
                  p: ReachDatasetParams) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Build the rows of one session and its books (trials in, kept, dropped by reason)."""
    hand = valid_hand(s.hand, p.hand_max_reproj_px)
    head = valid_head(s.head, p.gaze_drop_jumps)
    ee = s.ee.select("time_ns", "x", "y", "z").sort("time_ns")
    reaches, dropped, info = cut_reaches(s, hand, p)
    trials_in = len(reaches) + sum(dropped.values())
    participant = participant_of(s.session, p.participant_separator, p.participants)
    rows: list[dict[str, Any]] = []
    gtol = round(p.gaze_tolerance_s * NS_PER_S)
    ltol = round(p.label_tolerance_s * NS_PER_S)
    ht, hv = head["time_ns"].to_numpy(), head.select("roll", "pitch", "yaw").to_numpy()
    et, exyz = ee["time_ns"].to_numpy(), _xyz(ee)
    for r in reaches:
        probe = pl.DataFrame({"time_ns": [r.onset_ns]}, schema={"time_ns": pl.Int64})
        g = asof_join(probe, head, tolerance_ns=gtol)
        if g["roll"].null_count():
            dropped["gaze_missing"] += 1
            continue
        lo = r.onset_ns - round(p.gaze_window_s * NS_PER_S)
        gmean, count = window_mean(ht, hv, np.array([lo]), np.array([r.onset_ns]))
        if count[0] < p.min_gaze_samples:
            dropped["gaze_window_sparse"] += 1
            continue
        end_probe = pl.DataFrame({"time_ns": [r.end_ns]}, schema={"time_ns": pl.Int64})
        lab = asof_join(end_probe, ee, tolerance_ns=ltol)
        if lab["x"].null_count():
            dropped["no_label"] += 1
            continue
        label = _xyz(lab)[0]
        during = exyz[(et >= r.onset_ns) & (et <= r.end_ns)]
        moved = bool(len(during) and np.linalg.norm(during - label, axis=1).max() > p.robot_still_m)
        trajs = [trajectory(hand, r, f, p) for f in p.fractions]
        why = next((tr for tr in trajs if isinstance(tr, str)), None)
        if why is not None:
            dropped[why] += 1
            continue
        for f, tr in zip(p.fractions, trajs, strict=True):
            assert not isinstance(tr, str)
            pts, t_obs = tr
            rows.append(
                {
                    "session": s.session,
                    "participant": participant,
                    "trial": r.trial,
                    "fraction": float(f),
                    "n_points": p.n_points,
                    "traj": pts.reshape(-1).tolist(),
                    "t_obs_s": t_obs,
                    "gaze_roll": float(g["roll"][0]),
                    "gaze_pitch": float(g["pitch"][0]),
                    "gaze_yaw": float(g["yaw"][0]),
                    "gaze_mean_roll": float(gmean[0, 0]),
                    "gaze_mean_pitch": float(gmean[0, 1]),
                    "gaze_mean_yaw": float(gmean[0, 2]),
                    "label_x": float(label[0]),
                    "label_y": float(label[1]),
                    "label_z": float(label[2]),
                    "robot_moved": moved,
                    "onset_ns": r.onset_ns,
                    "end_ns": r.end_ns,
                }
            )
    kept = len({row["trial"] for row in rows})
    books = {
        **info,
        "participant": participant,
        "trials_in": trials_in,
        "kept": kept,
        "dropped": {k: dropped.get(k, 0) for k in DROP_REASONS},
    }
    return rows, books


def _build_one(job: tuple[SessionTables, ReachDatasetParams]
               ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    return build_session(*job)


def build_reach(
    sessions: list[SessionTables], p: ReachDatasetParams
) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Build the reach table of all sessions and the metrics of trials kept and dropped."""
    _check(p)
    all_rows: list[dict[str, Any]] = []
    per: dict[str, Any] = {}
    ordered = sorted(sessions, key=lambda x: x.session)
    # sessions side by side (the minimum-jerk refits are 2/3 of the work); same rows, same order
    workers = min(resolve_workers(p.workers), max(len(ordered), 1))
    built = parallel_map(_build_one, [(s, p) for s in ordered], workers=workers)
    with Progress("reach_dataset", total=len(ordered), unit="session") as bar:
        for s, (rows, books) in zip(ordered, built, strict=True):
            all_rows.extend(rows)
            per[s.session] = books
            bar.update(1)
    schema = empty("reach").schema
    df = pl.DataFrame(all_rows, schema=schema) if all_rows else empty("reach")
    df = df.sort(["session", "trial", "fraction"])
    dropped = {k: sum(b["dropped"][k] for b in per.values()) for k in DROP_REASONS}
    metrics = {
        "sessions": per,
        "trials_in": sum(b["trials_in"] for b in per.values()),
        "kept": sum(b["kept"] for b in per.values()),
        "dropped": dropped,
        "robot_moved": int(df.filter(pl.col("fraction") == 1.0)["robot_moved"].sum()),
        "rows": df.height,
    }
    return df, metrics


def _check(p: ReachDatasetParams) -> None:
    if p.n_points < 2:
        raise ParamsError(f"reach_dataset.n_points must be >= 2, got {p.n_points}")
    if not p.fractions or any(not 0.0 < f <= 1.0 for f in p.fractions):
        raise ParamsError(f"reach_dataset.fractions must lie in (0, 1], got {list(p.fractions)}")
    if p.refine not in ("minimum_jerk", "none"):
        raise ParamsError(f"reach_dataset.refine must be minimum_jerk or none, got '{p.refine}'")


def _read(path: Path, what: str) -> pl.DataFrame:
    try:
        return pl.read_parquet(path)
    except FileNotFoundError as err:
        raise ReachcastError(f"{path}: {what} is missing") from err
    except (OSError, pl.exceptions.PolarsError) as err:
        raise ReachcastError(f"{path}: cannot read {what} ({err})") from err


def read_trials(path: Path) -> pl.DataFrame | None:
    """Read a session's trial events; None when the recording has none (file absent)."""
    return _read(path, "trial events") if path.exists() else None


def is_pose_session(trials: pl.DataFrame | None) -> bool:
    """Return whether trial events carry glove pose ids (a poses session, not reaching)."""
    return (
        trials is not None
        and "pose" in trials.columns
        and trials["pose"].null_count() < trials.height
    )


def load_sessions(
    args: argparse.Namespace, p: ReachDatasetParams
) -> tuple[list[SessionTables], list[str]]:
    """Read every reaching session that has a hand track; return them and the skipped ones."""
    sessions, skipped = [], []
    for hp in sorted(Path(args.hand_track).glob("*.parquet")):
        name = hp.stem
        if not session_matches(name, p.session_regex):
            skipped.append(name)
            continue
        trials = read_trials(Path(args.interim) / name / "trials.parquet")
        if is_pose_session(trials):
            skipped.append(name)
            continue
        sessions.append(
            SessionTables(
                session=name,
                trials=trials,
                hand=_read(hp, "hand track"),
                head=_read(Path(args.head_pose) / f"{name}.parquet", "head pose"),
                ee=_read(Path(args.ee) / f"{name}.parquet", "tool0 positions"),
            )
        )
    return sessions, skipped


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the reach_dataset arguments (input folders and outputs)."""
    parser.add_argument("--interim", type=Path, default=Path("data/interim"))
    parser.add_argument("--hand-track", type=Path, default=Path("data/features/hand_track"))
    parser.add_argument("--head-pose", type=Path, default=Path("data/features/head_pose"))
    parser.add_argument("--ee", type=Path, default=Path("data/features/ee"))
    parser.add_argument("-o", "--output", type=Path, default=Path("data/datasets/reach.parquet"))
    parser.add_argument("--metrics", type=Path, default=Path("reports/metrics/reach_dataset.json"))


def run(args: argparse.Namespace) -> int:
    """Build data/datasets/reach.parquet and its metrics from every reaching session."""
    p = load_section(ReachDatasetParams, "reach_dataset", args.params)
    sessions, skipped = load_sessions(args, p)
    df, metrics = build_reach(sessions, p)
    metrics["skipped_sessions"] = skipped
    write_table(df, "reach", args.output)
    write_json(metrics, args.metrics)
    d = {k: v for k, v in metrics["dropped"].items() if v}
    print(
        f"reach_dataset: {len(sessions)} sessions, {metrics['trials_in']} trials, "
        f"{metrics['kept']} kept, dropped {d or 'none'}, {df.height} rows"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """DVC entry: `python -m stages.pipeline.reach_dataset --params params.yaml ...`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.reach_dataset", argv)


if __name__ == "__main__":
    raise SystemExit(main())
