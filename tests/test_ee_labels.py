"""ee_labels: tool0 per joint state from a tiny recording; names by name; drops counted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages import cli
from stages.ee_labels import EeParams, ee_table
from stages.io.records import JointState
from stages.io.writer import RecordingWriter
from stages.kinematics import ur5

S = 1_000_000_000
PARAMS = """
roles: {joints: /joint_states, time_source: header}
ee_labels: {check_limits: true}
"""


def _write(path: Path, q: np.ndarray, *, names: tuple[str, ...] | None = None) -> None:
    order = names or ("gripper", *reversed(ur5.JOINT_NAMES))
    with RecordingWriter(path) as w:
        for i, qi in enumerate(q):
            t = 5 * S + i * 8_000_000
            value = dict(zip(ur5.JOINT_NAMES, qi, strict=True)) | {"gripper": 0.04}
            js = JointState(t, t + 1000, order, tuple(float(value[n]) for n in order), (), ())
            w.write("/joint_states", js)
            if i == 2:
                w.write("/joint_states", js)  # duplicate time


def test_ee_from_recording(tmp_path: Path) -> None:
    q = ur5.Q_HOME + np.random.default_rng(1).uniform(-0.5, 0.5, (12, 6))
    q[4, 2] = np.nan
    q[6, 0] = 7.0  # beyond the URDF's 2 pi
    _write(tmp_path / "rec.mcap", q)
    (tmp_path / "params.yaml").write_text(PARAMS)
    out = tmp_path / "ee.parquet"
    args = ["ee-labels", str(tmp_path / "rec.mcap"), "-o", str(out)]
    assert cli.main([*args, "--params", str(tmp_path / "params.yaml")]) == 0
    df = pl.read_parquet(out)
    keep = [i for i in range(12) if i not in (4, 6)]
    assert df["time_ns"].to_list() == [5 * S + i * 8_000_000 for i in keep]
    np.testing.assert_allclose(df.select("x", "y", "z").to_numpy(), ur5.fk(q[keep]), atol=1e-12)
    np.testing.assert_array_equal(df.select(ur5.JOINT_NAMES).to_numpy(), q[keep])
    m = json.loads((tmp_path / "ee.metrics.json").read_text())
    assert m["dropped"] == {"duplicate_time": 1, "nonfinite_joint": 1, "out_of_limits": 1}
    assert m["states_in"] == 13 and m["states_kept"] + sum(m["dropped"].values()) == 13


def test_missing_joint_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _write(tmp_path / "rec.mcap", np.zeros((2, 6)), names=ur5.JOINT_NAMES[:5])
    (tmp_path / "params.yaml").write_text(PARAMS)
    args = ["ee-labels", str(tmp_path / "rec.mcap"), "-o", str(tmp_path / "o.parquet")]
    assert cli.main([*args, "--params", str(tmp_path / "params.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "wrist_3_joint" in err and "rec.mcap" in err


def test_missing_topic(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with RecordingWriter(tmp_path / "rec.mcap") as w:
        w.write("/other", JointState(1, 1, ("a",), (0.0,), (), ()))
    (tmp_path / "params.yaml").write_text(PARAMS)
    args = ["ee-labels", str(tmp_path / "rec.mcap"), "-o", str(tmp_path / "o.parquet")]
    assert cli.main([*args, "--params", str(tmp_path / "params.yaml")]) == 1
    assert "'joints' needs topic '/joint_states'" in capsys.readouterr().err


def test_ee_table_sorts_and_allows_empty() -> None:
    q = np.zeros((3, 6))
    df, drops = ee_table(np.array([30, 10, 20]), q, EeParams())
    assert df["time_ns"].to_list() == [10, 20, 30] and drops == {}
    np.testing.assert_allclose(df["x"].to_numpy(), 0.81725)
    empty, _ = ee_table(np.zeros(0, dtype=np.int64), np.zeros((0, 6)), EeParams())
    assert empty.height == 0 and empty.columns[:4] == ["time_ns", "x", "y", "z"]
