"""Trial cutting: pair /trial events into windows, find reach onset and stop from hand speed.

Hand speed is the derivative of a cubic smoothing spline through the hand positions (metres,
base_link), evaluated on a uniform grid (seconds); a movement starts where the speed rises above
the onset threshold and stops where it falls below the stop threshold (m/s), both crossings
interpolated linearly between grid points. Movements separated by less than a merge gap are one
movement (a corrective sub-movement belongs to its reach).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import polars as pl

from stages.core.timeseries import MIN_SPLINE_POINTS, NS_PER_S, crossing_time, fit_spline

MIN_CORRECTION_S = 0.15  # s: the shortest corrective sub-movement the refinement fits
MAX_CORRECTION_S = 1.0  # s: and the longest

TRIAL_SCHEMA: dict[str, pl.DataType] = {
    "trial": pl.Int64(),
    "start_ns": pl.Int64(),
    "end_ns": pl.Int64(),
    "pose": pl.Int64(),
    "repetition": pl.Int64(),
}


@dataclass(frozen=True)
class SpeedCut:
    """Thresholds of the speed-based cut (m/s, seconds)."""

    onset_speed: float  # m/s: a movement starts when the hand speed rises above this
    stop_speed: float  # m/s: and stops when it falls below this
    min_peak_speed: float  # m/s: a movement must reach this speed to count
    min_duration_s: float  # s: shorter movements are noise
    merge_gap_s: float  # s: movements closer than this are one movement
    lam: float  # s^3: smoothing of the spline through the positions (see stages.core.timeseries)
    grid_s: float  # s: spacing of the grid the speed is evaluated on
    max_gap_s: float  # s: detection gaps longer than this split the track


@dataclass(frozen=True)
class Movement:
    """One movement: onset and stop (int64 ns) and its peak speed (m/s)."""

    onset_ns: int
    end_ns: int
    peak_speed: float


def participant_of(session: str, separator: str, overrides: dict[str, str]) -> str:
    """Return the participant of `session`: its override, else the part before `separator`."""
    if session in overrides:
        return overrides[session]
    head = session.split(separator, 1)[0] if separator else session
    return head or session


def pair_events(events: pl.DataFrame) -> tuple[pl.DataFrame, dict[str, int]]:
    """Pair start/end events per trial number into windows; count the events that do not pair.

    A trial is kept when it has exactly one start followed by one end; pose and repetition come
    from its start event (null where absent). Returns (trials, {reason: count}).
    """
    problems = {"unpaired_events": 0, "duplicate_trial_events": 0, "end_before_start": 0}
    if events.height == 0:
        return pl.DataFrame(schema=TRIAL_SCHEMA), problems
    ev = events.sort(["time_ns", "trial"])
    rows = []
    for (trial,), grp in ev.group_by(["trial"], maintain_order=True):
        starts = grp.filter(pl.col("event") == "start")
        ends = grp.filter(pl.col("event") == "end")
        if starts.height > 1 or ends.height > 1:
            problems["duplicate_trial_events"] += grp.height
            continue
        if starts.height != 1 or ends.height != 1:
            problems["unpaired_events"] += grp.height
            continue
        t0, t1 = int(starts["time_ns"][0]), int(ends["time_ns"][0])
        if t1 <= t0:
            problems["end_before_start"] += 1
            continue
        rows.append(
            {
                "trial": int(trial),
                "start_ns": t0,
                "end_ns": t1,
                "pose": starts["pose"][0] if "pose" in starts.columns else None,
                "repetition": starts["repetition"][0] if "repetition" in starts.columns else None,
            }
        )
    out = pl.DataFrame(rows, schema=TRIAL_SCHEMA) if rows else pl.DataFrame(schema=TRIAL_SCHEMA)
    return out.sort("start_ns"), problems


def hand_speed(t_ns: np.ndarray, xyz: np.ndarray, cut: SpeedCut) -> tuple[np.ndarray, np.ndarray]:
    """Return (grid times ns, hand speed m/s) from positions `xyz` (n, 3) metres at sorted `t_ns`.

    The track is split at detection gaps longer than `cut.max_gap_s`; each piece with enough
    samples gets its own smoothing spline, whose derivative is evaluated on a uniform grid.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(xyz, dtype=np.float64).reshape(len(t), 3)
    if len(t) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    breaks = np.flatnonzero(np.diff(t) > cut.max_gap_s * NS_PER_S) + 1
    grid_parts, speed_parts = [], []
    step_ns = round(cut.grid_s * NS_PER_S)
    for idx in np.split(np.arange(len(t)), breaks):
        if len(idx) < MIN_SPLINE_POINTS:
            continue
        tt = t[idx]
        spline = fit_spline((tt - tt[0]) / NS_PER_S, p[idx], cut.lam)
        grid = np.arange(tt[0], tt[-1] + 1, step_ns, dtype=np.int64)
        vel = spline((grid - tt[0]) / NS_PER_S, 1)
        grid_parts.append(grid)
        speed_parts.append(np.linalg.norm(vel, axis=1))
        # A NaN sample between pieces keeps movements from bridging a gap.
        grid_parts.append(np.array([grid[-1] + 1], np.int64))
        speed_parts.append(np.array([np.nan]))
    if not grid_parts:
        return np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(grid_parts), np.concatenate(speed_parts)


