"""stack_spread: a forecaster's metrics under three stackings, and their range."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent.parent / "models"))
from model_data import make_motion, make_reach, write_datasets

from stages.tools.stack_spread import main, spread

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("spread")
    write_datasets(tmp, make_reach(n_participants=2, trials=12, fractions=[0.5, 1.0]),
                   make_motion(n_participants=2, poses=3, reps=5, steps=24))
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    p["train"]["models"]["gru"].update(epochs=4, hidden=8, patience=0)
    p["train"]["motion"]["workers"] = 1
    p["evaluate"].update(bootstrap=100, latency_repeats=20)
    (tmp / "params.yaml").write_text(yaml.safe_dump(p))
    return tmp


def test_three_stackings_give_nearly_the_same_metrics(work: Path) -> None:
    res = spread("gru", work / "params.yaml", work / "datasets")
    assert list(res["stackings"]) == ["default", "alone", "one stack"]
    for got in res["stackings"].values():
        assert set(got) == {"mae_deg", "fingertip_mm"}
        assert all(math.isfinite(v) and v > 0 for v in got.values())
    for k in ("mae_deg", "fingertip_mm"):
        vals = [s[k] for s in res["stackings"].values()]
        assert res[k]["min"] == min(vals) and res[k]["max"] == max(vals)
        assert 0 <= res[k]["range_pct"] < 1.0  # four epochs: rounding has little to grow from


def test_the_command_writes_its_summary_and_refuses_a_non_forecaster(work: Path) -> None:
    out = work / "spread.json"
    assert main(["--model", "var", "--params", str(work / "params.yaml"), "--datasets",
                 str(work / "datasets"), "-o", str(out)]) == 0
    assert json.loads(out.read_text())["model"] == "var"
    with pytest.raises(SystemExit, match="error: traj_mlp is not a trained forecaster"):
        spread("traj_mlp", work / "params.yaml", work / "datasets")
