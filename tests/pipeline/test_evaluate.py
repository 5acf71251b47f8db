"""The evaluate stage: metrics JSON and plot files from trained models, numbers that check out."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch
import yaml

sys.path.insert(0, str(Path(__file__).parent.parent / "models"))
from model_data import make_motion, make_reach, write_datasets

from stages.core.errors import ReachcastError
from stages.core.params import from_dict
from stages.pipeline.evaluate import EvalParams, evaluate_model
from stages.pipeline.train import load_train_params, train_model

ROOT = Path(__file__).resolve().parents[2]
torch.set_num_threads(1)
MODELS = ("traj_mlp", "last_point", "zero_velocity", "constant_velocity", "stable_var", "lstm")


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Train and evaluate a few models on tiny data; return the work folder."""
    tmp = tmp_path_factory.mktemp("eval")
    datasets = write_datasets(tmp, make_reach(n_participants=2, trials=12, fractions=[0.5, 1.0]),
                              make_motion(n_participants=2, poses=2, reps=5, steps=24))
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    for cfg in p["train"]["models"].values():
        if "epochs" in cfg:
            cfg["epochs"] = 3
    p["train"]["models"]["traj_mlp"]["hidden"] = [16, 8]
    p["train"]["reach"]["workers"] = 1  # the worker split is tested in models/test_mlp.py
    p["train"]["motion"]["workers"] = 1
    (tmp / "params.yaml").write_text(yaml.safe_dump(p))
    tp = load_train_params(tmp / "params.yaml")
    ep = from_dict(EvalParams, {**p["evaluate"], "bootstrap": 200, "latency_repeats": 50}, "t")
    for name in MODELS:
        train_model(name, tp, datasets, tmp / "models")
        evaluate_model(name, ep, datasets, tmp / "models", tmp / "metrics", tmp / "plots",
                       tmp / "perf")
    return tmp


def test_reach_metrics_match_the_predictions(evaluated: Path) -> None:
    m = json.loads((evaluated / "metrics" / "last_point.json").read_text())
    assert m["problem"] == "reach" and m["baseline"] is True
    preds = pl.read_parquet(evaluated / "models" / "last_point" / "predictions.parquet")
    test = preds.filter((pl.col("protocol") == "lpo") & (pl.col("fraction") == 1.0)
                        & (pl.col("split") == "test"))
    d = np.linalg.norm(test.select("pred_x", "pred_y", "pred_z").to_numpy()
                       - test.select("label_x", "label_y", "label_z").to_numpy(), axis=1) * 100
    got = m["protocols"]["lpo"]["fractions"]["1.0"]["test"]
    assert got["mean_cm"] == pytest.approx(d.mean()) and got["max_cm"] == pytest.approx(d.max())
    lo, hi = got["mean_cm_ci95"]
    assert lo <= d.mean() <= hi
    assert 1.0 <= got["mean_cm"] <= 2.5  # the synthetic reaches end 1-2 cm from the label
    assert set(got["per_participant_mean_cm"]) == {"p01", "p02"}
    half = m["protocols"]["lpo"]["fractions"]["0.5"]["test"]["mean_cm"]
    assert half > 5 * got["mean_cm"]  # half-way, the last point is far from the end


def test_reach_errors_by_difficulty_match_the_predictions(evaluated: Path) -> None:
    """Each group's test error is the mean over its trials' rows; the gap bins hold every row."""
    m = json.loads((evaluated / "metrics" / "last_point.json").read_text())
    preds = pl.read_parquet(evaluated / "models" / "last_point" / "predictions.parquet")
    test = preds.filter((pl.col("protocol") == "lpo") & (pl.col("fraction") == 1.0)
                        & (pl.col("split") == "test"))
    d = np.linalg.norm(test.select("pred_x", "pred_y", "pred_z").to_numpy()
                       - test.select("label_x", "label_y", "label_z").to_numpy(), axis=1) * 100
    trial = test["trial"].to_numpy()
    want = {"all": np.ones(len(trial), bool), "lost_at_end": trial % 6 == 0,
            "gap_bridged": (trial % 4 == 0) & (trial % 6 != 0),
            "never_lost": (trial % 4 != 0) & (trial % 6 != 0),
            "head_turned": np.zeros(len(trial), bool)}  # make_reach's heads turn < 45 degrees
    got = m["protocols"]["lpo"]["difficulty"]["1.0"]
    for g, sel in want.items():
        assert got[g]["n"] == sel.sum(), g
        if sel.any():
            assert got[g]["mean_cm"] == pytest.approx(d[sel].mean()), g
            lo, hi = got[g]["mean_cm_ci95"]
            assert lo <= d[sel].mean() <= hi
    assert sum(got[g]["n"] for g in ("never_lost", "gap_bridged", "lost_at_end")) == len(d)
    curve = json.loads((evaluated / "plots" / "last_point" / "error_vs_gap.json").read_text())
    bins = [r for r in curve if r["protocol"] == "lpo" and r["fraction"] == 1.0]
    assert sum(r["n"] for r in bins) == len(d)
    assert {r["gap_lo_s"] for r in bins} == {0.0, 0.2, 0.3}


