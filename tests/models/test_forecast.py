"""Recursive roll-out agrees with the teacher-forced next-step predictions of every forecaster."""

from __future__ import annotations

import pytest
import torch

from stages.models.forecast import next_step_l1, pad_sequences, rollout
from stages.models.registry import build_forecaster

CFGS = {
    "gru": {"hidden": 8, "layers": 2, "dropout": 0.0, "residual": True},
    "lstm": {"hidden": 8, "layers": 1, "dropout": 0.0, "residual": False},
    "var": {"lag": 3, "bias": True, "init_gain": 0.5},
    "transformer": {"context": 4, "d_model": 8, "heads": 2, "layers": 1, "ff": 16,
                    "dropout": 0.0, "residual": True},
}


@pytest.mark.parametrize("family", sorted(CFGS))
def test_start_and_step_match_forward(family: str) -> None:
    torch.manual_seed(0)
    m = build_forecaster(family, CFGS[family], 5).eval()
    x = torch.randn(14, 5) * 0.1
    with torch.no_grad():
        full = m(x[None])[0]  # (T, F): prediction of x[t + 1]
        pred, state = m.start(x)
        torch.testing.assert_close(pred, full, rtol=1e-5, atol=1e-6)
        # feed the true x[t + 1] from the state after t: equals the forward prediction at t + 1
        t = torch.arange(4, 12)
        sel = tuple(s[:, t] for s in state) if isinstance(state, tuple) else state[t]
        nxt, _ = m.step(x[t + 1], sel)
        torch.testing.assert_close(nxt, full[t + 1], rtol=1e-5, atol=1e-6)
        preds, truth = rollout(m, x, horizon=3, first_origin=4)
    assert preds.shape == truth.shape == (14 - 1 - 3 - 4 + 1, 3, 5)
    torch.testing.assert_close(preds[:, 0], full[4:11], rtol=1e-5, atol=1e-6)


def test_next_step_loss_ignores_padding_and_early_lags() -> None:
    m = build_forecaster("zero_velocity", {}, 2)
    x, mask = pad_sequences([torch.arange(4.0).repeat(2, 1).T.numpy(),
                             torch.zeros(2, 2).numpy()])
    x[1, 2:] = 99.0  # padding values must not count
    # sequence 0 steps of +1 (3 targets, error 1 each), sequence 1 constant (1 target, error 0)
    assert next_step_l1(m, x, mask).item() == pytest.approx(3 / 4)
