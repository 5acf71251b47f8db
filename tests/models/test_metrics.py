"""Metrics on hand-made numbers: thesis eq. 4.1/4.2, bootstrap interval, MAE in degrees."""

from __future__ import annotations

import numpy as np

from stages.models.metrics import (
    bootstrap_ci,
    distances_cm,
    fingertip_error_mm,
    mae_deg,
    max_error_cm,
    mean_error_cm,
    reach_summary,
)


def test_thesis_max_and_mean_error() -> None:
    label = np.zeros((3, 3))
    pred = np.array([[0.03, 0.04, 0.0], [0.0, 0.0, 0.1], [0.01, 0.0, 0.0]])  # 5, 10, 1 cm
    np.testing.assert_allclose(distances_cm(pred, label), [5.0, 10.0, 1.0])
    assert max_error_cm(pred, label) == 10.0
    np.testing.assert_allclose(mean_error_cm(pred, label), 16.0 / 3)


def test_bootstrap_interval_contains_the_mean_and_is_seeded() -> None:
    v = np.random.default_rng(0).exponential(2.0, 50)
    lo, hi = bootstrap_ci(v, seed=1, n_boot=500)
    assert lo < v.mean() < hi
    assert hi - lo < 2.0
    assert (lo, hi) == bootstrap_ci(v, seed=1, n_boot=500)
    s = reach_summary(np.c_[v / 100, np.zeros((50, 2))], np.zeros((50, 3)), seed=1, n_boot=500,
                      level=0.95)
    np.testing.assert_allclose([s["mean_ci_lo"], s["mean_ci_hi"]], [lo, hi])


def test_mae_in_degrees_denormalizes_with_std() -> None:
    pred = np.zeros((2, 2, 3))
    truth = np.zeros((2, 2, 3))
    truth[:, 1, 0] = 1 / 360  # one joint off by 1/360 at the second horizon
    std = np.array([360.0, 360.0, 360.0])
    np.testing.assert_allclose(mae_deg(pred, truth, std), [0.0, 1.0 / 3])


def test_fingertip_error_uses_the_kinematics() -> None:
    def tips(deg: np.ndarray) -> np.ndarray:  # a fake FK: tip i at (deg_i, 0, 0) mm
        return np.stack([deg[:, :5], np.zeros((len(deg), 5)), np.zeros((len(deg), 5))], axis=-1)

    pred = np.zeros((1, 2, 24))
    truth = np.zeros((1, 2, 24))
    truth[0, 0, 0] = 5.0
    np.testing.assert_allclose(fingertip_error_mm(pred, truth, tips), [1.0, 0.0])