def test_reach_plots_are_dvc_records(evaluated: Path) -> None:
    curve = json.loads((evaluated / "plots" / "traj_mlp" / "error_vs_fraction.json").read_text())
    assert {r["fraction"] for r in curve} == {0.5, 1.0}
    assert all({"protocol", "split", "mean_cm", "ci_lo", "ci_hi"} <= set(r) for r in curve)
    ends = json.loads((evaluated / "plots" / "traj_mlp" / "endpoints.json").read_text())
    assert ends and {"actual_x", "pred_x", "split", "fraction"} <= set(ends[0])
    loss = json.loads((evaluated / "plots" / "traj_mlp" / "loss.json").read_text())
    assert [r["epoch"] for r in loss] == [1, 2, 3] and "test" in loss[0]


def test_forecast_metrics(evaluated: Path) -> None:
    zv = json.loads((evaluated / "metrics" / "zero_velocity.json").read_text())
    s = zv["protocols"]["seed"]["settings"]["poses1-2"]
    assert set(s["mae_deg"]) == {"100", "200", "300", "400", "500"}
    assert all(v == pytest.approx(1.0) for v in s["mae_vs_zero_velocity"].values())
    assert s["mae_deg"]["500"] > s["mae_deg"]["100"] > 0
    assert s["fingertip_mm"]["500"] > 0
    st = json.loads((evaluated / "metrics" / "stable_var.json").read_text())
    assert set(st["spectral_radius"]) == {"poses1", "poses1-2"}
    assert all(r < 1 for r in st["spectral_radius"].values())
    assert "latency_ms" not in st  # wall clock: in reports/perf, outside what dvc.lock hashes
    lat = json.loads((evaluated / "perf" / "stable_var.latency.json").read_text())
    assert lat["model"] == "stable_var" and lat["repeats"] == 50
    assert 0 < lat["latency_ms"]["p50"] <= lat["latency_ms"]["p99"]
    assert sorted(p.name for p in (evaluated / "perf").iterdir()) == [
        "constant_velocity.latency.json", "lstm.latency.json", "stable_var.latency.json",
        "zero_velocity.latency.json"]
    joints = json.loads((evaluated / "plots" / "lstm" / "mae_per_joint.json").read_text())
    assert len(joints) == 2 * 5 * 24
    ex = json.loads((evaluated / "plots" / "lstm" / "forecast_example.json").read_text())
    assert ex and "actual_deg" in ex[0] and any("pred_500ms_deg" in r for r in ex)


def test_constant_velocity_beats_zero_velocity_on_smooth_motion(evaluated: Path) -> None:
    cv = json.loads((evaluated / "metrics" / "constant_velocity.json").read_text())
    ratio = cv["protocols"]["seed"]["settings"]["poses1-2"]["mae_vs_zero_velocity"]["100"]
    assert ratio < 1.0


def test_untrained_model_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ReachcastError, match="no trained model"):
        evaluate_model("gru", EvalParams(), tmp_path, tmp_path / "models", tmp_path / "m",
                       tmp_path / "p")


def test_scoring_a_reach_model_imports_no_torch(evaluated: Path) -> None:
    """A reach model is scored from its predictions table: its evaluate stage skips torch's import
    (about half of such a stage's time on 2 cores)."""
    import os
    import subprocess

    code = ("import sys\nfrom pathlib import Path\n"
            "from stages.pipeline.evaluate import EvalParams, evaluate_model\n"
            "w = Path(sys.argv[1])\n"
            "evaluate_model('traj_mlp', EvalParams(bootstrap=50, latency_repeats=0),"
            " w / 'datasets', w / 'models', w / 'metrics-again', w / 'plots-again')\n"
            "print('torch' in sys.modules, 'scipy.optimize' in sys.modules)")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code, str(evaluated)], cwd=ROOT, env=env,
                         check=True, capture_output=True, text=True).stdout.split()
    assert out == ["False", "False"]
    assert json.loads((evaluated / "metrics-again" / "traj_mlp.json").read_text())["model"] == \
        "traj_mlp"
