"""reachcast annotate --forecaster: a trained model's 500 ms forecast as a plottable channel."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from stages.cli import main
from stages.io.roles import Roles
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.models.forecast import Forecaster
from stages.models.loop import load_checkpoint
from stages.models.registry import build_forecaster
from stages.pipeline import glove
from stages.pipeline.train import load_train_params, train_model
from stages.tools import annotate_layers

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "faults"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "models"))
import inject as inj
from model_data import make_motion, make_reach, write_datasets
from test_annotate import PARAMS, _read

HERE = Path(__file__).resolve().parent
torch.set_num_threads(1)
STEP_NS, HORIZON_NS = 100_000_000, 500_000_000
DEG = [f"{j}_deg" for j in SHADOW_JOINTS]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, Path]:
    """Train gru and var for 2 epochs on tiny data; return (recording, params, models, datasets)."""
    tmp = tmp_path_factory.mktemp("forecast")
    datasets = write_datasets(tmp, make_reach(n_participants=2, trials=12, fractions=[0.5, 1.0]),
                              make_motion(n_participants=2, poses=2, reps=3, steps=20))
    p = yaml.safe_load((HERE.parent.parent / "params.yaml").read_text())
    train = p["train"]
    for cfg in train["models"].values():
        if "epochs" in cfg:
            cfg["epochs"] = 2
    train["motion"] = {"protocols": ["seed"], "workers": 1}
    (tmp / "train.yaml").write_text(yaml.safe_dump({"train": train}))
    tp = load_train_params(tmp / "train.yaml")
    models = tmp / "models"
    for name in ("gru", "var"):
        train_model(name, tp, datasets, models)
    params = tmp / "params.yaml"
    params.write_text(PARAMS)
    rec = inj.write(tmp / "p01-poses.mcap", inj.poses_session())
    return rec, params, models, datasets


def _annotate(t: tuple[Path, Path, Path, Path], out: Path, *extra: str) -> dict[str, Any]:
    rec, params, models, datasets = t
    assert main(["annotate", str(rec), "-o", str(out), "--params", str(params), "--no-images",
                 "--models", str(models), "--datasets", str(datasets), *extra]) == 0  # fmt: skip
    return _read(out)


def _model(models: Path, name: str) -> Forecaster:
    ck = load_checkpoint(models / name / "seed" / "poses1.pt")  # the first setting of splits.json
    m = build_forecaster(ck["family"], ck["config"], ck["extra"]["n_features"])
    m.load_state_dict(ck["state_dict"])
    return m.double().eval()


@torch.no_grad()
def _direct(model: Forecaster, deg: np.ndarray, k: int) -> np.ndarray:
    """Return the model's 500 ms forecast (deg) from origin k: 5 next-step calls on steps 0..k."""
    seq = torch.as_tensor(deg[: k + 1] / 360.0)  # divide360, as the datasets' norm file says
    for _ in range(5):
        seq = torch.cat([seq, model(seq.unsqueeze(0))[0, -1:]])  # out[:, t] predicts x[t + 1]
    return seq[-1].numpy() * 360.0


@pytest.mark.parametrize("name", ["gru", "var"])
def test_forecast_is_the_models_own_prediction(trained: tuple[Path, Path, Path, Path],
                                               tmp_path: Path, name: str) -> None:  # fmt: skip
    rec, _, models, _ = trained
    extra = () if name == "gru" else ("--forecaster", "var")  # gru: the default's first choice
    got = _annotate(trained, tmp_path / "f.mcap", *extra)
    df, _ = glove.glove(rec, glove.GloveParams(), Roles())
    assert df["segment"].n_unique() == 1 and df.height == 52
    rows = got[f"/forecast/{name}/500ms"]
    first = 9  # evaluate.first_origin: 10 steps seen (var lag 1 needs fewer)
    t = df["time_ns"].to_numpy()
    assert len(rows) == df.height - first
    assert [ts for ts, _ in rows] == [int(x) + HORIZON_NS for x in t[first:]]
    assert np.all(np.diff([ts for ts, _ in rows]) == STEP_NS)
    model = _model(models, name)
    deg = df.select(DEG).to_numpy()
    for k in (first, 30, df.height - 1):
        doc = rows[k - first][1]
        assert list(doc) == sorted(SHADOW_JOINTS)
        want = _direct(model, deg, k)
        np.testing.assert_allclose([doc[j] for j in SHADOW_JOINTS], want, rtol=0, atol=1e-6)
    moved = np.array([rows[-1][1][j] for j in SHADOW_JOINTS]) - deg[-1]
    assert np.abs(moved).max() > 1e-3  # a 2-epoch model still predicts change, not a copy
    assert f"/forecast/{'var' if name == 'gru' else 'gru'}/500ms" not in got


def test_no_models_folder_no_forecast(trained: tuple[Path, Path, Path, Path],
                                      tmp_path: Path) -> None:  # fmt: skip
    rec, params, _, datasets = trained
    got = _annotate((rec, params, tmp_path / "none", datasets), tmp_path / "n.mcap")
    assert "/glove/shadow_hand" in got
    assert not [t for t in got if t.startswith("/forecast/")]


