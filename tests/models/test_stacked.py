"""Stacked training: a member's weights depend on its own seed, rows and stop, not on its stack."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from stages.models.loop import FitSpec, fit
from stages.models.mlp import MLP, MLPConfig, StackedMLP
from stages.models.reach import _masked_mse, _pad, fit_mlps, stable_seed
from stages.models.stacked import StackedAdam, fit_stacked

CPU = torch.device("cpu")
# minibatches of uneven counts per member, a validation share and patience: the hard case
UNEVEN = MLPConfig(hidden=(8, 6), lr=0.01, epochs=40, batch_size=8, patience=3,
                   val_fraction=0.25)
FULL = MLPConfig(hidden=(8, 6), lr=0.01, epochs=40)


def _data(members: int = 5) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Return members with 17, 22, ... rows: y = 2 x[:, :3] (+ pure noise for member 0)."""
    rng = np.random.default_rng(0)
    xs = [rng.normal(size=(17 + 5 * i, 4)) for i in range(members)]
    ys = [x[:, :3] * 2.0 for x in xs]
    ys[0] = rng.normal(size=ys[0].shape) * 3.0  # nothing to learn: validation soon gets worse
    return xs, ys


def _weights(mlps: list[MLP]) -> list[torch.Tensor]:
    return [torch.cat([v.flatten() for v in m.state_dict().values()]) for m in mlps]


# the reach MLPs' own case: full batch with early stopping (stopped members leave the stack)
FULL_PATIENCE = MLPConfig(hidden=(8, 6), lr=0.01, epochs=60, patience=3, val_fraction=0.3)


@pytest.mark.parametrize("cfg", [FULL, UNEVEN, FULL_PATIENCE],
                         ids=["full-batch", "minibatch-patience", "full-batch-patience"])
def test_grouping_gives_the_same_weights(cfg: MLPConfig) -> None:
    xs, ys = _data()
    runs = {g: fit_mlps(xs, ys, cfg, seed=2, device=CPU, label="t", progress_s=0, group=g)
            for g in (1, 2, 0)}  # one member a stack, two, all five
    ref = _weights(runs[0][0])
    for g in (1, 2):
        for i, (a, b) in enumerate(zip(_weights(runs[g][0]), ref, strict=True)):
            # float32 ulps: a batched matmul's grouping rounds differently (up to 5e-7 seen)
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6, msg=f"group {g} member {i}")
        assert runs[g][1].epochs_each == runs[0][1].epochs_each
        np.testing.assert_allclose(runs[g][1].train, runs[0][1].train, rtol=1e-5, atol=1e-7)
    assert not torch.allclose(ref[1], ref[2])  # members are distinct


def test_one_members_early_stop_leaves_the_others_alone() -> None:
    xs, ys = _data()
    stacked, hist = fit_mlps(xs, ys, UNEVEN, seed=2, device=CPU, label="t", progress_s=0)
    assert hist.epochs_each[0] == min(hist.epochs_each) < 20  # the noise member stops first ...
    assert hist.epochs_each[0] == hist.best_each[0] + 1 + UNEVEN.patience
    assert UNEVEN.epochs in hist.epochs_each  # ... one ran every epoch, the others in between
    assert len(set(hist.epochs_each)) >= 4
    for i in range(len(xs)):
        alone, ran = _solo(xs[i], ys[i], UNEVEN, stable_seed(2, "member", i))
        assert ran == hist.epochs_each[i]
        torch.testing.assert_close(_weights([stacked[i]])[0], _weights([alone])[0],
                                   rtol=1e-5, atol=1e-7, msg=f"member {i}")


def _solo(x: np.ndarray, y: np.ndarray, cfg: MLPConfig, seed: int) -> tuple[MLP, int]:
    """Train one member with the sequential loop.fit (its validation split as fit_mlps draws it)."""
    n_val = round(cfg.val_fraction * len(x))
    perm = np.random.default_rng(seed).permutation(len(x))
    va, tr = np.sort(perm[:n_val]), np.sort(perm[n_val:])
    tx, tm = _pad([x[tr]])
    ty, _ = _pad([y[tr]])
    vx, vm = _pad([x[va]])
    vy, _ = _pad([y[va]])
    model = StackedMLP(1, x.shape[1], cfg.hidden, 3, cfg.activation, seeds=[seed])
    model.set_standardization(tx, ty, tm)
    tz = (model.targets(tx, ty) - model.y_mean) / model.y_std
    vz = (model.targets(vx, vy) - model.y_mean) / model.y_std
    hist = fit(model, len(tr), lambda m, idx: _masked_mse(m.forward_z(tx[:, idx]), tz[:, idx],
                                                   tm[:, idx]),
        FitSpec(cfg.epochs, cfg.lr, cfg.batch_size, cfg.patience), seed=seed,
        val_fn=lambda m: _masked_mse(m.forward_z(vx), vz, vm), progress_s=0)
    return model.member(0, cfg.activation), hist.epochs_run


