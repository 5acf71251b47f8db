"""Linear VAR(P) forecasters (report eq. 1) and a stable variant, spectral radius < 1 built in."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from stages.core.params import at_least, param, positive
from stages.models.forecast import WindowForecaster


@dataclass(frozen=True)
class LinearConfig:
    """A VAR(P) forecaster and its next-step L1/Adam training (report 3.2.1, 5.1.2)."""

    lag: int = at_least(1)  # P, number of past steps (report search space 1..10)
    lr: float = positive()  # Adam learning rate
    epochs: int = at_least(1)  # report: 150
    batch_size: int = at_least(0, default=5)  # sequences per Adam step; 0: full batch
    patience: int = at_least(0, default=0)  # early stopping on validation loss; 0: off
    bias: bool = False  # eq. 1 has no intercept
    init_gain: float = 0.5  # A_1 starts as init_gain * I, the other lags at 0
    rho_max: float = param(0.99, gt=0, lt=1)  # stable variant: sum_i ||A_i||_2 < rho_max < 1


class VAR(WindowForecaster):
    """o_t = A_1 y_{t-1} + ... + A_P y_{t-P} (+ b), A of shape (P, F, F), lag i at index i-1."""

    def __init__(self, n_features: int, lag: int, bias: bool = False, init_gain: float = 0.5):
        super().__init__()
        if lag < 1:
            from stages.core.errors import ParamsError

            raise ParamsError(f"linear model lag must be >= 1, got {lag}")
        self.window = lag
        self.min_history = lag
        raw = torch.zeros(lag, n_features, n_features)
        raw[0] = init_gain * torch.eye(n_features)
        self.raw = nn.Parameter(raw)
        self.bias = nn.Parameter(torch.zeros(n_features)) if bias else None

    def coefficients(self) -> torch.Tensor:
        """Return the lag matrices A (P, F, F)."""
        return self.raw

    def predict_window(self, w: torch.Tensor) -> torch.Tensor:
        a = self.coefficients()  # (P, F, F)
        newest_first = w.flip(1)  # (N, P, F): y_{t-1}, ..., y_{t-P}
        out = torch.einsum("pij,npj->ni", a, newest_first)
        return out + self.bias if self.bias is not None else out


class StableVAR(VAR):
    """A VAR whose lag matrices are scaled so that sum_i ||A_i||_2 < rho_max < 1.

    If |lambda| >= 1 then ||sum_i A_i lambda^-i|| <= sum_i ||A_i|| < 1, so I - sum_i A_i lambda^-i
    is invertible and lambda is no eigenvalue of the companion matrix: rho < rho_max, always,
    whatever the optimiser does to the raw parameters.
    """

    def __init__(self, n_features: int, lag: int, bias: bool = False, init_gain: float = 0.5,
                 rho_max: float = 0.99):
        super().__init__(n_features, lag, bias, init_gain)
        if not 0.0 < rho_max < 1.0:
            from stages.core.errors import ParamsError

            raise ParamsError(f"stable_var rho_max must be in (0, 1), got {rho_max}")
        self.rho_max = rho_max
        self._cache: tuple[tuple[int, int], torch.Tensor] | None = None

    def coefficients(self) -> torch.Tensor:
        frozen = not self.training and not torch.is_grad_enabled()
        key = (self.raw._version, self.raw.data_ptr())
        if frozen and self._cache is not None and self._cache[0] == key:
            return self._cache[1]  # inference: the SVDs once, not at every step
        norms = torch.linalg.matrix_norm(self.raw, ord=2)  # (P,) spectral norms
        s = norms.sum().clamp_min(1e-12)
        a = self.raw * (self.rho_max * torch.tanh(s) / s)
        if frozen:
            self._cache = (key, a.detach())
        return a


def companion(a: np.ndarray) -> np.ndarray:
    """Return the companion matrix (PF, PF) of lag matrices a (P, F, F), report eq. 2."""
    p, f, _ = a.shape
    top = np.concatenate(list(a), axis=1)  # (F, PF)
    if p == 1:
        return top
    below = np.concatenate([np.eye(f * (p - 1)), np.zeros((f * (p - 1), f))], axis=1)
    return np.concatenate([top, below], axis=0)


def spectral_radius(model: VAR) -> float:
    """Return rho of the model's companion matrix (report Table 3), in float64."""
    with torch.no_grad():
        a = model.coefficients().detach().cpu().double().numpy()
    return float(np.max(np.abs(np.linalg.eigvals(companion(a)))))
