"""Baselines are exact on constructed cases."""

from __future__ import annotations

import numpy as np
import torch
from model_data import min_jerk_path

from stages.models.baselines import (
    ConstantVelocity,
    MinJerkConfig,
    ZeroVelocity,
    last_point,
    min_jerk,
    min_jerk_endpoint,
)
from stages.models.forecast import rollout


def test_zero_velocity_holds_the_last_pose() -> None:
    seq = torch.randn(12, 24)
    pred, truth = rollout(ZeroVelocity(), seq, horizon=5, first_origin=3)
    assert pred.shape == truth.shape == (12 - 1 - 5 - 3 + 1, 5, 24)
    for k in range(len(pred)):
        torch.testing.assert_close(pred[k], seq[3 + k].expand(5, -1))
    torch.testing.assert_close(truth[0], seq[4:9])


def test_constant_velocity_is_exact_on_ramps() -> None:
    t = torch.arange(15, dtype=torch.float64).unsqueeze(1)
    seq = 0.3 + 0.01 * t * torch.linspace(-1, 1, 24, dtype=torch.float64)
    pred, truth = rollout(ConstantVelocity(), seq, horizon=5, first_origin=1)
    torch.testing.assert_close(pred, truth, rtol=0, atol=1e-12)
    curved = seq + 0.001 * t**2
    p2, t2 = rollout(ConstantVelocity(), curved, horizon=5, first_origin=1)
    assert (p2 - t2).abs().max() > 1e-3  # not exact when the velocity changes


def test_last_point() -> None:
    traj = np.arange(12.0).reshape(2, 6)  # two trajectories of two points
    np.testing.assert_array_equal(last_point(traj), [[3, 4, 5], [9, 10, 11]])


def test_min_jerk_recovers_the_endpoint_from_half_the_reach() -> None:
    x0, xf, dur = np.array([0.6, 0.1, 0.3]), np.array([0.3, -0.25, 0.45]), 1.1
    t_obs = 0.5 * dur
    pts = min_jerk_path(x0, xf, np.linspace(0, t_obs, 20), dur)
    est = min_jerk_endpoint(pts, t_obs, MinJerkConfig())
    np.testing.assert_allclose(est, xf, atol=1e-5)
    assert np.linalg.norm(pts[-1] - xf) > 0.1  # the last point alone is far off
    rows = min_jerk(pts.reshape(1, -1), np.array([t_obs]), MinJerkConfig())
    np.testing.assert_allclose(rows[0], xf, atol=1e-5)


def test_the_batched_grid_picks_the_duration_the_loop_picks() -> None:
    """_best_duration gives the index argmin over a loop of _fixed_t gives, on noisy reaches
    seen for 5 % to 100 % of their length (short ones make the fits ill-conditioned)."""
    from stages.models.baselines import _best_duration, _fixed_t, _profile

    rng = np.random.default_rng(3)
    for k in range(200):
        dur = rng.uniform(0.6, 1.8)
        t_obs = dur * rng.uniform(0.05, 1.0)
        t = np.linspace(0.0, t_obs, 20)
        x0, xf = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
        noise = rng.normal(0, 10 ** rng.uniform(-5, -2), (20, 3))
        pts = x0 + np.outer(_profile(t / dur), xf - x0) + noise
        if k % 50 == 0:
            pts[:] = pts[0]  # a hand that does not move: every duration fits alike
        grid = np.geomspace(t_obs, max(3.0, t_obs * (1 + 1e-6)), 60)
        want = int(np.argmin([_fixed_t(t, pts, d)[1] for d in grid]))
        assert _best_duration(t, pts, grid) == want
