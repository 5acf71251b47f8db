"""Stacked forecasters: a member's weights depend on its own seed, data and stop, not its stack."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from stages.models.grouped_rnn import grouped_rnn
from stages.models.linear import LinearConfig
from stages.models.motion import stack_cost, stack_groups, train_forecaster, train_settings
from stages.models.registry import build_forecaster, config_dict
from stages.models.rnn import RNNConfig
from stages.models.stacked_forecast import MemberDropout, StackedForecaster
from stages.models.transformer import TransformerConfig

CPU = torch.device("cpu")
F = 24
CFGS = {  # small versions of params.yaml's; the GRU with dropout between layers
    "gru": RNNConfig(hidden=8, layers=2, lr=0.01, epochs=6, dropout=0.2, batch_size=3),
    "lstm": RNNConfig(hidden=8, layers=1, lr=0.01, epochs=6, batch_size=3),
    "var": LinearConfig(lag=2, lr=0.05, epochs=6, batch_size=3, bias=True),
    "stable_var": LinearConfig(lag=2, lr=0.05, epochs=6, batch_size=3),
    "transformer": TransformerConfig(context=4, d_model=8, heads=2, layers=1, lr=0.01, epochs=4,
                                     ff=16, batch_size=3),
}
# Float tolerance on weights after the fits; a member trained on another member's data or
# steps differs by about lr (1e-2).
TOL = (1e-5, 1e-6)


def _seqs(seed: int, n: int, trend: float = 0.0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t = int(rng.integers(8, 16))
        steps = rng.normal(0, 0.01, (t, F)) + trend * np.linspace(0.5, 1.5, F)
        out.append(np.cumsum(steps, axis=0).astype(np.float32))
    return out


def _jobs(n_members: int = 4) -> list[tuple[list[np.ndarray], list[np.ndarray], int, str]]:
    """Members with 4, 7, 10, ... training sequences: different steps per epoch each."""
    return [(_seqs(10 + i, 4 + 3 * i, 0.02), _seqs(50 + i, 3, 0.02), 100 + i, f"t:m{i}")
            for i in range(n_members)]


def _close(family: str, a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], msg: str) -> None:
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        if k.endswith("self_attn.in_proj_bias"):
            # the key bias adds the same score to every key, so softmax cancels it: its true
            # gradient is 0 and Adam turns the float noise it gets into steps of about lr
            d = x.shape[0] // 3
            x, y = torch.cat([x[:d], x[2 * d:]]), torch.cat([y[:d], y[2 * d:]])
        torch.testing.assert_close(x, y, rtol=TOL[0], atol=TOL[1], msg=f"{msg} {k}")


@pytest.mark.parametrize("family", sorted(CFGS))
def test_grouping_members_gives_the_same_weights(family: str) -> None:
    jobs = _jobs()
    runs = {g: train_settings(family, CFGS[family], jobs, device=CPU, workers=1, group=g)
            for g in (1, 2, len(jobs))}  # one member a stack, two, all four
    for g in (1, 2):
        for i, ((sa, ha), (sb, hb)) in enumerate(zip(runs[g], runs[len(jobs)], strict=True)):
            _close(family, sa, sb, f"group {g} member {i}")
            assert ha.epochs_run == hb.epochs_run == CFGS[family].epochs
            np.testing.assert_allclose(ha.val, hb.val, rtol=1e-4, atol=1e-6)
    states = [s for s, _ in runs[len(jobs)]]
    assert not torch.allclose(states[0][next(iter(states[0]))],
                              states[1][next(iter(states[1]))])  # members are distinct


def test_one_members_early_stop_leaves_the_others_alone() -> None:
    jobs = _jobs()
    # member 0 learns a trend its validation data lacks: its validation loss soon gets worse
    jobs[0] = (jobs[0][0], _seqs(99, 3, 0.0), jobs[0][2], jobs[0][3])
    cfg = dataclasses.replace(CFGS["gru"], epochs=40, patience=3)
    stacked = train_settings("gru", cfg, jobs, device=CPU, workers=1, group=len(jobs))
    ran = [h.epochs_run for _, h in stacked]
    assert ran[0] == min(ran) < 20  # the member without the trend stops first ...
    assert ran[0] == stacked[0][1].best_epoch + 1 + cfg.patience
    assert max(ran) > ran[0] + 5  # ... the others keep training
    for i, job in enumerate(jobs):
        (alone, h), = train_settings("gru", cfg, [job], device=CPU, workers=1)
        assert h.epochs_run == ran[i] and h.best_epoch == stacked[i][1].best_epoch
        _close("gru", stacked[i][0], alone, f"member {i}")


@pytest.mark.parametrize("family", ["gru", "lstm", "var", "transformer"])
def test_a_stacked_member_trains_as_the_single_model_loop(family: str) -> None:
    """A stacked member is loop.fit's model: same init, batches, Adam, GRU dropout masks."""
    jobs = _jobs(3)
    got = train_settings(family, CFGS[family], jobs, device=CPU, workers=1, group=3)
    for (tr, va, seed, label), (state, hist) in zip(jobs, got, strict=True):
        torch.manual_seed(seed)
        model = build_forecaster(family, config_dict(CFGS[family]), F)
        ref = train_forecaster(model, CFGS[family], tr, va, seed=seed, device=CPU, label=label,
                               progress_s=0)
        _close(family, state, model.state_dict(), label)
        np.testing.assert_allclose(hist.val, ref.val, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("family", sorted(CFGS))
def test_the_stacked_forward_is_each_members_forward(family: str) -> None:
    torch.manual_seed(0)
    members = [build_forecaster(family, config_dict(CFGS[family]), F).eval() for _ in range(3)]
    stack = StackedForecaster(members, [1, 2, 3]).eval()
    x = torch.randn(3, 2, 9, F) * 0.1
    with torch.no_grad():
        got = stack(x)
        for i, m in enumerate(members):
            torch.testing.assert_close(got[i], m(x[i]), rtol=1e-5, atol=1e-6)
    assert torch.equal(stack.export(1)[next(iter(members[1].state_dict()))],
                       next(iter(members[1].state_dict().values())))


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_grouped_layers_match_torch_outputs_and_gradients(cell: str) -> None:
    torch.manual_seed(0)
    layers = [(nn.GRU if cell == "gru" else nn.LSTM)(5, 7, batch_first=True) for _ in range(3)]
    x = torch.randn(3, 4, 11, 5)
    probe = torch.randn(4, 11, 7)
    stacked = {n: torch.stack([dict(m.named_parameters())[n].detach() for m in layers])
               .requires_grad_() for n, _ in layers[0].named_parameters()}
    xs = x.clone().requires_grad_()
    out = grouped_rnn(cell, xs, stacked["weight_ih_l0"], stacked["weight_hh_l0"],
                      stacked["bias_ih_l0"], stacked["bias_hh_l0"])
    (out * probe).sum().backward()
    for i, m in enumerate(layers):
        xi = x[i].clone().requires_grad_()
        ref = m(xi)[0]
        (ref * probe).sum().backward()
        torch.testing.assert_close(out[i], ref, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(xs.grad[i], xi.grad, rtol=1e-4, atol=1e-5)
        for n, p in m.named_parameters():
            torch.testing.assert_close(stacked[n].grad[i], p.grad, rtol=1e-4, atol=1e-5,
                                       msg=f"{cell} {n} member {i}")


def test_dropout_masks_depend_on_the_member_only() -> None:
    h = torch.ones(2, 3, 5, 4)
    pair, alone = MemberDropout([7, 8]), MemberDropout([8])
    pair.set_batch([3, 2], [5, 4])
    alone.set_batch([2], [4])
    a, b = pair(h, 0.5, True), alone(h[1:], 0.5, True)
    assert torch.equal(a[1], b[0])  # member 8's masks, with or without member 7
    assert set(a[0].unique().tolist()) == {0.0, 2.0}  # kept entries scaled by 1 / (1 - p)
    assert torch.equal(a[1, 2:], torch.zeros_like(a[1, 2:]))  # only its own rows ...
    assert torch.equal(a[1, :, 4:], torch.zeros_like(a[1, :, 4:]))  # ... and steps drawn
    assert torch.equal(pair(h, 0.5, False), h)  # eval: no dropout


def test_bench_times_each_setting_alone_against_the_stack(tiny_datasets: Path) -> None:
    from stages.bench.training import FORECASTERS, forecaster_step_times

    assert set(FORECASTERS) == {"var", "stable_var", "gru", "lstm", "transformer"}
    got = forecaster_step_times(tiny_datasets, "gru", epochs=1)
    assert got["settings"] == 2 and got["trains_as"] == "stacks balanced by cost, one per worker"
    assert got["solo_step_ms"] > 0 and got["stack_step_ms"] > 0
    assert got["stacked_speedup"] == pytest.approx(
        got["epoch_alone_ms"] / got["epoch_stacked_ms"], rel=0.02)
    for plan in ("stacks_balanced", "stacks_round_robin"):  # every setting in one stack of 2
        assert sorted(i for g in got[plan] for i in g) == [0, 1]
    assert got["balanced_over_round_robin"] == pytest.approx(
        got["slowest_stack_epoch_ms_balanced"] / got["slowest_stack_epoch_ms_round_robin"],
        rel=0.05)  # both rounded
    assert forecaster_step_times(tiny_datasets, "lstm", epochs=1)["trains_as"] == "stacks of 1"


def _sized_jobs(sizes: tuple[int, ...], val: bool = True) -> list[tuple[list, list, int, str]]:
    return [([np.zeros(1)] * n, [np.zeros(1)] if val else [], 0, f"s{n}") for n in sizes]


def test_stacks_are_balanced_by_their_cost() -> None:
    # the default sample's five GRU settings (training sequences per setting), batches of 5
    jobs = _sized_jobs((14, 29, 43, 58, 72))
    groups = stack_groups(jobs, 2, batch_size=5)
    assert groups == [[4, 0], [3, 2, 1]]  # the largest beside the smallest
    assert sorted(i for g in groups for i in g) == list(range(5))
    worst = max(stack_cost([len(jobs[i][0]) for i in g], 5) for g in groups)
    round_robin = [[4, 2, 0], [3, 1]]  # the previous rule
    assert worst < max(stack_cost([len(jobs[i][0]) for i in g], 5) for g in round_robin)
    assert stack_cost([72], 5) == 15 and stack_cost([72, 14], 5) == pytest.approx(15 * 1.15)


def test_stack_groups_keep_validation_apart_and_honour_a_fixed_group() -> None:
    jobs = _sized_jobs((10, 20), val=False) + _sized_jobs((30, 40, 50))
    groups = stack_groups(jobs, 2, batch_size=5)
    assert all(len({bool(jobs[i][1]) for i in g}) == 1 for g in groups)
    assert sorted(i for g in groups for i in g) == list(range(5))
    assert stack_groups(jobs, 2, group=1, batch_size=5) == [[4], [3], [2], [1], [0]]
    assert stack_groups(_sized_jobs((5, 5, 5, 5)), 2, batch_size=5) == [[0, 2], [1, 3]]
