"""The transformer forecaster's newest-token last layer against torch's full encoder."""

from __future__ import annotations

import pytest
import torch

from stages.models.stacked_forecast import StackedForecaster
from stages.models.transformer import TransformerForecaster


def _full(m: TransformerForecaster, w: torch.Tensor) -> torch.Tensor:
    """The read-out of nn.TransformerEncoder over every token (what predict_window skips)."""
    return m.read(m.encoder(m.embed(w) + m.pos)[:, -1])


@pytest.mark.parametrize("layers", [1, 2])
@pytest.mark.parametrize("train", [True, False])
def test_the_newest_token_layer_is_the_full_encoders_newest_row(layers: int, train: bool) -> None:
    torch.manual_seed(layers)
    m = TransformerForecaster(6, context=5, d_model=8, heads=2, layers=layers, ff=16)
    m.train(train)
    w = torch.randn(40, 5, 6)
    got, ref = m.predict_window(w), _full(m, w)
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
    assert got.abs().max() > 0.1  # a real output, not zeros on both sides
    g_got = torch.autograd.grad(got.square().sum(), list(m.parameters()))
    g_ref = torch.autograd.grad(ref.square().sum(), list(m.parameters()))
    for (name, _), a, b in zip(m.named_parameters(), g_got, g_ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6, msg=name)


def test_a_stack_of_two_layer_transformers_matches_the_full_encoder() -> None:
    torch.manual_seed(0)
    members = [TransformerForecaster(6, 4, 8, 2, 2, 16) for _ in range(3)]
    stack = StackedForecaster(members, [1, 2, 3])
    x = torch.randn(3, 2, 9, 6) * 0.5
    got = stack(x)
    for i, m in enumerate(members):
        w = m.windows(x[i]).reshape(-1, 4, 6)
        ref = (_full(m, w) + w[:, -1]).reshape(2, 9, 6)
        torch.testing.assert_close(got[i], ref, rtol=1e-5, atol=1e-6)
