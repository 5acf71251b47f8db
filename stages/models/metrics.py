"""Error metrics: thesis eq. 4.1/4.2 (cm), bootstrap intervals, forecast MAE (degrees, mm)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def distances_cm(pred_m: np.ndarray, label_m: np.ndarray) -> np.ndarray:
    """Return per-trial Euclidean distances (n,) in cm between predictions and labels (n, 3), m."""
    return np.linalg.norm(np.asarray(pred_m) - np.asarray(label_m), axis=1) * 100.0


def max_error_cm(pred_m: np.ndarray, label_m: np.ndarray) -> float:
    """Return Error_Max (thesis eq. 4.1): the largest per-trial distance, cm."""
    return float(np.max(distances_cm(pred_m, label_m)))


def mean_error_cm(pred_m: np.ndarray, label_m: np.ndarray) -> float:
    """Return Error_Avg (thesis eq. 4.2, read as the mean of per-trial distances), cm."""
    return float(np.mean(distances_cm(pred_m, label_m)))


def bootstrap_ci(values: np.ndarray, *, seed: int, n_boot: int = 1000, level: float = 0.95,
                 stat: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[float, float]:
    """Return the percentile bootstrap interval of the mean (or `stat` over axis 1) of values."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(v), size=(n_boot, len(v)))
    samples = v[idx]
    stats = samples.mean(axis=1) if stat is None else stat(samples)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def reach_summary(pred_m: np.ndarray, label_m: np.ndarray, *, seed: int, n_boot: int,
                  level: float) -> dict[str, float]:
    """Return mean and max error (cm), the mean's bootstrap interval and the trial count."""
    d = distances_cm(pred_m, label_m)
    if d.size == 0:
        return {"n": 0}
    lo, hi = bootstrap_ci(d, seed=seed, n_boot=n_boot, level=level)
    return {
        "mean_cm": float(d.mean()),
        "max_cm": float(d.max()),
        "mean_ci_lo": lo,
        "mean_ci_hi": hi,
        "n": int(d.size),
    }


def mae_deg(pred: np.ndarray, truth: np.ndarray, std_deg: np.ndarray) -> np.ndarray:
    """Return MAE in degrees per horizon (H,) for normalized forecasts (n, H, F); std per joint."""
    return (np.abs(pred - truth) * std_deg).mean(axis=(0, 2))


def mae_deg_per_joint(pred: np.ndarray, truth: np.ndarray, std_deg: np.ndarray) -> np.ndarray:
    """Return MAE in degrees per horizon and joint (H, F) for normalized forecasts (n, H, F)."""
    return (np.abs(pred - truth) * std_deg).mean(axis=0)


def fingertip_error_mm(pred_deg: np.ndarray, truth_deg: np.ndarray,
                       fingertips: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Return mean fingertip distance in mm per horizon (H,) for forecasts (n, H, 24) in degrees.

    `fingertips` maps joint angles (N, 24) degrees to tip positions (N, 5, 3) mm.
    """
    n, h, f = pred_deg.shape
    tp = fingertips(pred_deg.reshape(n * h, f)).reshape(n, h, -1, 3)
    tt = fingertips(truth_deg.reshape(n * h, f)).reshape(n, h, -1, 3)
    return np.linalg.norm(tp - tt, axis=-1).mean(axis=(0, 2))
