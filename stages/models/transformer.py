"""A small transformer encoder over the last K steps (the report's 6.2 direction)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from stages.core.params import at_least, fraction, positive
from stages.models.forecast import WindowForecaster


@dataclass(frozen=True)
class TransformerConfig:
    """A windowed transformer forecaster and its next-step L1/Adam training."""

    context: int = at_least(1)  # K, steps attended to (10 steps = 1 s at 10 fps)
    d_model: int = at_least(1)  # token width
    heads: int = at_least(1, divides="d_model")  # attention heads (d_model % heads == 0)
    layers: int = at_least(1)  # encoder layers
    lr: float = positive()  # Adam learning rate
    epochs: int = at_least(1)
    ff: int = at_least(1, default=64)  # feed-forward width
    dropout: float = fraction(0.0, lt=1)
    batch_size: int = at_least(0, default=5)  # sequences per Adam step; 0: full batch
    patience: int = at_least(0, default=0)  # early stopping on validation loss; 0: off
    residual: bool = True  # predict the change from the last step


class TransformerForecaster(WindowForecaster):
    """Embed each of the last K steps, add a learned position, encode, read the newest token."""

    def __init__(self, n_features: int, context: int, d_model: int, heads: int, layers: int,
                 ff: int = 64, dropout: float = 0.0, residual: bool = True):
        super().__init__()
        self.window = context
        self.min_history = 1  # shorter histories are padded by repeating the first step
        self.residual = residual
        self.embed = nn.Linear(n_features, d_model)
        self.pos = nn.Parameter(torch.zeros(context, d_model))
        nn.init.normal_(self.pos, std=0.02)
        block = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(block, layers, enable_nested_tensor=False)
        self.read = nn.Linear(d_model, n_features)

    def predict_window(self, w: torch.Tensor) -> torch.Tensor:
        """Encode window w (N, K, F) and read the newest token.

        Only the newest token is read, so the last layer (nn.TransformerEncoderLayer's norm-first
        forward, written out) attends from that token alone: the same output as the full layer's
        newest row, without the K - 1 queries, feed-forwards and residuals nobody reads.
        """
        h = self.embed(w) + self.pos  # (N, K, d)
        *inner, last = self.encoder.layers
        for layer in inner:
            h = layer(h)
        z = last.norm1(h)
        sa = last.self_attn(z[:, -1:], z, z, need_weights=False)[0]
        h = h[:, -1] + last.dropout1(sa[:, 0])
        ff = last.linear2(last.dropout(last.activation(last.linear1(last.norm2(h)))))
        return self.read(h + last.dropout2(ff))
