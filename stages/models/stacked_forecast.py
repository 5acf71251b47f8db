"""M forecasters of one family with stacked weights (M, ...): one vectorised forward for all.

Member i starts as the Forecaster it was built as (its own seed) and goes back to one with
`export(i)`; in between its weights are slice i of each stacked parameter, under the same names.
forward maps (M, B, T, F) to next-step predictions (M, B, T, F), member i on its own rows only:
the VARs as batched einsums, the transformer as batched attention, GRU/LSTM through the grouped
layers of stages.models.grouped_rnn. Dropout draws member i's masks from member i's own generator,
only for its own valid rows and steps, so no member's draws depend on which others share the stack;
seeded with the member's fit seed, they are the masks loop.fit's single model draws.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from stages.models.forecast import Forecaster, WindowForecaster
from stages.models.grouped_rnn import grouped_rnn
from stages.models.linear import StableVAR
from stages.models.rnn import RNNForecaster
from stages.models.transformer import TransformerForecaster


class MemberDropout:
    """Dropout masks per member from its own generator, over its own (rows, steps) only."""

    def __init__(self, seeds: list[int]):
        self.gens = [torch.Generator().manual_seed(s) for s in seeds]
        self.rows = [0] * len(seeds)  # valid rows of each member in the current batch
        self.steps = [0] * len(seeds)  # steps of the member's own longest row (its own trim)

    def set_batch(self, rows: list[int], steps: list[int]) -> None:
        """Say which (rows, steps) of the next forward are each member's own."""
        self.rows, self.steps = rows, steps

    def __call__(self, h: torch.Tensor, p: float, training: bool,
                 time_major: bool = False) -> torch.Tensor:
        """Drop entries of h (M, B, T, ...) with probability p, scaling the rest by 1/(1-p).

        Each member's draws fill its (rows, steps, ...) in torch's order for the same single
        model: time-major where torch's RNN drops between layers, else batch-major.
        """
        if p <= 0 or not training:
            return h
        mask = torch.zeros_like(h)
        for i, (g, n, t) in enumerate(zip(self.gens, self.rows, self.steps, strict=True)):
            if n > 0 and t > 0:
                shape = (t, n) if time_major else (n, t)
                keep = torch.empty((*shape, *h.shape[3:])).bernoulli_(1 - p, generator=g)
                keep = keep.div_(1 - p).to(h.device)
                mask[i, :n, :t] = keep.transpose(0, 1) if time_major else keep
        return h * mask


