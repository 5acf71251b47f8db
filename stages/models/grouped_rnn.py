"""GRU and LSTM layers over M members at once: batched weights (M, ...), hand-written BPTT.

Each member has nn.GRU / nn.LSTM's own weight layout (gates r, z, n or i, f, g, o; zero initial
state), so member i's slice is that layer's weight_ih_l*, weight_hh_l*, bias_ih_l*, bias_hh_l*.
The time loop runs a handful of batched ops per step forward and backward (the gate derivatives
that do not depend on the recurrence are computed for every step at once beforehand), so M
members cost about what one costs: on CPU these layers are bound by per-op overhead, not by
arithmetic. Storage is time-major (T, M, B, .) so each step's slice is contiguous.
"""

from __future__ import annotations

from typing import Any

import torch


def _inputs(x: torch.Tensor, w_ih: torch.Tensor, b_ih: torch.Tensor) -> torch.Tensor:
    """Return x @ W_ih^T + b_ih for every step at once, time-major (T, M, B, G*H)."""
    m, b, t, i = x.shape
    gi = torch.baddbmm(b_ih.unsqueeze(1), x.reshape(m, b * t, i), w_ih.transpose(1, 2))
    return gi.view(m, b, t, -1).permute(2, 0, 1, 3).contiguous()


def _weight_grads(dpre: torch.Tensor, dgi: torch.Tensor, x: torch.Tensor, h_prev: torch.Tensor,
                  w_ih: torch.Tensor, need_x: bool) -> tuple[torch.Tensor | None, ...]:
    """Return dx, dW_ih, dW_hh, db_ih, db_hh from the per-step gate gradients (T, M, B, G*H)."""
    t, m, b, g = dpre.shape
    i = x.shape[-1]
    dpre_m = dpre.permute(1, 0, 2, 3).reshape(m, t * b, g)
    hp = h_prev.permute(1, 0, 2, 3).reshape(m, t * b, -1)
    d_w_hh = torch.bmm(dpre_m.transpose(1, 2), hp)
    dgi_m = dgi.permute(1, 2, 0, 3).reshape(m, b * t, g)  # (M, B*T, G*H), x's row order
    d_w_ih = torch.bmm(dgi_m.transpose(1, 2), x.reshape(m, b * t, i))
    dx = torch.bmm(dgi_m, w_ih).view(m, b, t, i) if need_x else None
    return dx, d_w_ih, d_w_hh, dgi_m.sum(dim=1), dpre_m.sum(dim=1)


