"""The train stage: every model of the matrix writes its folder from contract-shaped datasets."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import polars as pl
import pytest
import torch
import yaml

sys.path.insert(0, str(Path(__file__).parent.parent / "models"))
from model_data import make_motion, make_reach, write_datasets

from stages.core.errors import ParamsError, ReachcastError
from stages.models.loop import load_checkpoint
from stages.models.registry import MODELS
from stages.pipeline.train import load_train_params, main, train_model

ROOT = Path(__file__).resolve().parents[2]
torch.set_num_threads(1)


def tiny_params(tmp: Path, epochs: int = 2) -> Path:
    """Write the repository's params.yaml with every epoch count cut to `epochs`."""
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    for cfg in p["train"]["models"].values():
        if "epochs" in cfg:
            cfg["epochs"] = epochs
    p["train"]["models"]["traj_mlp"]["hidden"] = [16, 8]
    p["train"]["reach"]["workers"] = 1  # the worker split is tested in models/test_mlp.py
    p["train"]["motion"]["workers"] = 1
    p["evaluate"]["latency_repeats"] = 20
    p["evaluate"]["bootstrap"] = 50
    out = tmp / "params.yaml"
    out.write_text(yaml.safe_dump(p))
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """Train every model once on tiny data; return (datasets, models dir, params file)."""
    tmp = tmp_path_factory.mktemp("train")
    datasets = write_datasets(tmp, make_reach(n_participants=2, trials=12, fractions=[0.5, 1.0]),
                              make_motion(n_participants=2, poses=2, reps=5, steps=20))
    params = tiny_params(tmp)
    tp = load_train_params(params)
    models = tmp / "models"
    for name in MODELS:
        train_model(name, tp, datasets, models, perf_dir=tmp / "perf")
    return datasets, models, params


def test_every_model_writes_config_and_outputs(trained: tuple[Path, Path, Path]) -> None:
    datasets, models, _ = trained
    splits = json.loads((datasets / "splits.json").read_text())
    for name, s in MODELS.items():
        cfg = json.loads((models / name / "config.json").read_text())
        assert cfg["model"] == name and cfg["problem"] == s.problem
        if s.problem == "reach":
            preds = pl.read_parquet(models / name / "predictions.parquet")
            # (1 seed fold + 2 lpo folds) x 2 fractions x every trial in train or test
            assert len(preds) == 3 * 2 * 24
            assert preds.filter(pl.col("split") == "test").height == 2 * (
                len(splits["reach"]["seed"][0]["test"]) + 24)
        else:
            assert sorted(p.name for p in (models / name / "seed").glob("*.pt")) == [
                "poses1-2.pt", "poses1.pt"]
    assert len(list((models / "traj_mlp").rglob("*.pt"))) == 3 * 2
    assert len(list((models / "gaze_mlp").rglob("*.pt"))) == 3  # one per fold, any fraction


def test_histories_hold_losses_per_epoch(trained: tuple[Path, Path, Path]) -> None:
    _, models, _ = trained
    h = json.loads((models / "traj_mlp" / "history.json").read_text())
    assert len(h["seed/seed/f100"]["train"]) == 2 and len(h["seed/seed/f100"]["test"]) == 2
    g = json.loads((models / "gru" / "history.json").read_text())
    assert len(g["seed/poses1"]["train"]) == 2 and len(g["seed/poses1"]["val"]) == 2


def test_training_times_stay_out_of_the_model_folders(trained: tuple[Path, Path, Path]) -> None:
    _, models, _ = trained
    for f in models.rglob("*.json"):  # dvc.lock hashes these: no wall clock in them
        assert "second" not in f.read_text(), f
    perf = models.parent / "perf"
    assert sorted(p.name for p in perf.iterdir()) == sorted(f"{n}.train.json" for n in MODELS)
    gru = json.loads((perf / "gru.train.json").read_text())
    assert gru["model"] == "gru" and gru["train_wall_s"] > 0
    assert set(gru["fit_s"]) == {"seed/poses1", "seed/poses1-2"}
    assert json.loads((perf / "traj_mlp.train.json").read_text())["train_wall_s"] > 0


def test_retraining_gives_the_same_bytes(trained: tuple[Path, Path, Path],
                                         tmp_path: Path) -> None:
    datasets, models, params = trained
    tp = load_train_params(params)
    for name in ("traj_mlp", "gru"):
        again = train_model(name, tp, datasets, tmp_path / "models", perf_dir=tmp_path / "perf")
        ours = {f.relative_to(again): f.read_bytes() for f in again.rglob("*") if f.is_file()}
        first = {f.relative_to(models / name): f.read_bytes()
                 for f in (models / name).rglob("*") if f.is_file()}
        assert ours.keys() == first.keys() and len(ours) > 2
        assert [k for k in ours if ours[k] != first[k]] == []


def test_last_point_predictions_are_the_last_point(trained: tuple[Path, Path, Path]) -> None:
    datasets, models, _ = trained
    preds = pl.read_parquet(models / "last_point" / "predictions.parquet")
    reach = pl.read_parquet(datasets / "reach.parquet")
    row = reach.row(0, named=True)
    got = preds.filter((pl.col("session") == row["session"]) & (pl.col("trial") == row["trial"])
                       & (pl.col("fraction") == row["fraction"]))
    assert got["pred_x"].to_list() == [row["traj"][-3]] * got.height


def test_checkpoints_load_with_weights_only(trained: tuple[Path, Path, Path]) -> None:
    _, models, _ = trained
    ck = load_checkpoint(models / "fusion_mlp" / "seed" / "seed" / "f100.pt")
    assert ck["family"] == "mlp" and ck["extra"]["n_in"] == 6 and ck["extra"]["anchor"] == 3


def test_unknown_model_and_missing_data_are_clear_errors(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    params = tiny_params(tmp_path)
    with pytest.raises(ParamsError, match="unknown model 'nope'"):
        train_model("nope", load_train_params(params), tmp_path, tmp_path / "m")
    with pytest.raises(ReachcastError, match=r"splits\.json"):
        train_model("var", load_train_params(params), tmp_path / "none", tmp_path / "m")
    rc = main(["--params", str(params), "--model", "var", "--datasets", str(tmp_path / "none"),
               "--models-dir", str(tmp_path / "m")])
    assert rc == 1 and capsys.readouterr().err.startswith("error: ")
