"""Resample a session onto an exact 1/fps grid: nearest sample, repeats and drops counted.

LeRobot reads a frame's video time as `from_timestamp + frame_index / fps` and accepts it only
within 1e-4 s of a decoded frame, so an episode's frames sit on an exact grid of integer
nanoseconds from its start, and each grid time takes the nearest recorded sample.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

NS_PER_S = 1_000_000_000


def grid_ns(start_ns: int, end_ns: int, fps: int) -> np.ndarray:
    """Return the grid times (n,) int64 ns: start + round(k * 1e9 / fps) for every k up to end."""
    n = (int(end_ns) - int(start_ns)) * fps // NS_PER_S + 1
    k = np.arange(max(n, 0), dtype=np.int64)
    return int(start_ns) + (k * NS_PER_S + fps // 2) // fps


def nearest(times: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (index of the nearest of sorted `times` for each grid time, |distance| ns).

    An empty `times` gives index -1 and an infinite distance. Ties go to the earlier sample.
    """
    if times.size == 0:
        return np.full(grid.shape, -1, np.int64), np.full(grid.shape, np.inf)
    right = np.clip(np.searchsorted(times, grid, side="left"), 0, times.size - 1)
    left = np.clip(right - 1, 0, times.size - 1)
    d_left = np.abs(grid - times[left]).astype(np.float64)
    d_right = np.abs(times[right] - grid).astype(np.float64)
    idx = np.where(d_left <= d_right, left, right).astype(np.int64)
    return idx, np.minimum(d_left, d_right)


class FrameBooks(NamedTuple):
    """How a camera's frames filled one episode's grid."""

    repeated: int  # grid slots that show the same frame as the slot before
    dropped: int  # frames inside the episode that no slot shows
    max_gap_ns: int  # the farthest a slot's frame lies from its grid time


def frame_books(times: np.ndarray, grid: np.ndarray, idx: np.ndarray,
                dist: np.ndarray) -> FrameBooks:
    """Count repeats and drops of the chosen frames `idx` of sorted `times` on `grid`."""
    if grid.size == 0 or idx.size == 0 or idx[0] < 0:
        return FrameBooks(0, 0, 0)
    repeated = int(np.count_nonzero(idx[1:] == idx[:-1]))
    inside = np.flatnonzero((times >= grid[0]) & (times <= grid[-1]))
    dropped = int(np.setdiff1d(inside, idx).size)
    return FrameBooks(repeated, dropped, int(dist.max()))
