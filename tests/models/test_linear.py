"""Linear forecasters: VAR recovers a known system; the stable VAR keeps rho < 1 by construction."""

from __future__ import annotations

import numpy as np
import torch

from stages.models.linear import VAR, LinearConfig, StableVAR, companion, spectral_radius
from stages.models.motion import train_forecaster

CPU = torch.device("cpu")


def _simulate(a: np.ndarray, n_seq: int, steps: int, noise: float, seed: int) -> list[np.ndarray]:
    """Return sequences of y_t = sum_i A_i y_{t-i} + e_t, A (P, F, F)."""
    rng = np.random.default_rng(seed)
    p, f, _ = a.shape
    seqs = []
    for _ in range(n_seq):
        y = [rng.normal(0, 1, f) for _ in range(p)]
        for _ in range(steps - p):
            y.append(sum(a[i] @ y[-1 - i] for i in range(p)) + rng.normal(0, noise, f))
        seqs.append(np.asarray(y, dtype=np.float32))
    return seqs


def test_companion_matrix_of_scalar_ar2() -> None:
    # y_t = 1.5 y_{t-1} - 0.56 y_{t-2}: roots of z^2 - 1.5 z + 0.56 are 0.8 and 0.7
    a = np.array([[[1.5]], [[-0.56]]])
    c = companion(a)
    np.testing.assert_allclose(c, [[1.5, -0.56], [1.0, 0.0]])
    np.testing.assert_allclose(sorted(np.linalg.eigvals(c).real), [0.7, 0.8], atol=1e-12)


def test_var_recovers_a_known_system() -> None:
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    a = (q @ np.diag([0.9, 0.6, -0.5]) @ q.T)[None]  # (1, 3, 3), rho 0.9
    seqs = _simulate(a, n_seq=20, steps=40, noise=0.05, seed=2)
    model = VAR(3, lag=1, init_gain=0.0)
    cfg = LinearConfig(lag=1, lr=0.02, epochs=60, batch_size=5)
    train_forecaster(model, cfg, seqs, [], seed=0, device=CPU, label="var", progress_s=0)
    est = model.coefficients().detach().numpy()
    assert np.max(np.abs(est - a)) < 0.06, np.max(np.abs(est - a))
    assert abs(spectral_radius(model) - 0.9) < 0.05


def test_stable_var_stays_stable_where_var_does_not() -> None:
    a = np.stack([1.08 * np.eye(4), -0.02 * np.eye(4)])  # explosive: rho about 1.06
    seqs = _simulate(a, n_seq=10, steps=30, noise=0.01, seed=3)
    cfg = LinearConfig(lag=2, lr=0.5, epochs=40, batch_size=5)  # a large learning rate
    free, stable = VAR(4, 2), StableVAR(4, 2, rho_max=0.99)
    for m in (free, stable):
        train_forecaster(m, cfg, seqs, [], seed=0, device=CPU, label="lin", progress_s=0)
    assert spectral_radius(free) > 1.0  # the data asks for an unstable model ...
    assert spectral_radius(stable) < 1.0  # ... which the parametrisation cannot give


def test_stable_bound_holds_for_any_raw_parameters() -> None:
    gen = torch.Generator().manual_seed(0)
    for lag in (1, 2, 5):
        m = StableVAR(6, lag, rho_max=0.99)
        for scale in (0.01, 1.0, 100.0):
            with torch.no_grad():
                m.raw.copy_(torch.randn(lag, 6, 6, generator=gen) * scale)
            norms = torch.linalg.matrix_norm(m.coefficients(), ord=2).sum().item()
            assert norms < 0.99 + 1e-6
            assert spectral_radius(m) < 0.99 + 1e-6
