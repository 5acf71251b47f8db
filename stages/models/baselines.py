"""Baselines: last point and minimum-jerk extrapolation (reach); hold and constant velocity."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from stages.core.params import at_least, positive
from stages.models.forecast import WindowForecaster


@dataclass(frozen=True)
class NoConfig:
    """A baseline with nothing to set."""


@dataclass(frozen=True)
class MinJerkConfig:
    """Minimum-jerk fit (Flash and Hogan 1985) of the observed part of a reach."""

    t_max_s: float = positive(3.0)  # longest reach duration T the fit may choose, seconds
    grid: int = at_least(1, default=60)  # durations tried (log-spaced) before the joint refinement


def last_point(traj: np.ndarray) -> np.ndarray:
    """Return the last observed point (n, 3) of point-major trajectories traj (n, 3N), metres."""
    return traj[:, -3:].copy()


def _profile(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _fixed_t(t: np.ndarray, pts: np.ndarray, duration: float) -> tuple[np.ndarray, float]:
    """Solve x0, xf by linear least squares for a fixed duration; return (x0, xf) (2, 3), cost."""
    p = _profile(t / duration)
    basis = np.stack([1.0 - p, p], axis=1)  # (N, 2)
    coef, *_ = np.linalg.lstsq(basis, pts, rcond=None)
    return coef, float(np.sum((basis @ coef - pts) ** 2))


def _best_duration(t: np.ndarray, pts: np.ndarray, grid: np.ndarray) -> int:
    """Return the index of the grid duration whose linear fit (_fixed_t) costs least.

    The costs of every duration come from one batched QR solve; the few within 1e-6 of the
    least are then recomputed one by one as _fixed_t computes them, and the first of the least
    of those wins: the index a loop of _fixed_t over the grid with argmin gives, at about a
    twentieth of its time (that loop was half of the min_jerk stage).
    """
    p = _profile(t[None, :] / grid[:, None])  # (G, N)
    basis = np.stack([1.0 - p, p], axis=2)  # (G, N, 2)
    q, r = np.linalg.qr(basis)
    coef = np.linalg.solve(r, np.swapaxes(q, 1, 2) @ pts)  # (G, 2, 3)
    approx = np.sum((basis @ coef - pts) ** 2, axis=(1, 2))
    ok = np.isfinite(approx)
    if not ok.any():
        return int(np.argmin([_fixed_t(t, pts, d)[1] for d in grid]))
    lo = float(approx[ok].min())
    near = np.flatnonzero(~ok | (approx <= lo * (1 + 1e-6) + 1e-12 * float(np.sum(pts**2))))
    exact = [_fixed_t(t, pts, float(grid[i]))[1] for i in near]
    return int(near[int(np.argmin(exact))])


def min_jerk_endpoint(pts: np.ndarray, t_obs: float, cfg: MinJerkConfig) -> np.ndarray:
    """Fit x(t) = x0 + (xf - x0)(10s^3 - 15s^4 + 6s^5), s = t/T, to pts (N, 3); return xf (3,).

    Points are at t_i = i * t_obs / (N - 1) after onset. T is bounded to [t_obs, t_max_s]: the
    reach lasts at least as long as what was seen. A grid over T with x0, xf solved linearly
    gives the start; scipy least_squares then refines x0, xf and T together.
    """
    n = len(pts)
    if t_obs <= 0 or n < 3:
        return pts[-1].copy()
    t = np.linspace(0.0, t_obs, n)
    t_hi = max(cfg.t_max_s, t_obs * (1 + 1e-6))
    grid = np.geomspace(t_obs, t_hi, cfg.grid)
    d0 = float(grid[_best_duration(t, pts, grid)])
    coef0, _ = _fixed_t(t, pts, d0)

    def resid(theta: np.ndarray) -> np.ndarray:
        x0, xf, dur = theta[:3], theta[3:6], theta[6]
        return (x0 + np.outer(_profile(t / dur), xf - x0) - pts).ravel()

    theta0 = np.concatenate([coef0[0], coef0[1], [d0]])
    lo = np.concatenate([np.full(6, -np.inf), [t_obs]])
    hi = np.concatenate([np.full(6, np.inf), [t_hi]])
    theta0[6] = np.clip(theta0[6], t_obs, t_hi)
    from scipy.optimize import least_squares  # 0.8 s to import: only min_jerk fits need it

    sol = least_squares(resid, theta0, bounds=(lo, hi), x_scale="jac", method="trf")
    return sol.x[3:6].copy()


def min_jerk(traj: np.ndarray, t_obs: np.ndarray, cfg: MinJerkConfig) -> np.ndarray:
    """Return minimum-jerk end-points (n, 3) of trajectories (n, 3N) observed for t_obs (n,) s."""
    pts = traj.reshape(len(traj), -1, 3)
    return np.stack([min_jerk_endpoint(p, float(d), cfg) for p, d in zip(pts, t_obs, strict=True)])


class ZeroVelocity(WindowForecaster):
    """Hold the last pose: y_{t+k} = y_t."""

    def __init__(self) -> None:
        super().__init__()
        self.window = 1

    def predict_window(self, w: torch.Tensor) -> torch.Tensor:
        return w[:, -1]


class ConstantVelocity(WindowForecaster):
    """Extrapolate the last step's change: y_{t+1} = 2 y_t - y_{t-1} (recursively, y_t + k v)."""

    def __init__(self) -> None:
        super().__init__()
        self.window = 2

    def predict_window(self, w: torch.Tensor) -> torch.Tensor:
        return 2.0 * w[:, -1] - w[:, -2]
