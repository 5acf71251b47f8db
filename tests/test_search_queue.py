"""`python -m stages.search --queue` then `dvc queue start -j 2`: the trials run and `dvc exp show`
lists them with their params and metrics (a temporary git + DVC repo, a stand-in evaluate@gru)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from stages.search import trial_commands

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DVC_YAML = """\
stages:
  evaluate:
    matrix:
      model: [gru]
    cmd: python evaluate.py ${item.model}
    deps:
      - evaluate.py
    params:
      - train.models.${item.model}
    metrics:
      - reports/metrics/${item.model}.json:
          cache: false
"""
# stands in for training and evaluation: the metric is a function of the trial's params
EVALUATE = """\
import json, pathlib, sys, yaml
model = sys.argv[1]
p = yaml.safe_load(open("params.yaml"))["train"]["models"][model]
out = pathlib.Path("reports/metrics", f"{model}.json")
out.parent.mkdir(parents=True, exist_ok=True)
best = p["lr"] * p["hidden"] + p["layers"] + p["dropout"]
setting = {"poses1-5": {"val_l1_best": best}}
out.write_text(json.dumps({"protocols": {"seed": {"settings": setting}}}))
"""


def _env(tmp: Path) -> dict[str, str]:
    return {**os.environ, "DVC_NO_ANALYTICS": "1", "DVC_SITE_CACHE_DIR": str(tmp / "site-cache"),
            "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
            "PYTHONPATH": str(ROOT)}  # fmt: skip


def _run(args: list[str], repo: Path, env: dict[str, str]) -> str:
    res = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout


def _experiments(shown: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Return {experiment name: its data} from `dvc exp show --json`."""
    out = {}
    for base in shown:
        for exp in base.get("experiments") or []:
            for rev in exp["revs"]:
                out[rev["name"]] = rev["data"]
    return out


@pytest.mark.slow
def test_two_queued_trials_run_two_at_a_time_and_show(tmp_path: Path) -> None:
    repo, env = tmp_path / "repo", _env(tmp_path)
    repo.mkdir()
    dvc = str(BIN / "dvc")
    _run(["git", "init", "-q"], repo, env)
    _run(["git", "config", "user.name", "reachcast test"], repo, env)
    _run(["git", "config", "user.email", "test@reachcast.invalid"], repo, env)
    _run([dvc, "init", "-q"], repo, env)
    params = {"train": {"models": {"gru": {"hidden": 32, "layers": 2, "lr": 0.00078,
                                            "dropout": 0.035}}}}  # fmt: skip
    (repo / "params.yaml").write_text(yaml.safe_dump(params))
    (repo / "dvc.yaml").write_text(DVC_YAML)
    (repo / "evaluate.py").write_text(EVALUATE)
    _run(["git", "add", "-A"], repo, env)
    _run(["git", "commit", "-q", "-m", "baseline"], repo, env)

    _run([sys.executable, "-m", "stages.search", "--model", "gru", "--trials", "2", "--queue"],
         repo, env)  # fmt: skip
    try:
        _run([dvc, "queue", "start", "-j", "2"], repo, env)
        deadline = time.monotonic() + 120
        while True:
            status = _run([dvc, "queue", "status"], repo, env)
            if "Queued" not in status and "Running" not in status:
                break
            assert time.monotonic() < deadline, status
            time.sleep(1)
    finally:
        _run([dvc, "queue", "stop"], repo, env)
    assert status.count("Success") == 2, status

    shown = _experiments(json.loads(_run([dvc, "exp", "show", "--json"], repo, env)))
    assert set(shown) == {"search-gru-00", "search-gru-01"}
    for i, cmd in enumerate(trial_commands("gru", 2, seed=0)):
        want = dict(a.removeprefix("train.models.gru.").split("=") for a in cmd if "=" in a)
        data = shown[f"search-gru-{i:02d}"]
        got = data["params"]["params.yaml"]["data"]["train"]["models"]["gru"]
        assert {k: str(v) for k, v in got.items()} == want
        metric = data["metrics"]["reports/metrics/gru.json"]["data"]
        best = got["lr"] * got["hidden"] + got["layers"] + got["dropout"]
        assert metric["protocols"]["seed"]["settings"]["poses1-5"]["val_l1_best"] == best
