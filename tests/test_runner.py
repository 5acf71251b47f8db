"""The one runner of the table stages: same bytes by the CLI and by per_recording's direct call."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from stages import cli
from stages.cli import COMMANDS, run_on
from stages.io.records import JointState
from stages.io.writer import RecordingWriter
from stages.kinematics import ur5
from stages.runner import RecordingStage

PARAMS = """
roles: {joints: /joint_states, glove: /glove/rokoko, time_source: header}
ee_labels: {check_limits: false}
"""
TABLE_STAGES = ("head-pose", "hand-track", "ee-labels", "glove")


def write_small_recording(path: Path) -> None:
    """Twelve UR5 joint states at 125 Hz, one of them NaN."""
    q = ur5.Q_HOME + np.random.default_rng(1).uniform(-0.5, 0.5, (12, 6))
    q[4, 2] = np.nan
    with RecordingWriter(path) as w:
        for i, qi in enumerate(q):
            t = 5_000_000_000 + i * 8_000_000
            w.write("/joint_states", JointState(t, t, ur5.JOINT_NAMES, tuple(map(float, qi)),
                                                (), ()))


@pytest.mark.parametrize("command", TABLE_STAGES)
def test_every_table_stage_declares_the_contract(command: str) -> None:
    mod = importlib.import_module(COMMANDS[command])
    stage = mod.STAGE
    assert isinstance(stage, RecordingStage)
    assert stage.section == command.replace("-", "_")
    assert (Path(__file__).resolve().parents[1] / "schemas" / f"{stage.table}.yaml").is_file()
    assert not hasattr(mod, "run") and not hasattr(mod, "configure")  # the runner's, not theirs


def test_cli_and_direct_call_write_the_same_bytes(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "s.mcap"
    write_small_recording(rec)
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS)
    a, b = tmp_path / "a" / "s.parquet", tmp_path / "b" / "s.parquet"
    assert cli.main(["ee-labels", str(rec), "-o", str(a), "--params", str(params)]) == 0
    line = capsys.readouterr().out.strip()
    assert line == f"ee-labels: 11 of 12 states -> {a}"
    mod = importlib.import_module(COMMANDS["ee-labels"])
    assert run_on(mod, rec, b, params) == 0
    assert a.read_bytes() == b.read_bytes()
    ma = json.loads((tmp_path / "a" / "s.metrics.json").read_text())
    assert ma == json.loads((tmp_path / "b" / "s.metrics.json").read_text())
    assert ma["states_kept"] == 11 and ma["states_in"] == 12


def test_a_missing_section_is_one_error_and_nothing_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "s.mcap"
    write_small_recording(rec)
    params = tmp_path / "params.yaml"
    params.write_text("roles: {joints: /joint_states}\n")  # no ee_labels section
    out = tmp_path / "o" / "s.parquet"
    assert cli.main(["ee-labels", str(rec), "-o", str(out), "--params", str(params)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {params}: missing section 'ee_labels'"]
    assert not out.exists() and not out.with_name("s.metrics.json").exists()
