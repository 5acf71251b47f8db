"""The one training loop every torch model uses: seeded, deterministic on CPU, early stopping."""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

# loss_fn(model, idx) -> per-member losses (M,) for the items idx; the loop minimises their sum.
LossFn = Callable[[nn.Module, torch.Tensor], torch.Tensor]
# eval_fn(model) -> per-member losses (M,) on a held-out set (no grad, eval mode).
EvalFn = Callable[[nn.Module], torch.Tensor]


@dataclass(frozen=True)
class FitSpec:
    """How to optimise: Adam, epochs, batches, early stopping."""

    epochs: int
    lr: float
    batch_size: int = 0  # 0: one full batch per epoch
    patience: int = 0  # stop after this many epochs without a better val loss; 0: off
    weight_decay: float = 0.0


@dataclass
class History:
    """Per-epoch losses, shape (epochs, members) as nested lists, and where training stopped."""

    train: list[list[float]] = field(default_factory=list)
    val: list[list[float]] = field(default_factory=list)
    monitor: list[list[float]] = field(default_factory=list)  # recorded only; never steers training
    best_epoch: int = -1
    epochs_run: int = 0
    seconds: float = 0.0  # wall clock: for progress lines and reports/perf only, never to_dict()
    epochs_each: list[int] = field(default_factory=list)  # stacked members: epochs each one ran
    best_each: list[int] = field(default_factory=list)  # stacked members: each one's best epoch

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {
            "train": self.train,
            "val": self.val,
            "monitor": self.monitor,
            "best_epoch": self.best_epoch,
            "epochs_run": self.epochs_run,
        }


def bump_versions(params: Sequence[torch.Tensor]) -> None:
    """Mark params as changed: the fused Adam kernel writes in place without bumping their
    version counters, which caches keyed on the version (linear.StableVAR) rely on."""
    for p in params:
        torch.autograd.graph.increment_version(p)


def deterministic(warn_only: bool = False) -> None:
    """Turn on torch's deterministic algorithms, as torch.use_deterministic_algorithms(True).

    The public function also sets TorchInductor's flag, and importing torch._inductor.config for
    that took 1.5 s of every process's start here (main and each worker of every train and
    evaluate stage); nothing here compiles with Inductor, so only the ATen flag is set.
    """
    torch._C._set_deterministic_algorithms(True, warn_only=warn_only)


def setup_torch(threads: int, device: str = "cpu") -> None:
    """Make torch deterministic (bit-exact on CPU; best effort on CUDA) and pin its CPU threads."""
    import os

    cuda = device != "cpu" and torch.cuda.is_available()
    if cuda:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # deterministic cuBLAS
    # on CUDA a few kernels have no deterministic version: warn instead of failing there
    deterministic(warn_only=cuda)
    if threads > 0:
        torch.set_num_threads(threads)


def resolve_device(name: str) -> torch.device:
    """Return the device for 'auto' (cuda when present), 'cpu' or 'cuda'."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _progress(label: str, epoch: int, epochs: int, hist: History, t0: float) -> None:
    tr = sum(hist.train[-1])
    va = f" val {sum(hist.val[-1]):.5g}" if hist.val else ""
    print(
        f"[{label}] epoch {epoch + 1}/{epochs} train {tr:.5g}{va} "
        f"({time.perf_counter() - t0:.0f} s)",
        file=sys.stderr,
        flush=True,
    )


def fit(
    model: nn.Module,
    n_items: int,
    loss_fn: LossFn,
    spec: FitSpec,
    *,
    seed: int,
    val_fn: EvalFn | None = None,
    monitor_fn: EvalFn | None = None,
    label: str = "model",
    progress_s: float = 30.0,
) -> History:
    """Train `model` in place on items 0..n_items-1 and return its loss history.

    Shuffling uses a generator seeded with `seed`; dropout uses the global RNG, seeded here too,
    so the same model, data and spec give the same weights on CPU.
    """
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    # fused: one kernel for every tensor, the arithmetic stacked.StackedAdam uses per member
    params = list(model.parameters())
    opt = torch.optim.Adam(params, lr=spec.lr, weight_decay=spec.weight_decay, fused=True)
    hist = History()
    bs = n_items if spec.batch_size <= 0 else spec.batch_size
    best = float("inf")
    best_state: dict[str, torch.Tensor] | None = None
    since_best = 0
    t0 = last = time.perf_counter()
    full = torch.arange(n_items)
    for epoch in range(spec.epochs):
        model.train()
        order = full if bs >= n_items else torch.randperm(n_items, generator=gen)
        total: torch.Tensor | None = None
        for start in range(0, n_items, bs):
            idx = order[start : start + bs]
            opt.zero_grad(set_to_none=True)
            losses = loss_fn(model, idx)
            losses.sum().backward()
            opt.step()
            bump_versions(params)
            part = losses.detach() * len(idx)
            total = part if total is None else total + part
        assert total is not None, "no training items"
        hist.train.append((total / n_items).cpu().tolist())
        if monitor_fn is not None:
            hist.monitor.append(_evaluate(model, monitor_fn))
        hist.epochs_run = epoch + 1
        if val_fn is not None:
            v = _evaluate(model, val_fn)
            hist.val.append(v)
            if sum(v) < best:
                best, since_best, hist.best_epoch = sum(v), 0, epoch
                if spec.patience > 0:
                    best_state = copy.deepcopy(model.state_dict())
            else:
                since_best += 1
            if spec.patience > 0 and since_best >= spec.patience:
                break
        if progress_s > 0 and time.perf_counter() - last > progress_s:
            _progress(label, epoch, spec.epochs, hist, t0)
            last = time.perf_counter()
    if best_state is not None:
        model.load_state_dict(best_state)
    else:
        hist.best_epoch = hist.epochs_run - 1 if val_fn is None else hist.best_epoch
    hist.seconds = time.perf_counter() - t0
    if progress_s > 0:
        _progress(label, hist.epochs_run - 1, spec.epochs, hist, t0)
    return hist


@torch.no_grad()
def _evaluate(model: nn.Module, fn: EvalFn) -> list[float]:
    model.eval()
    out = fn(model).detach().cpu().tolist()
    model.train()
    return out


def save_checkpoint(path: Path, family: str, config: dict[str, Any], model: nn.Module,
                    extra: dict[str, Any] | None = None) -> Path:
    """Save weights with the family and config that rebuild the model (plain types only)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save({"family": family, "config": config, "state_dict": state, "extra": extra or {}},
               path)
    return path


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint with torch.load(weights_only=True): tensors and plain types only."""
    import pickle

    from stages.core.errors import ReachcastError

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, pickle.UnpicklingError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ReachcastError(f"{path}: cannot load checkpoint ({reason[:200]})") from err
