"""Build the reach dataset: one row per reaching trial and observed fraction (schemas/reach.yaml).

Per session: cut reaches (inside /trial windows, or over the whole recording from hand speed),
then per reach the gaze features (head pose at onset, mean over a window before it), the label
(tool0 while the robot is at the target) and the observed part of the hand trajectory resampled
to N points with a smoothing spline, at each observed fraction. A fraction sees the samples up
to its time, marker gaps up to `max_gap_s` bridged by the spline; each row says how much was
bridged. A (trial, fraction) row that cannot be built is dropped and counted by reason and
fraction; a trial is dropped only when no row can be built, so kept + dropped = trials in.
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

ROW_DROP_REASONS = (
    "hand_unseen_at_onset",  # no hand sample within max_gap_s after onset
    "hand_unseen_at_end",  # the observed part's last sample is more than max_gap_s before its end
    "gap_too_long",  # a marker gap inside the observed part is longer than max_gap_s
    "too_few_hand_samples",  # the observed part has fewer than 5 samples
)
DROP_REASONS = (
    "no_hand_detections",  # no valid hand sample inside the trial window
    "no_reach_detected",  # hand samples, but no movement toward the robot in the window
    "no_reach_end",  # marker lost at the end, and neither fit, end event nor tool0 tells the end
    *ROW_DROP_REASONS,  # a trial none of whose rows can be built, by its most common reason
    "gaze_missing",  # no valid head pose within tolerance of onset
    "gaze_window_sparse",  # too few valid head poses in the window before onset
    "no_label",  # no tool0 sample within tolerance of the reach end
)
END_SOURCES = (
    "hand",  # the marker is seen at the reach's end: the cut's end (fit or threshold crossing)
    "minimum_jerk",  # lost at the end: the minimum-jerk fit's end, seen through the gap
    "trial_end",  # lost, no fit: the trial's end event
    "label_arrival",  # lost, no fit, no events: when tool0 came to rest after the last sample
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
    max_gap_s: float = positive(0.8)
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
    """A cut reach: trial number, onset/end (int64 ns) and what told the end (END_SOURCES)."""

    trial: int
    onset_ns: int
    end_ns: int
    end_source: str = "hand"


class Window(NamedTuple):
    """One observed part: N points (N, 3) m, its duration and how much of it was bridged (s)."""

    pts: np.ndarray
    t_obs_s: float
    gap_s: float  # total length of the sample gaps longer than hand_edge_tolerance_s
    samples: int  # real hand samples in [onset, onset + t_obs_s]
    staleness_s: float  # from the last real sample to the end of the part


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
        for i in (i for i, f in enumerate(toward) if f):
            r = _reach_end(len(reaches) + 1, moves[i], raw[i], t, s.ee, None, p)
            if r is None:
                dropped["no_reach_end"] += 1
            else:
                reaches.append(r)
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
        i = inside[0]
        r = _reach_end(int(row["trial"]), moves[i], raw[i], t, s.ee, int(end), p)
        if r is None:
            dropped["no_reach_end"] += 1
            continue
        reaches.append(r)
    info = {"cut": "events", "movements": len(moves), "event_problems": problems}
    return reaches, dropped, info


def _seen_at(t: np.ndarray, at_ns: int, tol_ns: int) -> bool:
    """Return whether a sample of sorted `t` (ns) lies within `tol_ns` of `at_ns`."""
    i = int(np.searchsorted(t, at_ns - tol_ns))
    return i < len(t) and int(t[i]) <= at_ns + tol_ns


def _label_arrival(ee: pl.DataFrame, after_ns: int, p: ReachDatasetParams) -> int | None:
    """Return when tool0 first rests (robot_still_m for min_duration_s) after `after_ns`."""
    hold = round(p.min_duration_s * NS_PER_S)
    e = ee.filter((pl.col("time_ns") >= after_ns) & (pl.col("time_ns") <= after_ns + 3 * NS_PER_S))
    et, exyz = e["time_ns"].to_numpy(), _xyz(e)
    for i in range(len(et)):
        j = int(np.searchsorted(et, et[i] + hold, side="right"))
        if et[j - 1] - et[i] < hold * 0.9:
            return None  # the table ends before a whole rest
        if np.linalg.norm(exyz[i:j] - exyz[i], axis=1).max() <= p.robot_still_m:
            return int(et[i])
    return None


def _reach_end(trial: int, m: Movement, raw: Movement, t: np.ndarray, ee: pl.DataFrame,
               event_end_ns: int | None, p: ReachDatasetParams) -> Reach | None:
    """Return the reach of movement `m` (refined from `raw`) with its end and the end's source.

    The marker seen within hand_edge_tolerance_s of the end: the cut's end. Lost there: the
    minimum-jerk fit's end when there was a fit, else the trial's end event, else the time
    tool0 came to rest after the last sample; None when none of them knows.
    """
    edge = round(p.hand_edge_tolerance_s * NS_PER_S)
    if _seen_at(t, m.end_ns, edge):
        return Reach(trial, m.onset_ns, m.end_ns, "hand")
    if p.refine == "minimum_jerk" and m != raw:
        return Reach(trial, m.onset_ns, m.end_ns, "minimum_jerk")
    if event_end_ns is not None and event_end_ns > m.onset_ns:
        return Reach(trial, m.onset_ns, event_end_ns, "trial_end")
    last = t[(t >= m.onset_ns) & (t <= m.end_ns)]
    at = _label_arrival(ee, int(last[-1]) if len(last) else m.onset_ns, p)
    return None if at is None or at <= m.onset_ns else Reach(trial, m.onset_ns, at, "label_arrival")


def _gaps(t: np.ndarray, onset_ns: int, stop_ns: int) -> np.ndarray:
    """Return the sample gaps (ns) over [onset, stop] of sorted `t`, the edges included.

    The first gap starts at the last sample at or before onset (or at onset), the last ends at
    stop: the final entry is the time since the last sample (the staleness).
    """
    before = t[t <= onset_ns]
    inside = t[(t > onset_ns) & (t <= stop_ns)]
    start = before[-1:] if len(before) else np.array([onset_ns], np.int64)
    return np.diff(np.concatenate([start, inside, np.array([stop_ns], np.int64)]))


def trajectory(
    hand: pl.DataFrame, r: Reach, fraction: float, p: ReachDatasetParams
) -> Window | str:
    """Return the observed part of a reach at `fraction`, or why it cannot be built.

    The spline is fitted to the samples from `context_s` before onset to the end of the
    observed part (never later: no future leaks into a fraction) and evaluated at N times
    equally spaced from onset to onset + fraction * duration. Gaps up to `max_gap_s` inside the
    part are bridged by the spline; past the first and last samples it is extrapolated by at
    most `hand_edge_tolerance_s` and held there (what a model next to the robot has seen).
    """
    t_obs_ns = round(fraction * (r.end_ns - r.onset_ns))
    stop = r.onset_ns + t_obs_ns
    lo = r.onset_ns - round(p.context_s * NS_PER_S)
    w = hand.filter((pl.col("time_ns") >= lo) & (pl.col("time_ns") <= stop))
    t = w["time_ns"].to_numpy()
    max_gap = round(p.max_gap_s * NS_PER_S)
    if w.height == 0 or t[0] > r.onset_ns + max_gap:
        return "hand_unseen_at_onset"
    gaps = _gaps(t, r.onset_ns, stop)
    if gaps[-1] > max_gap:
        return "hand_unseen_at_end"
    if gaps[:-1].size and gaps[:-1].max() > max_gap:
        return "gap_too_long"
    if w.height < MIN_SPLINE_POINTS:
        return "too_few_hand_samples"
    ts = (t - r.onset_ns) / NS_PER_S
    grid = np.linspace(0.0, t_obs_ns / NS_PER_S, p.n_points)
    edge = p.hand_edge_tolerance_s
    pts = fit_spline(ts, _xyz(w), p.spline_lam)(np.clip(grid, ts[0] - edge, ts[-1] + edge))
    bridged = gaps[gaps > round(edge * NS_PER_S)].sum() / NS_PER_S
    samples = int(np.count_nonzero(t >= r.onset_ns))
    return Window(pts, t_obs_ns / NS_PER_S, float(bridged), samples, float(gaps[-1] / NS_PER_S))


class Difficulty(NamedTuple):
    """How hard a trial's recording is, from the recording alone (the reach's [onset, end])."""

    longest_gap_s: float  # s: longest time without a valid marker sample, the edges included
    marker_share: float  # share of camera-b frames (hand-track rows) with a valid marker
    lost_at_end: bool  # no valid marker sample within hand_edge_tolerance_s of the end
    face_lost: bool  # a head-pose frame without a face, from the gaze window to the end


def difficulty(raw_hand: pl.DataFrame, hand: pl.DataFrame, raw_head: pl.DataFrame, r: Reach,
               p: ReachDatasetParams) -> Difficulty:
    """Return a trial's difficulty from its hand track (raw and valid) and head pose."""
    t = hand["time_ns"].to_numpy()
    gaps = _gaps(t, r.onset_ns, r.end_ns)
    frames = raw_hand.filter(pl.col("time_ns").is_between(r.onset_ns, r.end_ns)).height
    seen = int(np.count_nonzero((t >= r.onset_ns) & (t <= r.end_ns)))
    lo = r.onset_ns - round(p.gaze_window_s * NS_PER_S)
    head = raw_head.filter(pl.col("time_ns").is_between(lo, r.end_ns)) if raw_head.width else None
    face_lost = head is None or head.height == 0 or not bool(head["face_found"].all())
    return Difficulty(
        longest_gap_s=float(gaps.max() / NS_PER_S),
        marker_share=seen / frames if frames else 0.0,
        lost_at_end=not _seen_at(t, r.end_ns, round(p.hand_edge_tolerance_s * NS_PER_S)),
        face_lost=face_lost,
    )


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
    row_drops: dict[str, Counter[str]] = {_fkey(f): Counter() for f in p.fractions}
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
        why = [tr for tr in trajs if isinstance(tr, str)]
        for f, tr in zip(p.fractions, trajs, strict=True):
            if isinstance(tr, str):
                row_drops[_fkey(f)][tr] += 1
        if len(why) == len(trajs):
            dropped[Counter(why).most_common(1)[0][0]] += 1
            continue
        hard = difficulty(s.hand, hand, s.head, r, p)
        for f, tr in zip(p.fractions, trajs, strict=True):
            if isinstance(tr, str):
                continue
            rows.append(
                {
                    "session": s.session,
                    "participant": participant,
                    "trial": r.trial,
                    "fraction": float(f),
                    "n_points": p.n_points,
                    "traj": tr.pts.reshape(-1).tolist(),
                    "t_obs_s": tr.t_obs_s,
                    "gap_s": tr.gap_s,
                    "samples": tr.samples,
                    "staleness_s": tr.staleness_s,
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
                    "end_source": r.end_source,
                    "longest_gap_s": hard.longest_gap_s,
                    "marker_share": hard.marker_share,
                    "lost_at_end": hard.lost_at_end,
                    "face_lost": hard.face_lost,
                }
            )
    kept = len({row["trial"] for row in rows})
    books = {
        **info,
        "participant": participant,
        "trials_in": trials_in,
        "kept": kept,
        "dropped": {k: dropped.get(k, 0) for k in DROP_REASONS},
        # rows per fraction: kept, and dropped by reason (of the trials whose reach and label
        # are known; a trial dropped before that has no row at any fraction)
        "fractions": {
            k: {"kept": sum(1 for row in rows if _fkey(row["fraction"]) == k),
                "dropped": {r: c.get(r, 0) for r in ROW_DROP_REASONS}}
            for k, c in row_drops.items()
        },
        "end_source": {k: len({row["trial"] for row in rows if row["end_source"] == k})
                       for k in END_SOURCES},
    }
    return rows, books


def _fkey(f: float) -> str:
    return str(float(f))  # the metrics' key of a fraction: "0.1", "1.0"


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
    parts: dict[str, dict[str, int]] = {}
    for b in per.values():
        e = parts.setdefault(b["participant"], {"trials_in": 0, "kept": 0})
        e["trials_in"] += b["trials_in"]
        e["kept"] += b["kept"]
    fracs = {
        k: {"kept": sum(b["fractions"][k]["kept"] for b in per.values()),
            "dropped": {r: sum(b["fractions"][k]["dropped"][r] for b in per.values())
                        for r in ROW_DROP_REASONS}}
        for k in (_fkey(f) for f in p.fractions)
    }
    metrics = {
        "sessions": per,
        "trials_in": sum(b["trials_in"] for b in per.values()),
        "kept": sum(b["kept"] for b in per.values()),
        "dropped": dropped,
        "participants": dict(sorted(parts.items())),
        "fractions": fracs,
        "end_source": {k: sum(b["end_source"][k] for b in per.values()) for k in END_SOURCES},
        "robot_moved": int(df.unique(["session", "trial"])["robot_moved"].sum()),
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
