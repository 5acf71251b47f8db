"""dvc.yaml: every stage's code and schema deps exist, params keys exist, and DVC parses the DAG."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _stages() -> dict:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def _expand(stage: dict) -> list[dict]:
    if "matrix" not in stage:
        return [stage]
    (key, values), = stage["matrix"].items()
    text = yaml.safe_dump({k: v for k, v in stage.items() if k != "matrix"})
    return [yaml.safe_load(text.replace(f"${{item.{key}}}", v)) for v in values]


def test_code_and_schema_deps_exist_and_params_keys_resolve() -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    missing = []
    for name, stage in _stages().items():
        for st in _expand(stage):
            for dep in st.get("deps", []):
                if str(dep).startswith(("stages/", "schemas/")) and not (ROOT / dep).exists():
                    missing.append(f"{name}: {dep}")
            for key in st.get("params", []):
                node = params
                for part in str(key).split("."):
                    if not isinstance(node, dict) or part not in node:
                        missing.append(f"{name}: params key {key}")
                        break
                    node = node[part]
    assert not missing, missing


def test_every_model_of_the_registry_is_evaluated() -> None:
    from stages.models.registry import MODELS

    evaluated = set(_stages()["evaluate"]["matrix"]["model"])
    trained = set()
    for name in ("train_reach", "train_fusion", "train_motion", "train_baseline"):
        trained |= set(_stages()[name]["matrix"]["model"])
    assert evaluated == set(MODELS) == trained


def test_dvc_parses_the_pipeline() -> None:
    env = dict(os.environ, DVC_NO_ANALYTICS="1")
    res = subprocess.run([sys.executable, "-m", "dvc", "dag", "--md"], cwd=ROOT, env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    for stage in ("sample", "ingest", "head_pose", "split", "evaluate@gru", "report"):
        assert stage in res.stdout