class StackedForecaster(nn.Module):
    """Forecasters of one family stacked along a leading member axis (see the module doc)."""

    def __init__(self, members: list[Forecaster], dropout_seeds: list[int]):
        super().__init__()
        first = members[0]
        if not isinstance(first, (WindowForecaster, RNNForecaster)) or any(
                type(m) is not type(first) for m in members):
            raise TypeError("members must be forecasters of one trainable family")
        self.members = members
        self.names = [n for n, _ in first.named_parameters()]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([dict(m.named_parameters())[n].detach() for m in members]))
            for n in self.names)
        self.min_history = first.min_history
        self.drop = MemberDropout(dropout_seeds)

    def w(self, name: str) -> torch.Tensor:
        """Return the stacked parameter `name` (M, ...)."""
        return self.weights[self.names.index(name)]

    def export(self, i: int) -> dict[str, torch.Tensor]:
        """Copy member i's weights back into its Forecaster and return that state dict."""
        mod = self.members[i]
        with torch.no_grad():
            for n, p in mod.named_parameters():
                p.copy_(self.w(n)[i].detach().to(p.device))
        return {k: v.detach().cpu().clone() for k, v in mod.state_dict().items()}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predict the next step of every member's sequences: (M, B, T, F) -> (M, B, T, F)."""
        first = self.members[0]
        if isinstance(first, RNNForecaster):
            return self._rnn(first, x)
        assert isinstance(first, WindowForecaster)
        m, b, t, f = x.shape
        win = first.windows(x.reshape(m * b, t, f)).reshape(m, b, t, first.window, f)
        if isinstance(first, TransformerForecaster):
            out = self._transformer(first, win)
        else:
            out = self._var(first, win)
        return out + win[..., -1, :] if first.residual else out

    def _var(self, first: WindowForecaster, win: torch.Tensor) -> torch.Tensor:
        raw = self.w("raw")  # (M, P, F, F)
        a = raw
        if isinstance(first, StableVAR):  # StableVAR.coefficients, per member
            s = torch.linalg.matrix_norm(raw, ord=2).sum(dim=1).clamp_min(1e-12)
            a = raw * (first.rho_max * torch.tanh(s) / s).view(-1, 1, 1, 1)
        out = torch.einsum("mpij,mbtpj->mbti", a, win.flip(3))  # newest step first
        if "bias" in self.names:
            out = out + self.w("bias")[:, None, None]
        return out

    def _linear(self, h: torch.Tensor, name: str) -> torch.Tensor:
        """Apply member i's nn.Linear `name` to h[i] (M, ..., in) -> (M, ..., out)."""
        w, b = self.w(f"{name}.weight"), self.w(f"{name}.bias")
        m, *mid, k = h.shape
        y = torch.baddbmm(b.unsqueeze(1), h.reshape(m, -1, k), w.transpose(1, 2))
        return y.view(m, *mid, -1)

    def _norm(self, h: torch.Tensor, name: str, eps: float) -> torch.Tensor:
        w, b = self.w(f"{name}.weight"), self.w(f"{name}.bias")
        shape = (h.shape[0],) + (1,) * (h.dim() - 2) + (h.shape[-1],)
        return F.layer_norm(h, h.shape[-1:], eps=eps) * w.view(shape) + b.view(shape)

    def _transformer(self, first: TransformerForecaster, win: torch.Tensor) -> torch.Tensor:
        """nn.TransformerEncoderLayer (norm_first, ReLU) per member over windows (M,B,T,K,F).

        As TransformerForecaster.predict_window: the read-out takes the newest token only, so the
        last layer computes its query, attention, feed-forward and residual for that token alone.
        """
        m, b, t, k, _ = win.shape
        h = self._linear(win, "embed") + self.w("pos")[:, None, None]  # (M, B, T, K, d)
        layers = first.encoder.layers
        for j, layer in enumerate(layers):
            pre = f"encoder.layers.{j}"
            attn = layer.self_attn
            heads, d = attn.num_heads, attn.embed_dim
            kq = 1 if j == len(layers) - 1 else k  # tokens whose output is needed
            z = self._norm(h, f"{pre}.norm1", layer.norm1.eps)
            w_in, b_in = (self.w(f"{pre}.self_attn.in_proj_{n}") for n in ("weight", "bias"))
            # queries of the kq newest tokens; keys and values of all k
            q = torch.baddbmm(b_in[:, None, :d], z[..., k - kq:, :].reshape(m, -1, d),
                              w_in[:, :d].transpose(1, 2))
            q = q.view(m, b, t, kq, heads, d // heads).permute(0, 1, 2, 4, 3, 5)
            kv = torch.baddbmm(b_in[:, None, d:], z.reshape(m, -1, d), w_in[:, d:].transpose(1, 2))
            kk, v = kv.view(m, b, t, k, 2, heads, d // heads).permute(4, 0, 1, 2, 5, 3, 6)
            if attn.dropout > 0 and self.training:  # member masks on the attention weights
                scores = torch.matmul(q, kk.transpose(-1, -2)) / math.sqrt(d // heads)
                probs = self.drop(torch.softmax(scores, dim=-1), attn.dropout, True)
                ctx = torch.matmul(probs, v)
            else:  # the fused kernel nn.MultiheadAttention uses
                ctx = F.scaled_dot_product_attention(
                    q.reshape(m * b * t, heads, kq, d // heads),
                    kk.reshape(m * b * t, heads, k, d // heads),
                    v.reshape(m * b * t, heads, k, d // heads)).view(q.shape)
            ctx = ctx.permute(0, 1, 2, 4, 3, 5).reshape(m, b, t, kq, d)
            sa = self._linear(ctx, f"{pre}.self_attn.out_proj")
            h = h[..., k - kq:, :] + self.drop(sa, layer.dropout1.p, self.training)
            z = self._norm(h, f"{pre}.norm2", layer.norm2.eps)
            ff = self.drop(torch.relu(self._linear(z, f"{pre}.linear1")), layer.dropout.p,
                           self.training)
            h = h + self.drop(self._linear(ff, f"{pre}.linear2"), layer.dropout2.p,
                              self.training)
        return self._linear(h[..., -1, :], "read")  # (M, B, T, F)

    def _rnn(self, first: RNNForecaster, x: torch.Tensor) -> torch.Tensor:
        h = x
        rnn = first.rnn
        if first.cell == "lstm" and x.shape[0] == 1 and (rnn.num_layers == 1 or rnn.dropout == 0):
            # a stack of one LSTM: torch's fused LSTM (oneDNN on CPU) is faster than the
            # grouped cell and takes no dropout draws between layers here
            flat = [self.w(f"rnn.{n}")[0] for n in rnn._flat_weights_names]
            zero = x.new_zeros(rnn.num_layers, x.shape[1], rnn.hidden_size)
            h = torch.lstm(x[0], (zero, zero), flat, True, rnn.num_layers, 0.0, self.training,
                           False, True)[0].unsqueeze(0)
        for j in range(rnn.num_layers if h is x else 0):
            h = grouped_rnn(first.cell, h, self.w(f"rnn.weight_ih_l{j}"),
                            self.w(f"rnn.weight_hh_l{j}"), self.w(f"rnn.bias_ih_l{j}"),
                            self.w(f"rnn.bias_hh_l{j}"))
            if j < rnn.num_layers - 1:
                h = self.drop(h, rnn.dropout, self.training, time_major=True)
        o = self._linear(self.drop(h, first.drop.p, self.training), "read")
        return o + x if first.residual else o

