"""Minimum-jerk sub-movements (Flash and Hogan 1985) and smooth noise, as functions of time.

A movement is a sum of sub-movements: each moves by `delta` over [onset, onset + duration]
along the minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, whose velocity is a
symmetric bell with peak 1.875 delta / duration at tau = 0.5. Corrective sub-movements are
further terms that start before the previous one ends (superposition, as in Milner 1992).
Times are float seconds from the session start; values any dimension D.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Return the normalised minimum-jerk position s(tau), tau clipped to [0, 1]."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def min_jerk_velocity(tau: np.ndarray) -> np.ndarray:
    """Return ds/dtau of the minimum-jerk profile (zero outside [0, 1])."""
    x = np.asarray(tau, dtype=np.float64)
    v = 30.0 * x**2 * (1.0 - x) ** 2
    return np.where((x >= 0) & (x <= 1), v, 0.0)


@dataclass
class Submovements:
    """A start value plus a list of minimum-jerk sub-movements; evaluate at any times."""

    start: np.ndarray  # (D,)
    onsets: list[float] = field(default_factory=list)
    durations: list[float] = field(default_factory=list)
    deltas: list[np.ndarray] = field(default_factory=list)

    def add(self, onset: float, duration: float, delta: np.ndarray) -> None:
        """Append a sub-movement moving by `delta` (D,) from `onset` over `duration` seconds."""
        if duration <= 0:
            raise ValueError(f"sub-movement duration must be > 0, got {duration}")
        self.onsets.append(float(onset))
        self.durations.append(float(duration))
        self.deltas.append(np.asarray(delta, dtype=np.float64))

    def goal(self, until: float = np.inf) -> np.ndarray:
        """Return the value once every sub-movement starting before `until` has finished."""
        out = np.array(self.start, dtype=np.float64)
        for t0, d in zip(self.onsets, self.deltas, strict=True):
            if t0 < until:
                out = out + d
        return out

    def at(self, t: np.ndarray) -> np.ndarray:
        """Return values (N, D) at times t (N,) seconds."""
        t = np.asarray(t, dtype=np.float64)
        out = np.tile(np.asarray(self.start, dtype=np.float64), (t.size, 1))
        for t0, dur, d in zip(self.onsets, self.durations, self.deltas, strict=True):
            i0 = int(np.searchsorted(t, t0, side="left"))
            i1 = int(np.searchsorted(t, t0 + dur, side="right"))
            if i1 > i0:
                out[i0:i1] += min_jerk((t[i0:i1] - t0) / dur)[:, None] * d
            out[i1:] += d
        return out

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """Return time derivatives (N, D) per second at times t (N,)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros((t.size, np.size(self.start)))
        for t0, dur, d in zip(self.onsets, self.durations, self.deltas, strict=True):
            i0 = int(np.searchsorted(t, t0, side="left"))
            i1 = int(np.searchsorted(t, t0 + dur, side="right"))
            if i1 > i0:
                out[i0:i1] += min_jerk_velocity((t[i0:i1] - t0) / dur)[:, None] * (d / dur)
        return out


class SmoothNoise:
    """Band-limited noise: a cubic spline through Gaussian knots every `knot_s` seconds."""

    def __init__(
        self,
        rng: np.random.Generator,
        t_end: float,
        sigma: np.ndarray | float,
        knot_s: float,
        dim: int = 1,
    ) -> None:
        n = max(int(np.ceil(t_end / knot_s)) + 4, 4)
        knots = np.arange(n) * knot_s - knot_s
        values = rng.standard_normal((n, dim)) * np.asarray(sigma, dtype=np.float64)
        self._spline = CubicSpline(knots, values, axis=0)

    def at(self, t: np.ndarray) -> np.ndarray:
        """Return noise values (N, dim) at times t (N,) seconds."""
        return np.asarray(self._spline(np.asarray(t, dtype=np.float64)))
