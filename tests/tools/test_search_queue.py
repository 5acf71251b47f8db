"""`python -m stages.tools.search --queue` then `dvc queue start -j 2`: the trials run,
`dvc exp show` lists them with their params and metrics, and `--collect` summarises them (a
temporary git + DVC repo, a stand-in evaluate@gru that fails for hidden 32, as trial 02 has)."""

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

from stages.core.errors import ReachcastError
from stages.tools.search import collect, trial_commands, trial_sets

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DVC_YAML = """\
stages:
  evaluate:
    matrix:
      model: [gru]
    cmd: python evaluate.py ${item.model}
    deps:
      - evaluate.py
      - .assets/model.task
    params:
      - train.models.${item.model}
    metrics:
      - reports/metrics/${item.model}.json:
          cache: false
"""
# stands in for training and evaluation: the metrics are functions of the trial's params
EVALUATE = """\
import json, pathlib, sys, yaml
model = sys.argv[1]
p = yaml.safe_load(open("params.yaml"))["train"]["models"][model]
if p["hidden"] == 32:
    sys.exit("stand-in evaluate: hidden 32 fails")
out = pathlib.Path("reports/metrics", f"{model}.json")
out.parent.mkdir(parents=True, exist_ok=True)
best = p["lr"] * p["hidden"] + p["layers"] + p["dropout"]
settings = {s: {"val_l1_best": best * k, "mae_deg": {"500": best * 10 * k}, "n_origins": 9}
            for s, k in (("poses1", 2), ("poses1-5", 1))}
out.write_text(json.dumps({"protocols": {"seed": {"settings": settings}}}))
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
def test_queued_trials_run_two_at_a_time_show_and_collect(tmp_path: Path) -> None:
    repo, env = tmp_path / "repo", _env(tmp_path)
    repo.mkdir()
    dvc = str(BIN / "dvc")
    _run(["git", "init", "-q"], repo, env)
    _run(["git", "config", "user.name", "reachcast test"], repo, env)
    _run(["git", "config", "user.email", "test@reachcast.invalid"], repo, env)
    _run([dvc, "init", "-q"], repo, env)
    params = {"train": {"models": {"gru": {"hidden": 16, "layers": 2, "lr": 0.00078,
                                            "dropout": 0.035}}}}  # fmt: skip
    (repo / "params.yaml").write_text(yaml.safe_dump(params))
    (repo / "dvc.yaml").write_text(DVC_YAML)
    (repo / "evaluate.py").write_text(EVALUATE)
    (repo / ".assets").mkdir()  # an ignored dep: trials copy it in (search.COPY_PATHS)
    (repo / ".assets" / "model.task").write_text("weights")
    (repo / ".gitignore").write_text(".assets/\n")
    _run(["git", "add", "-A"], repo, env)
    _run(["git", "commit", "-q", "-m", "baseline"], repo, env)
    _run([dvc, "repro", "-q"], repo, env)  # the baseline's metrics, committed as the trials' base
    _run(["git", "add", "-A"], repo, env)
    _run(["git", "commit", "-q", "-m", "baseline run"], repo, env)

    _run([sys.executable, "-m", "stages.tools.search", "--model", "gru", "--trials", "3",
          "--queue"],
         repo, env)  # fmt: skip
    try:
        _run([dvc, "queue", "start", "-j", "2"], repo, env)
        deadline = time.monotonic() + 180
        while True:
            status = _run([dvc, "queue", "status"], repo, env)
            if "Queued" not in status and "Running" not in status:
                break
            assert time.monotonic() < deadline, status
            time.sleep(1)
    finally:
        _run([dvc, "queue", "stop"], repo, env)
    assert status.count("Success") == 2 and status.count("Failed") == 1, status

    raw = json.loads(_run([dvc, "exp", "show", "--json"], repo, env))
    shown = _experiments(raw)
    assert set(shown) == {"search-gru-00", "search-gru-01", "search-gru-02"}
    sets = trial_sets("gru", 3, seed=0)
    assert sets[2][1]["hidden"] == 32 and 32 not in (sets[0][1]["hidden"], sets[1][1]["hidden"])
    for i, cmd in enumerate(trial_commands("gru", 2, seed=0)):
        want = dict(a.removeprefix("train.models.gru.").split("=") for a in cmd if "=" in a)
        data = shown[f"search-gru-{i:02d}"]
        got = data["params"]["params.yaml"]["data"]["train"]["models"]["gru"]
        assert {k: str(v) for k, v in got.items()} == want
        metric = data["metrics"]["reports/metrics/gru.json"]["data"]
        best = got["lr"] * got["hidden"] + got["layers"] + got["dropout"]
        assert metric["protocols"]["seed"]["settings"]["poses1-5"]["val_l1_best"] == best

    # --collect on this real `dvc exp show --json`
    res = collect(raw, "gru", 3, seed=0)
    trials = {t["name"]: t for t in res["trials"]}
    assert [t["state"] for t in res["trials"]] == ["done", "done", "failed"]
    assert trials["search-gru-02"]["settings"] == {}
    assert trials["search-gru-02"]["searched"] == sets[2][1]
    val = {}
    for name, p in sets[:2]:
        t = trials[name]
        assert t["searched"] == p and t["params"] == p  # the stand-in's params are the searched
        val[name] = p["lr"] * p["hidden"] + p["layers"] + p["dropout"]
        assert t["settings"]["poses1-5"]["val_l1_best"] == pytest.approx(val[name])
        assert t["settings"]["poses1"]["val_l1_best"] == pytest.approx(2 * val[name])
        assert t["settings"]["poses1-5"]["mae_deg"] == {"500": pytest.approx(10 * val[name])}
        assert "n_origins" not in t["settings"]["poses1-5"]
    assert res["best"] == min(val, key=val.__getitem__) == "search-gru-01"  # 1.287 < 2.026
    base = 0.00078 * 16 + 2 + 0.035
    assert res["baseline"]["params"] == params["train"]["models"]["gru"]
    assert res["baseline"]["settings"]["poses1-5"]["val_l1_best"] == pytest.approx(base)
    assert res["selection"] == {"protocol": "seed", "setting": "poses1-5", "metric": "val_l1_best"}
    assert res["searched"] == ["hidden", "layers", "lr", "dropout"]  # the report's order
    with pytest.raises(ReachcastError, match="another search"):
        collect(raw, "gru", 3, seed=1)  # seed 1 queues other params under the same names

    # the command writes the same summary, the same bytes each time, no revision or time in it
    for out in ("a.json", "b.json"):
        _run([sys.executable, "-m", "stages.tools.search", "--model", "gru", "--trials", "3",
              "--collect", "-o", out], repo, env)  # fmt: skip
    assert (repo / "a.json").read_bytes() == (repo / "b.json").read_bytes()
    written = json.loads((repo / "a.json").read_text())
    assert written == json.loads(json.dumps(res))
    assert "timestamp" not in (repo / "a.json").read_text()


def test_collect_without_trials_is_one_error_line(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "stages.tools.search", "--model", "gru",
                          "--collect"],
                         cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert res.returncode == 1 and res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: dvc exp show exited"), res.stderr