class GroupedGRU(torch.autograd.Function):
    """One GRU layer per member: x (M, B, T, I) -> hidden states (M, B, T, H)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor,
                b_ih: torch.Tensor, b_hh: torch.Tensor) -> torch.Tensor:
        m, b, t, _ = x.shape
        h_size = w_hh.shape[-1]
        gi = _inputs(x, w_ih, b_ih)  # (T, M, B, 3H)
        w_t, bias = w_hh.transpose(1, 2).contiguous(), b_hh.unsqueeze(1)
        gh = x.new_empty(t, m, b, 3 * h_size)
        rz = x.new_empty(t, m, b, 2 * h_size)
        n = x.new_empty(t, m, b, h_size)
        out = x.new_empty(t + 1, m, b, h_size)  # out[0]: the zero initial state
        out[0].zero_()
        h2 = 2 * h_size
        steps = zip(out[:-1].unbind(0), out[1:].unbind(0), gh.unbind(0), gh[..., :h2].unbind(0),
                    gh[..., h2:].unbind(0), gi[..., :h2].unbind(0), gi[..., h2:].unbind(0),
                    rz.unbind(0), rz[..., :h_size].unbind(0), rz[..., h_size:].unbind(0),
                    n.unbind(0), strict=True)
        for h, h_new, gh_s, gh_rz, gh_n, gi_rz, gi_n, rz_s, r, z, n_s in steps:
            torch.baddbmm(bias, h, w_t, out=gh_s)
            torch.sigmoid(gi_rz + gh_rz, out=rz_s)
            torch.tanh(torch.addcmul(gi_n, r, gh_n), out=n_s)
            torch.lerp(n_s, h, z, out=h_new)  # n + z (h - n)
        ctx.save_for_backward(x, w_ih, w_hh, gh, rz, n, out)
        return out[1:].permute(1, 2, 0, 3).contiguous()

    @staticmethod
    def backward(ctx: Any, dout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, w_ih, w_hh, gh, rz, n, out = ctx.saved_tensors
        t, m, b, h_size = n.shape
        h_prev = out[:-1]
        r, z = rz[..., :h_size], rz[..., h_size:]
        a = (1 - z) * (1 - n * n)  # d(pre-activation of n) per d(h)
        k = torch.cat([a * gh[..., 2 * h_size:] * r * (1 - r), (h_prev - n) * z * (1 - z),
                       a * r], dim=-1).view(t, m, b, 3, h_size)  # d(gh) per d(h)
        dout_t = dout.permute(2, 0, 1, 3)
        dh = x.new_empty(t, m, b, h_size)
        dgh = x.new_empty(t, m, b, 3 * h_size)
        carry = torch.zeros_like(dh[0])
        steps = zip(dout_t.unbind(0), dh.unbind(0), dgh.view(t, m, b, 3, h_size).unbind(0),
                    dgh.unbind(0), k.unbind(0), z.unbind(0), strict=True)
        for d_out, dh_s, dgh_v, dgh_s, k_s, z_s in reversed(list(steps)):
            torch.add(d_out, carry, out=dh_s)
            torch.mul(dh_s.unsqueeze(-2), k_s, out=dgh_v)
            carry = torch.baddbmm(dh_s * z_s, dgh_s, w_hh)
        dgi = torch.cat([dgh[..., : 2 * h_size], dh * a], dim=-1)
        return _weight_grads(dgh, dgi, x, h_prev, w_ih, ctx.needs_input_grad[0])


class GroupedLSTM(torch.autograd.Function):
    """One LSTM layer per member: x (M, B, T, I) -> hidden states (M, B, T, H)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor,
                b_ih: torch.Tensor, b_hh: torch.Tensor) -> torch.Tensor:
        m, b, t, _ = x.shape
        hs = w_hh.shape[-1]
        gib = _inputs(x, w_ih, b_ih).add_(b_hh.unsqueeze(1))  # (T, M, B, 4H), both biases
        w_t = w_hh.transpose(1, 2).contiguous()
        act = x.new_empty(t, m, b, 4 * hs)  # sigmoid(i, f), tanh(g), sigmoid(o)
        c = x.new_empty(t + 1, m, b, hs)
        tc = x.new_empty(t, m, b, hs)
        out = x.new_empty(t + 1, m, b, hs)
        c[0].zero_()
        out[0].zero_()
        gates = [act[..., k * hs: (k + 1) * hs].unbind(0) for k in range(4)]
        steps = zip(gib.unbind(0), out[:-1].unbind(0), out[1:].unbind(0), act.unbind(0), *gates,
                    c[:-1].unbind(0), c[1:].unbind(0), tc.unbind(0), strict=True)
        for gib_s, h, h_new, act_s, i, f, g, o, c_s, c_new, tc_s in steps:
            pre = torch.baddbmm(gib_s, h, w_t)
            torch.sigmoid(pre, out=act_s)
            torch.tanh(pre[..., 2 * hs: 3 * hs], out=g)
            torch.addcmul(f * c_s, i, g, out=c_new)
            torch.tanh(c_new, out=tc_s)
            torch.mul(o, tc_s, out=h_new)
        ctx.save_for_backward(x, w_ih, w_hh, act, c, tc, out)
        return out[1:].permute(1, 2, 0, 3).contiguous()

    @staticmethod
    def backward(ctx: Any, dout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, w_ih, w_hh, act, c, tc, out = ctx.saved_tensors
        t, m, b, hs = tc.shape
        i, f, g, o = (act[..., k * hs: (k + 1) * hs] for k in range(4))
        a_o = o * (1 - tc * tc)  # d(c) per d(h)
        k3 = torch.cat([g * i * (1 - i), c[:-1] * f * (1 - f), i * (1 - g * g)],
                       dim=-1).view(t, m, b, 3, hs)  # d(pre i, f, g) per d(c)
        k_o = tc * o * (1 - o)  # d(pre o) per d(h)
        dout_t = dout.permute(2, 0, 1, 3)
        dpre = x.new_empty(t, m, b, 4 * hs)
        carry_h = torch.zeros_like(tc[0])
        carry_c = torch.zeros_like(tc[0])
        steps = zip(dout_t.unbind(0), a_o.unbind(0), k3.unbind(0), k_o.unbind(0),
                    dpre.unbind(0), dpre[..., : 3 * hs].view(t, m, b, 3, hs).unbind(0),
                    dpre[..., 3 * hs:].unbind(0), f.unbind(0), strict=True)
        for d_out, a_s, k3_s, ko_s, dpre_s, d_ifg, d_o, f_s in reversed(list(steps)):
            dh = d_out + carry_h
            dc = torch.addcmul(carry_c, dh, a_s)
            torch.mul(dc.unsqueeze(-2), k3_s, out=d_ifg)
            torch.mul(dh, ko_s, out=d_o)
            carry_h = torch.bmm(dpre_s, w_hh)
            carry_c = dc * f_s
        grads = _weight_grads(dpre, dpre, x, out[:-1], w_ih, ctx.needs_input_grad[0])
        return grads[0], grads[1], grads[2], grads[3], grads[4]


def grouped_rnn(cell: str, x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor,
                b_ih: torch.Tensor, b_hh: torch.Tensor) -> torch.Tensor:
    """Run one `cell` ('gru' or 'lstm') layer of every member over x (M, B, T, I)."""
    fn = GroupedGRU if cell == "gru" else GroupedLSTM
    out: torch.Tensor = fn.apply(x, w_ih, w_hh, b_ih, b_hh)
    return out
