"""LeRobot's per-feature statistics (min, max, mean, std, count, quantiles) and their sum.

A vector feature of shape (d,) gets (d,) statistics over an episode's frames, NaN ignored (the
unseen hand); a video feature gets (3, 1, 1) statistics per RGB channel in [0, 1] over a sample
of frames; `count` is always (1,), the number of frames. Datasets are summed the way LeRobot's
`aggregate_stats` does: frame-weighted means, variance by the parallel rule, quantiles averaged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
KEYS = ("min", "max", "mean", "std", "count", *QUANTILES)

Stats = dict[str, np.ndarray]


def vector_stats(values: np.ndarray) -> Stats:
    """Return the statistics of (n, d) values per column (NaN ignored; an all-NaN column: 0)."""
    x = np.asarray(values, dtype=np.float64).reshape(values.shape[0], -1)
    seen = np.isfinite(x).any(axis=0)
    x = np.where(seen, x, 0.0)  # an all-NaN column reads 0 rather than NaN in the JSON
    out: Stats = {
        "min": np.nanmin(x, axis=0),
        "max": np.nanmax(x, axis=0),
        "mean": np.nanmean(x, axis=0),
        "std": np.nanstd(x, axis=0),
        "count": np.array([x.shape[0]], dtype=np.int64),
    }
    for key, q in QUANTILES.items():
        out[key] = np.nanquantile(x, q, axis=0)
    return out


def image_stats(frames: np.ndarray, count: int) -> Stats:
    """Return per-channel (3, 1, 1) statistics in [0, 1] of sampled (n, H, W, 3) uint8 frames."""
    px = frames.reshape(-1, 3).astype(np.float64) / 255.0
    out = vector_stats(px)
    out = {k: v.reshape(3, 1, 1) for k, v in out.items() if k != "count"}
    out["count"] = np.array([count], dtype=np.int64)
    return out


def aggregate(parts: list[Stats]) -> Stats:
    """Return the statistics of the union of episodes from theirs (LeRobot's aggregate rule)."""
    counts = np.array([float(p["count"][0]) for p in parts])
    total = counts.sum()
    shape = (-1,) + (1,) * parts[0]["mean"].ndim
    w = counts.reshape(shape) / total
    means = np.stack([p["mean"] for p in parts])
    mean = (means * w).sum(axis=0)
    var = ((np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2) * w).sum(axis=0)
    out: Stats = {
        "min": np.min(np.stack([p["min"] for p in parts]), axis=0),
        "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for key in QUANTILES:
        out[key] = (np.stack([p[key] for p in parts]) * w).sum(axis=0)
    return out


def to_json(stats: dict[str, Stats]) -> dict[str, dict[str, Any]]:
    """Return {feature: {stat: nested list}} for stats.json."""
    return {f: {k: s[k].tolist() for k in KEYS} for f, s in sorted(stats.items())}