def test_forecast_bytes_repeat(trained: tuple[Path, Path, Path, Path], tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _annotate(trained, a)
    _annotate(trained, b)
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(("flag", "why"), [("lstm", "no trained model"),
                                           ("traj_mlp", "not a hand-motion forecaster")])
def test_named_forecaster_missing_is_one_error_line(
    trained: tuple[Path, Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    flag: str, why: str,
) -> None:  # fmt: skip
    rec, params, models, datasets = trained
    out = tmp_path / "e.mcap"
    assert main(["annotate", str(rec), "-o", str(out), "--params", str(params), "--no-images",
                 "--models", str(models), "--datasets", str(datasets),
                 "--forecaster", flag]) == 1  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and why in err[0]
    assert not out.exists()


def test_layout_plots_a_joint_beside_its_forecast(trained: tuple[Path, Path, Path, Path],
                                                  tmp_path: Path) -> None:  # fmt: skip
    got = _annotate(trained, tmp_path / "l.mcap")
    path = Path(annotate_layers.__file__).with_name("annotate_layout.json")
    panel = json.loads(path.read_text())["configById"]["Plot!forecast"]
    values = [p["value"] for p in panel["paths"]]
    assert values == ["/glove/shadow_hand.FF3", "/forecast/gru/500ms.FF3"]
    for v in values:
        topic, joint = v.rsplit(".", 1)
        assert topic in got and joint in got[topic][0][1]


@pytest.mark.parametrize("fold", ["../../../evil", "..", "a/b", "/abs", "", ".hidden", "x\0y"])
def test_a_fold_name_that_is_not_a_plain_name_loads_nothing(tmp_path: Path, fold: str) -> None:
    from stages.core.errors import ReachcastError
    from stages.models import motion as M
    from stages.tools.annotate_forecast import checkpoint_path

    st = M.Setting("seed", fold, [], [], [])
    with pytest.raises(ReachcastError, match="is not a plain name"):
        checkpoint_path(tmp_path / "gru", st)
    assert checkpoint_path(tmp_path / "gru", M.Setting("lpo", "lpo-p01", [], [], [])) == (
        tmp_path / "gru" / "lpo" / "lpo-p01.pt")


def _damage(models: Path, datasets: Path, case: str) -> None:
    pt = models / "gru" / "seed" / "poses1.pt"
    if case == "no_family":
        ck = torch.load(pt, weights_only=True)
        del ck["family"]
        torch.save(ck, pt)
    elif case == "a_list":
        torch.save([1, 2, 3], pt)
    elif case == "empty_pt":
        pt.write_bytes(b"")
    elif case == "n_features_7":
        ck = torch.load(pt, weights_only=True)
        ck["extra"]["n_features"] = 7
        torch.save(ck, pt)
    elif case == "n_features_negative":
        ck = torch.load(pt, weights_only=True)
        ck["extra"]["n_features"] = -1
        torch.save(ck, pt)
    elif case in ("config_empty", "config_list"):
        (models / "gru" / "config.json").write_text("{}" if case == "config_empty" else "[]")
    elif case == "splits_list":
        (datasets / "splits.json").write_text("[]")
    elif case == "fold_without_name":
        s = json.loads((datasets / "splits.json").read_text())
        for f in s["motion"]["seed"]:
            del f["name"]
        (datasets / "splits.json").write_text(json.dumps(s))
    elif case in ("norm_std_0", "norm_nan_mean"):
        n = json.loads((datasets / "hand_motion.norm.json").read_text())
        key, value = ("std", 0.0) if case == "norm_std_0" else ("mean", float("nan"))
        n[key] = dict.fromkeys(n[key], value)
        (datasets / "hand_motion.norm.json").write_text(json.dumps(n))


@pytest.mark.parametrize("case", ["no_family", "a_list", "empty_pt", "n_features_7",
                                  "n_features_negative", "config_empty", "config_list",
                                  "splits_list", "fold_without_name", "norm_std_0",
                                  "norm_nan_mean"])
def test_a_damaged_model_or_dataset_file_is_one_error_line(
        trained: tuple[Path, Path, Path, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str], case: str) -> None:  # fmt: skip
    import shutil

    rec, params, models, datasets = trained
    m, d = tmp_path / "models", tmp_path / "datasets"
    shutil.copytree(models, m)
    shutil.copytree(datasets, d)
    _damage(m, d, case)
    out = tmp_path / "e.mcap"
    rc = main(["annotate", str(rec), "-o", str(out), "--params", str(params), "--no-images",
               "--models", str(m), "--datasets", str(d)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and err[0].startswith("error: "), err
    assert "Traceback" not in "\n".join(err) and not out.exists()


def test_predictions_without_protocol_are_one_error_line(
        trained: tuple[Path, Path, Path, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    import polars as pl

    rec, params, _, datasets = trained
    m = tmp_path / "models"
    (m / "traj_mlp").mkdir(parents=True)
    pl.DataFrame({"session": ["p01-poses"], "fold": ["a"]}).write_parquet(
        m / "traj_mlp" / "predictions.parquet")
    rc = main(["annotate", str(rec), "-o", str(tmp_path / "e.mcap"), "--params", str(params),
               "--no-images", "--models", str(m), "--datasets", str(datasets)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "cannot read predictions" in err[0], err
