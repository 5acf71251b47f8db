"""core.timeseries: as-of tolerance, window means, spline resampling."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stages.core.timeseries import (
    TimeSeriesError,
    asof_join,
    crossing_time,
    fit_spline,
    resample_spline,
    uniform_grid,
    window_mean,
)


def test_asof_nearest_within_tolerance_only():
    left = pl.DataFrame({"time_ns": [100, 0, 250, 1000]})
    right = pl.DataFrame({"time_ns": [10, 10, 240, 600], "v": [1.0, 9.0, 2.0, 3.0]})
    out = asof_join(left, right, tolerance_ns=20)
    assert out["time_ns"].to_list() == [100, 0, 250, 1000]  # left order kept
    assert out["v"].to_list() == [None, 1.0, 2.0, None]  # duplicate stamp: first row wins
    assert out["time_ns_right"].to_list() == [None, 10, 240, None]
    back = asof_join(left, right, tolerance_ns=400, strategy="backward")
    assert back["v"].to_list() == [1.0, None, 2.0, 3.0]


def test_asof_rejects_bad_arguments():
    df = pl.DataFrame({"time_ns": [1]})
    with pytest.raises(TimeSeriesError):
        asof_join(df, df, tolerance_ns=-1)
    with pytest.raises(TimeSeriesError, match="no 'time_ns'"):
        asof_join(df, pl.DataFrame({"t": [1]}), tolerance_ns=1)


def test_window_mean_counts_and_means():
    t = np.array([0, 10, 20, 30, 40])
    v = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0], [4.0, 1.0], [5.0, 1.0]])
    means, count = window_mean(t, v, np.array([0, 15, 41]), np.array([20, 40, 50]))
    assert count.tolist() == [3, 3, 0]
    np.testing.assert_allclose(means[:2], [[2.0, 1 / 3], [4.0, 1.0]])
    assert np.isnan(means[2]).all()


def test_spline_resamples_a_smooth_curve_and_smooths_noise():
    t = np.linspace(0.0, 1.0, 31)
    y = np.stack([np.sin(2 * t), t**2, np.ones_like(t)], axis=1)
    grid = uniform_grid(0.0, 1.0, 20)
    exact = resample_spline(t, y, grid, lam=0.0)
    want = np.stack([np.sin(2 * grid), grid**2, np.ones_like(grid)], axis=1)
    assert np.abs(exact - want).max() < 1e-4
    noisy = y + np.random.default_rng(0).normal(0.0, 0.003, y.shape)
    err_smooth = np.abs(resample_spline(t, noisy, grid, lam=1e-5) - want).std()
    err_interp = np.abs(resample_spline(t, noisy, grid, lam=0.0) - want).std()
    assert err_smooth < err_interp


def test_spline_is_shift_invariant_and_needs_five_points():
    t = np.linspace(0.0, 1.0, 12)
    y = t**3
    a = fit_spline(t, y, 1e-5)(0.5)
    b = fit_spline(t + 1.7e9, y, 1e-5)(0.5 + 1.7e9)
    assert a == pytest.approx(b, abs=1e-6)  # 1.7e9 s in float64 rounds t by ~1e-7 s
    with pytest.raises(TimeSeriesError, match="at least 5"):
        fit_spline(t[:4], y[:4], None)
    with pytest.raises(TimeSeriesError, match="increasing"):
        fit_spline(t[::-1], y, None)


def test_crossing_time_interpolates():
    assert crossing_time(0.0, 0.0, 1.0, 2.0, 0.5) == pytest.approx(0.25)
    assert crossing_time(0.0, 1.0, 1.0, 1.0, 0.5) == 0.0