def test_a_stack_of_one_is_the_sequential_loop_bit_for_bit() -> None:
    xs, ys = _data(1)
    seed = stable_seed(2, "member", 0)
    got = fit_mlps(xs, ys, UNEVEN, seed=2, device=CPU, label="t", progress_s=0)[0][0]
    assert torch.equal(_weights([got])[0], _weights([_solo(xs[0], ys[0], UNEVEN, seed)[0]])[0])


def test_padding_rows_contribute_zero_gradient() -> None:
    xs, ys = _data(2)  # 17 and 22 rows: member 0 has 5 padding rows
    grads = []
    for fill in (0.0, 1e3):
        x, m = _pad(xs)
        y, _ = _pad(ys)
        x[~m], y[~m] = fill, -fill
        model = StackedMLP(2, 4, (8, 6), seeds=[1, 2])
        model.set_standardization(x, y, m)
        _masked_mse(model.forward_z(x), y, m).sum().backward()
        grads.append([p.grad.clone() for p in model.parameters()])
    for a, b in zip(*grads, strict=True):
        assert torch.equal(a, b)
    alone = StackedMLP(1, 4, (8, 6), seeds=[1])  # member 0 without the stack and padding
    x0, m0 = _pad(xs[:1])
    y0, _ = _pad(ys[:1])
    alone.set_standardization(x0, y0, m0)  # member 0's own statistics, as in the stack
    _masked_mse(alone.forward_z(x0), y0, m0).sum().backward()
    for g_stack, p in zip(grads[0], alone.parameters(), strict=True):
        torch.testing.assert_close(g_stack[0], p.grad[0], rtol=1e-5, atol=1e-7)


def test_seeds_per_member_and_same_bytes_twice() -> None:
    a = StackedMLP(3, 4, (8,), seeds=[7, 8, 9])
    b = StackedMLP(1, 4, (8,), seeds=[8])
    for wa, wb in zip(a.weights, b.weights, strict=True):
        assert torch.equal(wa[1], wb[0])  # member 1's start depends on its seed only
    xs, ys = _data(3)
    one = _weights(fit_mlps(xs, ys, UNEVEN, seed=4, device=CPU, label="t", progress_s=0)[0])
    two = _weights(fit_mlps(xs, ys, UNEVEN, seed=4, device=CPU, label="t", progress_s=0)[0])
    other = _weights(fit_mlps(xs, ys, UNEVEN, seed=5, device=CPU, label="t", progress_s=0)[0])
    assert all(torch.equal(p, q) for p, q in zip(one, two, strict=True))
    assert not any(torch.equal(p, q) for p, q in zip(one, other, strict=True))


