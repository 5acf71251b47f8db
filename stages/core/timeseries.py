"""Time-series helpers: as-of joins with a tolerance, window means, smoothing-spline resampling.

Times are int64 nanoseconds in tables and float seconds inside the fits. The smoothing spline is
scipy's `make_smoothing_spline`, which minimises

    sum_i |y_i - f(t_i)|^2 + lam * integral |f''(t)|^2 dt

with t in seconds and y in the caller's unit (metres for trajectories), so `lam` is in s^3: the
larger it is, the straighter the curve; `lam=None` picks it by generalised cross-validation.
"""

from __future__ import annotations

import numpy as np
import polars as pl
from scipy.interpolate import BSpline, make_smoothing_spline

from stages.core.errors import ReachcastError

NS_PER_S = 1_000_000_000
MIN_SPLINE_POINTS = 5  # make_smoothing_spline needs at least five samples


class TimeSeriesError(ReachcastError):
    """A time series cannot be joined, fitted or resampled as asked."""


def _sorted_unique(df: pl.DataFrame, on: str, what: str) -> pl.DataFrame:
    if on not in df.columns:
        raise TimeSeriesError(f"{what}: no '{on}' column (columns: {', '.join(df.columns)})")
    return df.sort(on).unique(subset=[on], keep="first", maintain_order=True)


def asof_join(
    left: pl.DataFrame,
    right: pl.DataFrame,
    *,
    tolerance_ns: int,
    on: str = "time_ns",
    strategy: str = "nearest",
    suffix: str = "_right",
) -> pl.DataFrame:
    """Attach to each left row the right row nearest in time (or backward/forward) within tolerance.

    Left rows with no right row within `tolerance_ns` keep nulls in the right columns; both
    tables are sorted by `on` (int64 ns) first and duplicate right stamps keep their first row.
    The matched right time is returned as `<on>` + `suffix`.
    """
    if tolerance_ns < 0:
        raise TimeSeriesError(f"as-of tolerance must be >= 0 ns, got {tolerance_ns}")
    if strategy not in ("nearest", "backward", "forward"):
        raise TimeSeriesError(f"unknown as-of strategy '{strategy}'")
    lhs = left.with_row_index("_row").sort(on) if on in left.columns else None
    if lhs is None:
        raise TimeSeriesError(f"left table: no '{on}' column")
    rhs = _sorted_unique(right, on, "right table").with_columns(pl.col(on).alias(on + suffix))
    out = lhs.join_asof(
        rhs,
        on=on,
        strategy=strategy,  # type: ignore[arg-type]
        tolerance=int(tolerance_ns),
        suffix=suffix,
        check_sortedness=False,
    )
    return out.sort("_row").drop("_row")


def window_mean(
    times_ns: np.ndarray,
    values: np.ndarray,
    starts_ns: np.ndarray,
    ends_ns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the mean of `values` (n, d) over each closed window [start, end] and its sample count.

    `times_ns` must be sorted; windows with no sample give NaN means and count 0.
    """
    t = np.asarray(times_ns, dtype=np.int64)
    v = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
    lo = np.searchsorted(t, np.asarray(starts_ns, dtype=np.int64), side="left")
    hi = np.searchsorted(t, np.asarray(ends_ns, dtype=np.int64), side="right")
    csum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
    count = np.maximum(hi - lo, 0)
    sums = csum[np.maximum(hi, lo)] - csum[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(count[:, None] > 0, sums / np.maximum(count, 1)[:, None], np.nan)
    return means, count


class Spline:
    """A smoothing spline in seconds, fitted at t - t0 so the fit ignores where time started."""

    def __init__(self, spline: BSpline, t0: float) -> None:
        self.spline = spline
        self.t0 = t0

    def __call__(self, t_s: np.ndarray | float, nu: int = 0) -> np.ndarray:
        return np.asarray(self.spline(np.asarray(t_s, dtype=np.float64) - self.t0, nu))


def fit_spline(t_s: np.ndarray, y: np.ndarray, lam: float | None) -> Spline:
    """Fit a cubic smoothing spline to `y` (n,) or (n, d) at sorted times `t_s` (seconds)."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or len(t) < MIN_SPLINE_POINTS:
        raise TimeSeriesError(
            f"a smoothing spline needs at least {MIN_SPLINE_POINTS} samples, got {len(t)}"
        )
    if np.any(np.diff(t) <= 0):
        raise TimeSeriesError("spline sample times must be strictly increasing")
    if lam is not None and lam < 0:
        raise TimeSeriesError(f"smoothing lam must be >= 0, got {lam}")
    # Centre time so the fit does not depend on where the recording started.
    return Spline(make_smoothing_spline(t - t[0], np.asarray(y, dtype=np.float64), lam=lam), t[0])


def resample_spline(
    t_s: np.ndarray, y: np.ndarray, t_new_s: np.ndarray, lam: float | None
) -> np.ndarray:
    """Return the smoothing spline through (`t_s`, `y`) evaluated at `t_new_s` (seconds)."""
    return fit_spline(t_s, y, lam)(t_new_s)


def uniform_grid(start_s: float, stop_s: float, n: int) -> np.ndarray:
    """Return `n` equally spaced times from `start_s` to `stop_s` inclusive."""
    if n < 2:
        raise TimeSeriesError(f"a resampling grid needs at least 2 points, got {n}")
    return np.linspace(start_s, stop_s, n)


def crossing_time(t0: float, v0: float, t1: float, v1: float, level: float) -> float:
    """Return the time at which the line from (t0, v0) to (t1, v1) crosses `level`."""
    if v1 == v0:
        return t0
    frac = (level - v0) / (v1 - v0)
    return t0 + float(np.clip(frac, 0.0, 1.0)) * (t1 - t0)
