"""The shared loop: same params give the same weights; checkpoints rebuild the same model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from stages.models.loop import FitSpec, fit, load_checkpoint, save_checkpoint
from stages.models.mlp import MLPConfig
from stages.models.motion import train_forecaster
from stages.models.reach import fit_mlps
from stages.models.registry import build_forecaster, build_mlp, config_dict
from stages.models.rnn import RNNConfig

CPU = torch.device("cpu")
GRU = RNNConfig(hidden=8, layers=2, lr=0.01, epochs=3, dropout=0.1)


def _seqs(seed: int, n: int = 6) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(0, 0.01, (int(rng.integers(12, 18)), 24)), axis=0)
            .astype(np.float32) for _ in range(n)]


def _gru(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    m = build_forecaster("gru", config_dict(GRU), 24)
    train_forecaster(m, GRU, _seqs(0), _seqs(1, 2), seed=seed, device=CPU, label="gru",
                     progress_s=0)
    return m


def test_same_params_same_weights() -> None:
    a, b, c = _gru(5), _gru(5), _gru(6)
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k
    assert not all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                     c.state_dict().values(), strict=True))


@pytest.mark.parametrize("family", ["gru", "lstm", "var", "stable_var", "transformer"])
def test_checkpoint_rebuilds_the_same_forecaster(family: str, tmp_path: Path) -> None:
    cfgs = {"gru": config_dict(GRU), "lstm": {**config_dict(GRU), "layers": 1},
            "var": {"lag": 2, "bias": True, "init_gain": 0.5},
            "stable_var": {"lag": 2, "bias": False, "init_gain": 0.5, "rho_max": 0.9},
            "transformer": {"context": 4, "d_model": 8, "heads": 2, "layers": 1, "ff": 16,
                            "dropout": 0.0, "residual": True}}
    torch.manual_seed(0)
    m = build_forecaster(family, cfgs[family], 24)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    path = save_checkpoint(tmp_path / "m.pt", family, cfgs[family], m, {"n_features": 24})
    ck = load_checkpoint(path)
    m2 = build_forecaster(ck["family"], ck["config"], ck["extra"]["n_features"])
    m2.load_state_dict(ck["state_dict"])
    x = torch.as_tensor(_seqs(3, 1)[0])
    m.eval()
    m2.eval()
    assert torch.equal(m(x[None]), m2(x[None]))


def test_checkpoint_rebuilds_the_same_mlp(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 9))
    cfg = MLPConfig(hidden=(6, 4), lr=0.01, epochs=5, relative=True)
    mlps, _ = fit_mlps([x], [x[:, -3:] + 0.1], cfg, seed=0, device=CPU, label="m",
                       progress_s=0, anchor=6, center=True)
    mlp = mlps[0]
    extra = {"n_in": 9, "anchor": mlp.anchor, "center": mlp.center}
    ck = load_checkpoint(save_checkpoint(tmp_path / "m.pt", "mlp", config_dict(cfg), mlp, extra))
    rebuilt = build_mlp(ck["config"], ck["extra"])
    rebuilt.load_state_dict(ck["state_dict"])
    xt = torch.as_tensor(x, dtype=torch.float32)
    assert torch.equal(mlp(xt), rebuilt(xt))


def test_checkpoint_refuses_pickled_objects(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"config": object()}, path)
    from stages.core.errors import ReachcastError

    with pytest.raises(ReachcastError, match="cannot load checkpoint"):
        load_checkpoint(path)


def test_early_stopping_restores_the_best_epoch() -> None:
    w = torch.nn.Parameter(torch.zeros(1))
    model = torch.nn.Module()
    model.w = w
    # training pulls w to 3; validation prefers w = 1: val gets worse once w passes 1
    hist = fit(model, 1, lambda m, idx: ((m.w - 3.0) ** 2).reshape(1),
               FitSpec(epochs=200, lr=0.1, patience=5), seed=0,
               val_fn=lambda m: ((m.w - 1.0) ** 2).reshape(1), progress_s=0)
    assert hist.epochs_run < 200
    assert hist.epochs_run == hist.best_epoch + 1 + 5
    best_val = min(v[0] for v in hist.val)
    assert abs(((w.detach() - 1.0) ** 2).item() - best_val) < 1e-12


def test_setup_torch_is_deterministic_without_importing_the_compilers() -> None:
    """torch.use_deterministic_algorithms imports torch._inductor.config (1.5 s a process here):
    setup_torch sets the same ATen flag without it, and no train or evaluate stage pulls in
    Inductor or Dynamo (torch.optim's Optimizer methods import Dynamo on first call)."""
    import subprocess
    import sys

    code = (
        "import sys, torch\n"
        "assert not torch.are_deterministic_algorithms_enabled()\n"
        "import stages.pipeline.train, stages.pipeline.evaluate\n"
        "from stages.models.loop import setup_torch\n"
        "setup_torch(1)\n"
        "assert torch.are_deterministic_algorithms_enabled()\n"
        "assert not torch.is_deterministic_algorithms_warn_only_enabled()\n"
        "print(sorted(m for m in ('torch._inductor', 'torch._dynamo', 'scipy.optimize')"
        " if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[2], check=True)
    assert out.stdout.strip() == "[]"
