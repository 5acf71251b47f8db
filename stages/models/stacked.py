"""Train M independent members at once: each keeps its own seed, rows, Adam state and early stop.

The members' parameters are stacked along a leading axis (M, ...), so one forward/backward of the
summed per-member losses gives every member its own gradient. Per member, the loop does what
`loop.fit` does for one model alone: its own shuffling generator, its own number of rows (padding
rows carry zero weight, hence zero gradient), its own Adam step count, its own patience. A member
that has no batch left in an epoch, or has stopped, is not stepped at all (Adam's moments and step
stay as they were), so no member's result depends on which others share its stack.

With `compact`, the loss and scores are computed for the members still training only: the
callbacks take a third argument, the live members' indices (None: all of them), and return one
value per member given. A stack with early stopping then costs what its members' own epochs cost,
not M times the longest member's (stages.models.reach: 60 members stopping at 100-500 epochs).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import torch
from torch import nn

from stages.models.loop import FitSpec, History, bump_versions

# loss_fn(idx, valid) -> per-member mean losses (M,) over the rows idx (M, b) where valid (M, b);
# idx None: every (padded) row of every member, valid None: the members' own row masks.
# With compact: loss_fn(idx, valid, live) -> (L,) for the L members `live` (None: all M), idx and
# valid then (L, b).
StackedLossFn = Callable[..., torch.Tensor]
# eval_fn() -> per-member losses (M,) on a held-out set (under no_grad); compact: eval_fn(live)
StackedEvalFn = Callable[..., torch.Tensor]


class StackedAdam:
    """Adam (torch.optim.Adam(fused=True) arithmetic, L2 weight decay) over (M, ...) params.

    One fused kernel call steps every active member's slices (M x params tensors in its lists),
    each slice with its own step count: a member's update is the same bits whether it is stepped
    alone or in a stack, and an inactive member's params, moments and step are not touched.
    """

    def __init__(self, params: list[nn.Parameter], members: int, lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0):
        self.params = params
        self.lr, self.betas, self.eps, self.weight_decay = lr, betas, eps, weight_decay
        self.steps = [0] * members  # Adam steps taken by each member
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]
        # the fused kernel reads each slice's step from a float tensor on the params' device
        dev = params[0].device if params else torch.device("cpu")
        self._step_t = [torch.zeros((), device=dev) for _ in range(members)]
        with torch.no_grad():  # per-member views into the stacked storage, made once
            self._views = [(p.unbind(0), m.unbind(0), v.unbind(0))
                           for p, m, v in zip(params, self.exp_avg, self.exp_avg_sq, strict=True)]

    @torch.no_grad()
    def step(self, active: list[bool]) -> None:
        """Step the active members; the others keep their params, moments and step count."""
        on = [i for i, a in enumerate(active) if a]
        if not on:
            return
        for i in on:
            self.steps[i] += 1
            self._step_t[i].fill_(self.steps[i])
        ps: list[torch.Tensor] = []
        gs: list[torch.Tensor] = []
        ms: list[torch.Tensor] = []
        vs: list[torch.Tensor] = []
        ss: list[torch.Tensor] = []
        for p, (pv, mv, vv) in zip(self.params, self._views, strict=True):
            if p.grad is None:
                continue
            gv = p.grad.unbind(0)
            for i in on:
                ps.append(pv[i])
                gs.append(gv[i])
                ms.append(mv[i])
                vs.append(vv[i])
                ss.append(self._step_t[i])
        if ps:
            torch._fused_adam_(ps, gs, ms, vs, [], ss, lr=self.lr, beta1=self.betas[0],
                               beta2=self.betas[1], weight_decay=self.weight_decay, eps=self.eps,
                               amsgrad=False, maximize=False)
            bump_versions(self.params)


def _batches(n_rows: list[int], bs: int, gens: list[torch.Generator]
             ) -> tuple[torch.Tensor, torch.Tensor, int, int] | None:
    """Return one epoch's row order (M, S*b), its validity, the steps S and the batch width b.

    None: every member takes its rows in one full batch (no shuffle), as loop.fit does.
    """
    if bs <= 0 or bs >= max(n_rows):
        return None
    steps = max(math.ceil(n / bs) for n in n_rows)
    order = torch.zeros(len(n_rows), steps * bs, dtype=torch.long)
    valid = torch.zeros(len(n_rows), steps * bs, dtype=torch.bool)
    for i, (n, g) in enumerate(zip(n_rows, gens, strict=True)):
        # a member with no more than bs rows takes them in order, as loop.fit does
        order[i, :n] = torch.arange(n) if bs >= n else torch.randperm(n, generator=g)
        valid[i, :n] = True
    return order, valid, steps, bs


def fit_stacked(model: nn.Module, n_rows: list[int], loss_fn: StackedLossFn, spec: FitSpec, *,
                seeds: list[int], val_fn: StackedEvalFn | None = None,
                monitor_fn: StackedEvalFn | None = None, label: str = "model",
                progress_s: float = 30.0, compact: bool = False) -> History:
    """Train the M stacked members of `model` in place (each as loop.fit would alone).

    Every parameter of `model` has the member axis first. Member i shuffles with a generator
    seeded by seeds[i]; with patience, each member stops on its own and gets its best weights back.
    A member whose validation loss is NaN (no validation rows) trains every epoch, keeps its last.
    Returns a History with one column per member (a stopped member's last values repeat) and
    the per-member epochs_each / best_each. With `compact`, the callbacks see the live members
    only (module docstring).
    """
    members = len(n_rows)
    params = [p for p in model.parameters() if p.requires_grad]
    if any(p.shape[0] != members for p in params):
        raise ValueError(f"every parameter needs a leading member axis of {members}")
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    opt = StackedAdam(params, members, spec.lr, weight_decay=spec.weight_decay)
    n = torch.tensor(n_rows, dtype=torch.float32)
    hist = History(epochs_each=[0] * members, best_each=[-1] * members)
    best = [float("inf")] * members
    since = [0] * members
    live = [True] * members  # not stopped early
    snap = [p.detach().clone() for p in params] if spec.patience > 0 and val_fn else None
    t0 = last = time.perf_counter()
    for epoch in range(spec.epochs):
        model.train()
        plan = _batches(n_rows, spec.batch_size, gens)
        sel = _live_index(live) if compact else None
        extra: tuple[torch.Tensor | None, ...] = (sel,) if compact else ()
        if plan is None:
            for p in params:
                p.grad = None
            losses = _spread(loss_fn(None, None, *extra), sel, members)  # (M,)
            losses.sum().backward()
            opt.step(live)
            epoch_loss = losses.detach()  # one batch: its mean is the epoch's
        else:
            order, valid, steps, b = plan
            total = torch.zeros(members)
            for s in range(steps):
                idx, ok = order[:, s * b:(s + 1) * b], valid[:, s * b:(s + 1) * b]
                for p in params:
                    p.grad = None
                rows = (idx, ok) if sel is None else (idx[sel], ok[sel])  # the live members'
                losses = _spread(loss_fn(*rows, *extra), sel, members)  # (M,) own-row means
                losses.sum().backward()
                opt.step([a and bool(o) for a, o in zip(live, ok[:, 0].tolist(), strict=True)])
                total += losses.detach() * ok.sum(dim=1)
            epoch_loss = total / n
        tr = epoch_loss.tolist()
        hist.train.append(_hold(hist.train, tr, live))
        if monitor_fn is not None:
            hist.monitor.append(_hold(hist.monitor, _evaluate(model, monitor_fn, extra, members),
                                      live))
        for i in range(members):
            if live[i]:
                hist.epochs_each[i] = epoch + 1
        hist.epochs_run = epoch + 1
        if val_fn is not None:
            v = _hold(hist.val, _evaluate(model, val_fn, extra, members), live)
            hist.val.append(v)
            better = [live[i] and v[i] < best[i] for i in range(members)]
            for i in range(members):
                if not live[i]:
                    continue
                if better[i]:
                    best[i], since[i], hist.best_each[i] = v[i], 0, epoch
                elif not math.isnan(v[i]):  # NaN: a member without validation rows never stops
                    since[i] += 1
            if snap is not None and any(better):
                pick = torch.tensor(better)
                with torch.no_grad():
                    for p, s_ in zip(params, snap, strict=True):
                        s_[pick] = p[pick]
            if spec.patience > 0:
                live = [a and since[i] < spec.patience for i, a in enumerate(live)]
                if not any(live):
                    break
        if progress_s > 0 and time.perf_counter() - last > progress_s:
            _progress(label, epoch, spec.epochs, hist, live, t0)
            last = time.perf_counter()
    if snap is not None:  # as loop.fit: back to the best epoch (never better: keep the last)
        got = torch.tensor([b >= 0 for b in hist.best_each])
        with torch.no_grad():
            for p, s_ in zip(params, snap, strict=True):
                p[got] = s_[got]
    if val_fn is None:
        hist.best_each = [e - 1 for e in hist.epochs_each]
    else:  # a member that was never scored (no validation rows) keeps its last epoch
        hist.best_each = [e - 1 if b < 0 else b for b, e in zip(hist.best_each, hist.epochs_each,
                                                                strict=True)]
    hist.best_epoch = max(hist.best_each)
    hist.seconds = time.perf_counter() - t0
    if progress_s > 0:
        _progress(label, hist.epochs_run - 1, spec.epochs, hist, live, t0)
    return hist


def _hold(rows: list[list[float]], new: list[float], live: list[bool]) -> list[float]:
    """Keep a stopped member's last value, so each column reads as that member trained alone."""
    if not rows:
        return new
    return [v if a else old for v, old, a in zip(new, rows[-1], live, strict=True)]


@torch.no_grad()
def _evaluate(model: nn.Module, fn: StackedEvalFn, extra: tuple[torch.Tensor | None, ...],
              members: int) -> list[float]:
    model.eval()
    sel = extra[0] if extra else None
    out = _spread(fn(*extra).detach().cpu(), sel, members).tolist()
    model.train()
    return out


def _live_index(live: list[bool]) -> torch.Tensor | None:
    """Return the indices of the live members, or None when every member is live."""
    if all(live):
        return None
    return torch.tensor([i for i, a in enumerate(live) if a], dtype=torch.long)


def _spread(values: torch.Tensor, sel: torch.Tensor | None, members: int) -> torch.Tensor:
    """Lay the live members' values (L,) out over all M (zero for the others, which are held)."""
    if sel is None:
        return values
    return values.new_zeros(members).index_put((sel.to(values.device),), values)


def _progress(label: str, epoch: int, epochs: int, hist: History, live: list[bool],
              t0: float) -> None:
    va = f" val {sum(hist.val[-1]):.5g}" if hist.val else ""
    print(f"[{label}] epoch {epoch + 1}/{epochs} train {sum(hist.train[-1]):.5g}{va} "
          f"members training {sum(live)}/{len(live)} ({time.perf_counter() - t0:.0f} s)",
          file=sys.stderr, flush=True)


def member_history(h: History, i: int) -> History:
    """Return member i's own History from a stacked one: its columns, cut where it stopped."""
    ran = h.epochs_each[i] if h.epochs_each else h.epochs_run
    best = h.best_each[i] if h.best_each else h.best_epoch
    return History(train=[[r[i]] for r in h.train[:ran]], val=[[r[i]] for r in h.val[:ran]],
                   monitor=[[r[i]] for r in h.monitor[:ran]], best_epoch=best, epochs_run=ran,
                   seconds=h.seconds)