def test_an_inactive_member_is_not_stepped() -> None:
    p = torch.nn.Parameter(torch.ones(2, 3))
    opt = StackedAdam([p], 2, lr=0.1)
    p.grad = torch.ones(2, 3)
    opt.step([True, True])
    before = p[1].detach().clone(), opt.exp_avg[0][1].clone(), opt.exp_avg_sq[0][1].clone()
    p.grad = torch.full((2, 3), 5.0)
    opt.step([True, False])
    assert opt.steps == [2, 1]
    assert torch.equal(p[1], before[0])
    assert torch.equal(opt.exp_avg[0][1], before[1])
    assert torch.equal(opt.exp_avg_sq[0][1], before[2])
    assert not torch.equal(p[0], p[1])
    # the lagging member's next step is its second: the same update member 0 got at step 2
    ref = torch.nn.Parameter(torch.ones(3))
    adam = torch.optim.Adam([ref], lr=0.1, fused=True)
    for g in (1.0, 5.0):
        ref.grad = torch.full((3,), g)
        adam.step()
    p.grad = torch.full((2, 3), 5.0)
    opt.step([False, True])
    torch.testing.assert_close(p[1], ref, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(p[0], ref, rtol=1e-6, atol=1e-7)


def test_fit_stacked_refuses_params_without_the_member_axis() -> None:
    model = torch.nn.Linear(3, 2)
    with pytest.raises(ValueError, match="leading member axis"):
        fit_stacked(model, [4, 4, 4], lambda i, v: torch.zeros(3), FULL_SPEC, seeds=[0, 1, 2])


FULL_SPEC = FitSpec(epochs=1, lr=0.1)


def test_bench_times_one_member_against_its_stack(tiny_datasets: Path) -> None:
    from stages.bench.training import TRAIN_ORDER, step_times
    from stages.models.registry import MODELS

    assert sorted(TRAIN_ORDER) == sorted(MODELS)  # the benchmark trains every model
    got = step_times(tiny_datasets, "fusion_mlp", epochs=2, stack=3, repeats=1)
    assert got["stack_members"] == 3
    assert got["solo_step_ms"] > 0 and got["stack_step_cpu_ms"] > 0
    assert got["stack_step_per_member_ms"] == pytest.approx(got["stack_step_ms"] / 3, rel=1e-2)


def test_stacked_adam_is_torch_adam_per_member_with_weight_decay() -> None:
    gen = torch.Generator().manual_seed(0)
    start = torch.randn(3, 4, 2, generator=gen)
    grads = [torch.randn(3, 4, 2, generator=gen) for _ in range(5)]
    p = torch.nn.Parameter(start.clone())
    opt = StackedAdam([p], 3, lr=0.05, weight_decay=0.1)
    for g in grads:
        p.grad = g.clone()
        opt.step([True, True, True])
    for i in range(3):
        ref = torch.nn.Parameter(start[i].clone())
        adam = torch.optim.Adam([ref], lr=0.05, weight_decay=0.1, fused=True)
        for g in grads:
            ref.grad = g[i].clone()
            adam.step()
        assert torch.equal(p[i], ref), i  # the same fused kernel per member: bit for bit


def test_a_fold_without_test_trials_gives_train_rows_only() -> None:
    """A leave-one-out fold whose participant kept no reach: no test rows, no crash."""
    import polars as pl
    from model_data import make_reach

    from stages.models import reach as R

    rows = make_reach(n_participants=2, trials=4, n_points=5)
    member = R.Member("lopo", "p9", 1.0, rows, rows.head(0))
    padded = np.ones((1, 3))  # stacked members are padded to at least one row
    out = R.prediction_rows(member, "gaze_mlp", np.zeros((len(rows), 3)), padded)
    assert out["split"].to_list() == ["train"] * len(rows)
    assert isinstance(out, pl.DataFrame) and out["pred_x"].to_list() == [0.0] * len(rows)


@pytest.mark.parametrize("batch_size", [0, 3])
def test_compact_computes_only_live_members_and_changes_no_weight(batch_size: int) -> None:
    """compact=True: the loss sees the live members only, once some have stopped; every member's
    weights, epochs and curves are those of compact=False (which computes all of them)."""
    rng = np.random.default_rng(1)
    x = torch.as_tensor(rng.normal(size=(3, 9, 2)), dtype=torch.float32)
    y = x @ torch.tensor([[1.0], [-2.0]]) + torch.as_tensor(rng.normal(size=(3, 9, 1)) * [[[0.0]],
                                                          [[3.0]], [[0.1]]], dtype=torch.float32)
    vx, vy = x.flip(1), y.flip(1)

    class Stack(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(3, 2, 1))

    seen: list[int] = []

    def run(compact: bool) -> tuple[torch.Tensor, object]:
        model = Stack()

        def mse(live: torch.Tensor | None, xx: torch.Tensor, yy: torch.Tensor,
                idx: torch.Tensor | None = None) -> torch.Tensor:
            w = model.w if live is None else model.w[live]
            if live is not None:
                xx, yy = xx[live], yy[live]
            if idx is not None:
                r = torch.arange(len(xx))[:, None]
                xx, yy = xx[r, idx], yy[r, idx]
            return ((torch.bmm(xx, w) - yy) ** 2).mean(dim=(1, 2))

        def loss(idx: torch.Tensor | None, ok: torch.Tensor | None,
                 live: torch.Tensor | None = None) -> torch.Tensor:
            if compact:
                seen.append(3 if live is None else len(live))
            return mse(live, x, y, idx)

        spec = FitSpec(epochs=80, lr=0.05, batch_size=batch_size, patience=4)
        hist = fit_stacked(model, [9, 9, 9], loss, spec, seeds=[0, 1, 2],
                           val_fn=lambda live=None: mse(live, vx, vy), progress_s=0,
                           compact=compact)
        return model.w.detach().clone(), hist

    w_all, h_all = run(False)
    w_live, h_live = run(True)
    assert len(set(h_all.epochs_each)) > 1  # members stopped at different epochs
    assert min(seen) < 3  # ... and the compact run stopped computing them
    torch.testing.assert_close(w_live, w_all, rtol=1e-6, atol=1e-7)
    assert h_live.epochs_each == h_all.epochs_each and h_live.best_each == h_all.best_each
    np.testing.assert_allclose(h_live.val, h_all.val, rtol=1e-6)


def test_a_member_without_validation_rows_trains_every_epoch_and_keeps_its_last() -> None:
    from stages.models.reach import validation_rows

    assert [validation_rows(n, 0.1) for n in (0, 1, 2, 5, 30)] == [0, 0, 1, 1, 3]
    assert validation_rows(30, 0.0) == 0
    xs, ys = _data(3)
    xs[2], ys[2] = xs[2][:1], ys[2][:1]  # one row: nothing to hold out
    _, hist = fit_mlps(xs, ys, FULL_PATIENCE, seed=2, device=CPU, label="t", progress_s=0)
    assert hist.epochs_each[0] < FULL_PATIENCE.epochs  # the noise member stops early ...
    assert hist.epochs_each[2] == FULL_PATIENCE.epochs  # ... the unscored one never does
    assert hist.best_each[2] == FULL_PATIENCE.epochs - 1
    assert all(np.isnan(row[2]) for row in hist.val)
