"""The forecaster interface (next-step model, recursive roll-out) and its sequence batching."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

State = Any  # a model's recurrent state, batched over roll-out origins


class Forecaster(nn.Module):
    """A next-step model over joint vectors: out[:, t] predicts x[:, t + 1] (normalized units)."""

    min_history: int = 1  # steps of history the model needs before its predictions count

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, T, F) -> (B, T, F)
        """Predict the next step for every prefix of every sequence."""
        raise NotImplementedError

    def start(self, x: torch.Tensor) -> tuple[torch.Tensor, State]:
        """Consume x (T, F); return next-step predictions (T, F) and the state at each origin."""
        raise NotImplementedError

    def step(self, y: torch.Tensor, state: State) -> tuple[torch.Tensor, State]:
        """Feed y (N, F) as the newest step; return the next prediction (N, F) and the state."""
        raise NotImplementedError


class WindowForecaster(Forecaster):
    """A forecaster whose prediction depends on the last `window` steps only."""

    window: int = 1
    residual: bool = False  # predict the change from the last step instead of the step itself

    def predict_window(self, w: torch.Tensor) -> torch.Tensor:  # (N, K, F) -> (N, F)
        """Predict the step after window w, oldest step first."""
        raise NotImplementedError

    def _predict(self, w: torch.Tensor) -> torch.Tensor:
        out = self.predict_window(w)
        return out + w[:, -1] if self.residual else out

    def windows(self, x: torch.Tensor) -> torch.Tensor:
        """Return (B, T, K, F): the K steps ending at each t, padded by repeating the first step."""
        k = self.window
        pad = x[:, :1].expand(-1, k - 1, -1)
        xp = torch.cat([pad, x], dim=1)  # (B, T + K - 1, F)
        return xp.unfold(1, k, 1).permute(0, 1, 3, 2)  # (B, T, K, F)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, f = x.shape
        w = self.windows(x).reshape(b * t, self.window, f)
        return self._predict(w).reshape(b, t, f)

    def start(self, x: torch.Tensor) -> tuple[torch.Tensor, State]:
        w = self.windows(x.unsqueeze(0))[0]  # (T, K, F)
        return self._predict(w), w

    def step(self, y: torch.Tensor, state: State) -> tuple[torch.Tensor, State]:
        w = torch.cat([state[:, 1:], y.unsqueeze(1)], dim=1)
        return self._predict(w), w


def pad_sequences(seqs: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack sequences (T_i, F) into (B, T_max, F) float32 with a (B, T_max) validity mask."""
    t_max = max(len(s) for s in seqs)
    f = seqs[0].shape[1]
    x = torch.zeros(len(seqs), t_max, f)
    m = torch.zeros(len(seqs), t_max, dtype=torch.bool)
    for i, s in enumerate(seqs):
        x[i, : len(s)] = torch.as_tensor(s, dtype=torch.float32)
        m[i, : len(s)] = True
    return x, m


def next_step_l1(model: nn.Module, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Return the mean absolute next-step error (report eq. 3) over valid targets.

    x (B, T, F) with mask (B, T) gives shape (1,); x (M, B, T, F) for a stack of M members
    (stacked_forecast.StackedForecaster) gives each member's own mean, shape (M,).
    """
    length = int(mask.sum(dim=-1).max())
    x, mask = x[..., :length, :], mask[..., :length]
    pred = model(x[..., :-1, :])  # (.., B, T-1, F): predictions of x[.., 1:]
    valid = mask[..., 1:].clone()
    valid[..., : max(int(getattr(model, "min_history", 1)) - 1, 0)] = False  # before the 1st lag
    w = valid.unsqueeze(-1).to(pred.dtype)
    dims = (-3, -2, -1)
    n = (w.sum(dim=dims) * x.shape[-1]).clamp_min(1.0)
    return (((pred - x[..., 1:, :]).abs() * w).sum(dim=dims) / n).reshape(-1)


@torch.no_grad()
def rollout(model: Forecaster, seq: torch.Tensor, horizon: int, first_origin: int
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Forecast `horizon` steps recursively from every origin t >= first_origin of seq (T, F).

    Returns predictions and truths, both (n_origins, horizon, F), in the model's (normalized) units.
    """
    model.eval()
    t_len = seq.shape[0]
    last = t_len - 1 - horizon
    if last < first_origin:
        return seq.new_zeros(0, horizon, seq.shape[1]), seq.new_zeros(0, horizon, seq.shape[1])
    pred, state = model.start(seq)
    origins = torch.arange(first_origin, last + 1)
    pred = pred[origins]
    state = _select(state, origins)
    outs = [pred]
    for _ in range(horizon - 1):
        pred, state = model.step(pred, state)
        outs.append(pred)
    preds = torch.stack(outs, dim=1)
    idx = origins.unsqueeze(1) + torch.arange(1, horizon + 1).unsqueeze(0)
    return preds, seq[idx]


def _select(state: State, idx: torch.Tensor) -> State:
    """Index a state batched over origins: a tensor (T, ...) or a recurrent (L, T, H) tuple."""
    if isinstance(state, torch.Tensor):
        return state[idx]
    if isinstance(state, tuple):
        return tuple(s[:, idx] for s in state)
    raise TypeError(f"unsupported state type {type(state)!r}")
