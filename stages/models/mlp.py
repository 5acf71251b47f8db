"""The thesis's end-point MLPs: a plain MLP for inference, a stacked ensemble for training many."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import torch
from torch import nn

from stages.core.params import at_least, choice, fraction, positive

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


@dataclass(frozen=True)
class MLPConfig:
    """One reach MLP (thesis 4.2): layer widths, activation and its Adam/MSE training."""

    hidden: tuple[int, ...] = at_least(1)  # hidden layer widths; the 3-wide output layer is added
    lr: float = positive()  # Adam learning rate
    epochs: int = at_least(1)  # full passes over the training set (thesis: 1500)
    activation: str = choice("tanh", "relu")  # tanh (thesis's final choice) or relu
    batch_size: int = at_least(0, default=0)  # 0: full batch (one Adam step per epoch)
    patience: int = at_least(0, default=0)  # early stopping on validation loss; 0: off
    standardize: bool = True  # z-score inputs and labels with training-set statistics
    val_fraction: float = fraction(0.0, lt=1)  # share of training trials held out for validation
    relative: bool = False  # predict an offset from an anchor point in the input (see reach.anchor)


def _check_activation(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        from stages.core.errors import ParamsError

        raise ParamsError(f"activation '{name}' unknown; choose one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class MLP(nn.Module):
    """A tanh MLP with its own input/label standardization buffers (SI units in and out)."""

    x_mean: torch.Tensor
    x_std: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, n_in: int, hidden: tuple[int, ...], n_out: int = 3, activation: str = "tanh",
                 anchor: int = -1, center: bool = False):
        super().__init__()
        act = _check_activation(activation)
        self.anchor = anchor  # first column of a 3-vector the output is an offset from; -1: none
        self.center = center  # also express every input 3-vector relative to the anchor
        sizes = (n_in, *hidden, n_out)
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(itertools.pairwise(sizes)):
            layers.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(act())
        self.net = nn.Sequential(*layers)
        self.register_buffer("x_mean", torch.zeros(n_in))
        self.register_buffer("x_std", torch.ones(n_in))
        self.register_buffer("y_mean", torch.zeros(n_out))
        self.register_buffer("y_std", torch.ones(n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map raw features (B, n_in) to predictions (B, n_out) in label units (metres)."""
        x, base = anchored(x, self.anchor, self.center)
        z = self.net((x - self.x_mean) / self.x_std)
        return z * self.y_std + self.y_mean + base


def anchored(x: torch.Tensor, anchor: int, center: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Return inputs (re-expressed relative to the anchor when center) and the anchor (.., 3)."""
    if anchor < 0:
        return x, torch.zeros((), dtype=x.dtype, device=x.device)
    base = x[..., anchor : anchor + 3]
    if center:
        reps = x.shape[-1] // 3
        x = x - base.repeat(*([1] * (x.dim() - 1)), reps)
    return x, base


class StackedMLP(nn.Module):
    """M independent MLPs trained at once with batched matmuls; member i equals an MLP exactly."""

    x_mean: torch.Tensor
    x_std: torch.Tensor
    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(
        self,
        members: int,
        n_in: int,
        hidden: tuple[int, ...],
        n_out: int = 3,
        activation: str = "tanh",
        generator: torch.Generator | None = None,
        anchor: int = -1,
        center: bool = False,
        seeds: list[int] | None = None,
    ):
        super().__init__()
        self.anchor, self.center = anchor, center
        self.act = _check_activation(activation)()
        self.sizes = (n_in, *hidden, n_out)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        # member i draws from its own generator when seeds are given, so its initial weights do
        # not depend on which other members share the stack
        gens = ([torch.Generator().manual_seed(s) for s in seeds] if seeds is not None
                else [generator] * members)
        pairs = list(zip(self.sizes[:-1], self.sizes[1:], strict=True))
        ws: list[list[torch.Tensor]] = [[] for _ in pairs]
        cs: list[list[torch.Tensor]] = [[] for _ in pairs]
        for g in gens:
            for k, (a, b) in enumerate(pairs):
                bound = 1.0 / math.sqrt(a)  # nn.Linear's default initialisation range
                ws[k].append((torch.rand(a, b, generator=g) * 2 - 1) * bound)
                cs[k].append((torch.rand(1, b, generator=g) * 2 - 1) * bound)
        for w, c in zip(ws, cs, strict=True):
            self.weights.append(nn.Parameter(torch.stack(w)))
            self.biases.append(nn.Parameter(torch.stack(c)))
        self.register_buffer("x_mean", torch.zeros(members, 1, n_in))
        self.register_buffer("x_std", torch.ones(members, 1, n_in))
        self.register_buffer("y_mean", torch.zeros(members, 1, n_out))
        self.register_buffer("y_std", torch.ones(members, 1, n_out))

    def forward_z(self, x: torch.Tensor) -> torch.Tensor:
        """Map raw features (M, B, n_in) to standardized offsets from the anchor (M, B, n_out)."""
        return self.net_z(self.inputs_z(x))

    def inputs_z(self, x: torch.Tensor) -> torch.Tensor:
        """Return the network input (M, B, n_in): anchored, z-scored features (fixed in fits)."""
        return (anchored(x, self.anchor, self.center)[0] - self.x_mean) / self.x_std

    def net_z(self, h: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        """Map z-scored inputs (M, B, n_in) to standardized outputs (M, B, n_out).

        members: the indices of the L members h holds (L, B, n_in); None: all M.
        """
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if members is not None:
                w, b = w[members], b[members]
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = self.act(h)
        return h

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map raw features (M, B, n_in) to predictions (M, B, n_out) in label units."""
        base = anchored(x, self.anchor, self.center)[1]
        return self.forward_z(x) * self.y_std + self.y_mean + base

    def targets(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Return what the network fits before standardization: labels minus the anchor."""
        return y - anchored(x, self.anchor, self.center)[1]

    def set_standardization(self, x: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> None:
        """Fit per-member z-score statistics on the masked rows of x (M,B,in) and y (M,B,out)."""
        y = self.targets(x, y)
        x = anchored(x, self.anchor, self.center)[0]
        w = mask.unsqueeze(-1).to(x.dtype)
        n = w.sum(dim=1, keepdim=True).clamp_min(1.0)
        for data, mean_buf, std_buf in ((x, self.x_mean, self.x_std), (y, self.y_mean, self.y_std)):
            mean = (data * w).sum(dim=1, keepdim=True) / n
            var = (((data - mean) ** 2) * w).sum(dim=1, keepdim=True) / n
            mean_buf.copy_(mean)
            std_buf.copy_(var.sqrt().clamp_min(1e-6))

    def member(self, i: int, activation: str = "tanh") -> MLP:
        """Return member i as a plain MLP with identical weights and standardization."""
        n_in, *hidden, n_out = self.sizes
        mlp = MLP(n_in, tuple(hidden), n_out, activation, self.anchor, self.center)
        linears = [m for m in mlp.net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for lin, w, b in zip(linears, self.weights, self.biases, strict=True):
                lin.weight.copy_(w[i].T)
                lin.bias.copy_(b[i, 0])
            mlp.x_mean.copy_(self.x_mean[i, 0])
            mlp.x_std.copy_(self.x_std[i, 0])
            mlp.y_mean.copy_(self.y_mean[i, 0])
            mlp.y_std.copy_(self.y_std[i, 0])
        return mlp