def find_movements(grid_ns: np.ndarray, speed: np.ndarray, cut: SpeedCut) -> list[Movement]:
    """Find movements in a speed series (m/s at sorted int64 ns times); NaN counts as still."""
    g = np.asarray(grid_ns, dtype=np.int64)
    s = np.nan_to_num(np.asarray(speed, dtype=np.float64), nan=-1.0)
    moving = s > cut.onset_speed
    found: list[Movement] = []
    i, n = 0, len(s)
    while i < n:
        if not moving[i]:
            i += 1
            continue
        start = i
        j = i
        peak_at = i
        # Run while above the stop threshold: the movement ends when speed falls below it.
        while j + 1 < n and s[j + 1] >= cut.stop_speed:
            j += 1
            if s[j] > s[peak_at]:
                peak_at = j
        onset = (
            crossing_time(g[start - 1], s[start - 1], g[start], s[start], cut.onset_speed)
            if start > 0 and s[start - 1] >= 0
            else float(g[start])
        )
        end = (
            crossing_time(g[j], s[j], g[j + 1], s[j + 1], cut.stop_speed)
            if j + 1 < n and s[j + 1] >= 0
            else float(g[j])
        )
        found.append(Movement(round(onset), round(end), float(s[peak_at])))
        i = j + 1
    return _merge(found, cut)


def _merge(moves: list[Movement], cut: SpeedCut) -> list[Movement]:
    strong = [m for m in moves if m.peak_speed >= cut.min_peak_speed]
    merged: list[Movement] = []
    for m in strong:
        if merged and m.onset_ns - merged[-1].end_ns < cut.merge_gap_s * NS_PER_S:
            last = merged[-1]
            merged[-1] = Movement(last.onset_ns, m.end_ns, max(last.peak_speed, m.peak_speed))
        else:
            merged.append(m)
    return [m for m in merged if m.end_ns - m.onset_ns >= cut.min_duration_s * NS_PER_S]


def movements_in(moves: list[Movement], start_ns: int, end_ns: int) -> list[Movement]:
    """Return the movements whose onset lies in [start_ns, end_ns]."""
    return [m for m in moves if start_ns <= m.onset_ns <= end_ns]


def session_matches(session: str, pattern: str) -> bool:
    """Return whether `session` matches the regular expression `pattern` (empty: everything)."""
    return not pattern or re.search(pattern, session) is not None


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Return the minimum-jerk position profile 10τ³ - 15τ⁴ + 6τ⁵ at normalised time τ (clipped)."""
    x = np.clip(tau, 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


@dataclass(frozen=True)
class Refine:
    """How a movement is refit as a sum of minimum-jerk sub-movements."""

    pad_s: float  # s: the fit sees the movement padded by this on each side
    max_submovements: int  # 1: one minimum-jerk reach; 2: also a corrective sub-movement
    gain: float  # a second sub-movement is kept when its F statistic (5 parameters) exceeds this
    min_amplitude_m: float  # and moves the hand at least this far (m)


def _basis(ts: np.ndarray, x: np.ndarray) -> np.ndarray:
    cols = [np.ones_like(ts)]
    cols += [minimum_jerk((ts - x[2 * k]) / x[2 * k + 1]) for k in range(len(x) // 2)]
    return np.stack(cols, axis=1)


def _fit_submovements(
    ts: np.ndarray, y: np.ndarray, x0: np.ndarray, span: float
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Least-squares fit of start + K sub-movements; return (times, coefficients, RSS)."""
    from scipy.optimize import least_squares

    def residual(x: np.ndarray) -> np.ndarray:
        b = _basis(ts, x)
        coef, *_ = np.linalg.lstsq(b, y, rcond=None)
        return (y - b @ coef).ravel()

    k = len(x0) // 2
    lo = np.tile([0.0, 0.05], k)
    hi = np.tile([span, span], k)
    lo[3::2] = MIN_CORRECTION_S  # a corrective sub-movement is neither a spike ...
    hi[3::2] = max(min(MAX_CORRECTION_S, span), MIN_CORRECTION_S + 1e-6)  # ... nor long
    try:
        fit = least_squares(
            residual, np.clip(x0, lo + 1e-9, hi - 1e-9), bounds=(lo, hi), xtol=1e-5, ftol=1e-6
        )
    except ValueError:
        return None
    if not fit.success:
        return None
    coef, *_ = np.linalg.lstsq(_basis(ts, fit.x), y, rcond=None)
    return fit.x, coef, float(np.sum(fit.fun**2))


