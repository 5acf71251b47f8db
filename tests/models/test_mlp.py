"""The reach MLPs: stacked members equal plain MLPs; the trajectory MLP learns easy reaches."""

from __future__ import annotations

import numpy as np
import torch
from model_data import make_reach

from stages.models.metrics import mean_error_cm
from stages.models.mlp import MLPConfig, StackedMLP
from stages.models.reach import fit_mlps, labels, predict_mlps, traj_features


def test_stacked_member_equals_plain_mlp() -> None:
    gen = torch.Generator().manual_seed(3)
    stacked = StackedMLP(4, 6, (7, 5), 3, "tanh", generator=gen)
    x = torch.randn(4, 9, 6, generator=gen)
    y = torch.randn(4, 9, 3, generator=gen)
    stacked.set_standardization(x, y, torch.ones(4, 9, dtype=torch.bool))
    out = stacked(x)
    for i in range(4):
        torch.testing.assert_close(stacked.member(i)(x[i]), out[i], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(out[0], out[1])  # members are independent


def test_members_do_not_depend_on_the_worker_split() -> None:
    """Member weights are the same trained in one stack or split over two processes."""
    rng = np.random.default_rng(0)
    xs = [rng.normal(size=(20 + i, 4)) for i in range(3)]
    ys = [x[:, :3] * 2.0 for x in xs]
    cfg = MLPConfig(hidden=(8,), lr=0.01, epochs=30)
    one, h1 = fit_mlps(xs, ys, cfg, seed=1, device=torch.device("cpu"), label="t", progress_s=0)
    two, h2 = fit_mlps(xs, ys, cfg, seed=1, device=torch.device("cpu"), label="t", progress_s=0,
                       workers=2)
    for a, b in zip(predict_mlps(one, xs), predict_mlps(two, xs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert len(h2.train[-1]) == 3
    np.testing.assert_allclose(h1.train[-1], h2.train[-1], rtol=1e-5)
    assert not np.allclose(predict_mlps(one, xs)[0], predict_mlps(one, [xs[0]] * 3)[1])


def test_trajectory_mlp_learns_easy_reaches() -> None:
    """With inputs and label relative to the last point (the default), 100 reaches suffice."""
    relative = True
    df = make_reach(n_participants=2, trials=60, fractions=[1.0], noise_m=0.001, seed=4)
    train, test = df.filter(df["trial"] <= 50), df.filter(df["trial"] > 50)
    cfg = MLPConfig(hidden=(350, 200, 75, 25, 5), lr=0.0025, epochs=600, relative=relative)
    n_in = traj_features(train).shape[1]
    mlps, hist = fit_mlps([traj_features(train)], [labels(train)], cfg, seed=0,
                          device=torch.device("cpu"), label="traj", progress_s=0,
                          anchor=n_in - 3, center=True)
    pred = predict_mlps(mlps, [traj_features(test)])[0]
    err = mean_error_cm(pred, labels(test))
    print(f"trajectory MLP mean test error {err:.2f} cm")
    assert err < 3.0, f"mean test error {err:.2f} cm"
    assert hist.train[-1][0] < hist.train[0][0] / 10