def refine_minimum_jerk(
    t_ns: np.ndarray, xyz: np.ndarray, move: Movement, lo_ns: int, hi_ns: int, r: Refine
) -> Movement:
    """Refit a movement's onset and stop from minimum-jerk sub-movements (Flash & Hogan).

    The samples in [lo_ns, hi_ns] are fitted by p(t) = a + sum_k d_k mj((t - t0_k) / T_k), the
    start a and displacements d_k (metres) solved linearly for each set of (t0_k, T_k): first
    with one sub-movement, then with a corrective second one (MIN_CORRECTION_S to
    MAX_CORRECTION_S long, ending inside the window), kept when the residual drop is significant
    (F statistic of its 5 parameters above `r.gain`) and both sub-movements move at least
    `r.min_amplitude_m`. Onset is the first
    sub-movement's start, stop the last one's end. Threshold crossings start late and stop
    early by the time a reach takes to speed up; this fit does not. Returns `move` unchanged
    when the window has too few samples or the fit fails.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    sel = (t >= lo_ns) & (t <= hi_ns)
    if sel.sum() < 8:
        return move
    ts = (t[sel] - lo_ns) / NS_PER_S
    y = np.asarray(xyz, dtype=np.float64)[sel]
    span = (hi_ns - lo_ns) / NS_PER_S
    dur0 = max((move.end_ns - move.onset_ns) / NS_PER_S, 0.2)
    t00 = (move.onset_ns - lo_ns) / NS_PER_S
    one = _fit_submovements(ts, y, np.array([max(t00 - 0.1 * dur0, 0.0), 1.2 * dur0]), span)
    if one is None:
        return move
    best = one
    if r.max_submovements >= 2:
        (a0, a1), _, rss1 = one
        for at in (0.5, 0.75, 0.95):
            two = _fit_submovements(ts, y, np.array([a0, a1 * 0.9, a0 + at * a1, 0.35]), span)
            if two is None or two[2] >= best[2]:
                continue
            # F statistic of the 5 parameters the second sub-movement adds (3 per sample).
            dof = 3 * len(ts) - 11
            if dof <= 0 or (rss1 - two[2]) / 5 < r.gain * two[2] / dof:
                continue
            if min(np.linalg.norm(two[1][1]), np.linalg.norm(two[1][2])) < r.min_amplitude_m:
                continue
            if two[0][2] + two[0][3] > span:  # a correction must end where it is seen
                continue
            best = two
    x = best[0]
    starts = x[0::2]
    ends = x[0::2] + x[1::2]
    onset = lo_ns + round(float(starts.min()) * NS_PER_S)
    return Movement(onset, lo_ns + round(float(ends.max()) * NS_PER_S), move.peak_speed)


def refine_all(
    t_ns: np.ndarray,
    xyz: np.ndarray,
    moves: list[Movement],
    r: Refine,
    only: list[bool] | None = None,
) -> list[Movement]:
    """Refine movements by minimum-jerk sub-movements over their span padded by `r.pad_s`.

    A window never reaches past the midpoint between a movement and its neighbours; with
    `only`, the movements whose flag is false are returned as they are.
    """
    pad = round(r.pad_s * NS_PER_S)
    out = []
    for i, m in enumerate(moves):
        if only is not None and not only[i]:
            out.append(m)
            continue
        lo, hi = m.onset_ns - pad, m.end_ns + pad
        if i > 0:
            lo = max(lo, (moves[i - 1].end_ns + m.onset_ns) // 2)
        if i + 1 < len(moves):
            hi = min(hi, (moves[i + 1].onset_ns + m.end_ns) // 2)
        out.append(refine_minimum_jerk(t_ns, xyz, m, lo, hi, r))
    return out
