"""ee_labels: tool0 per joint state from a tiny recording; names by name; drops counted."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages import cli
from stages.io.records import JointState
from stages.io.writer import RecordingWriter
from stages.kinematics import arm, ur5
from stages.pipeline.ee_labels import EeParams, ee_table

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


def test_state_lacking_a_joint_is_dropped_and_counted(tmp_path: Path) -> None:
    q = ur5.Q_HOME + np.random.default_rng(2).uniform(-0.5, 0.5, (6, 6))
    with RecordingWriter(tmp_path / "rec.mcap") as w:
        for i, qi in enumerate(q):
            names = ur5.JOINT_NAMES[:5] if i in (1, 4) else ur5.JOINT_NAMES  # no wrist_3
            t = 5 * S + i * 8_000_000
            w.write("/joint_states", JointState(t, t, names, tuple(qi[: len(names)]), (), ()))
    df, m = _run(tmp_path, "ee_labels: {}")
    keep = [0, 2, 3, 5]
    np.testing.assert_allclose(df.select("x", "y", "z").to_numpy(), ur5.fk(q[keep]), atol=1e-12)
    assert m["dropped"] == {"missing_joint": 2} and (m["states_in"], m["states_kept"]) == (6, 4)
    assert m["missing_joints"] == {"wrist_3_joint": 2}


def test_wrong_prefix_drops_every_state_and_says_which_joints(tmp_path: Path) -> None:
    _write(tmp_path / "rec.mcap", np.zeros((3, 6)))  # unprefixed names
    df, m = _run(tmp_path, "ee_labels: {joint_prefix: ur_}")
    assert df.height == 0 and m["dropped"] == {"missing_joint": 4}  # 3 + the duplicate
    assert m["missing_joints"] == {"ur_" + j: 4 for j in ur5.JOINT_NAMES}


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


def _run(tmp_path: Path, section: str, rec: str = "rec.mcap") -> tuple[pl.DataFrame, dict]:
    """Run `reachcast ee-labels` with params `section`; return (table, metrics)."""
    params = tmp_path / "params.yaml"
    params.write_text("roles: {joints: /joint_states, time_source: header}\n" + section + "\n")
    out = tmp_path / "ee.parquet"
    args = ["ee-labels", str(tmp_path / rec), "-o", str(out), "--params", str(params)]
    assert cli.main(args) == 0
    return pl.read_parquet(out), json.loads((tmp_path / "ee.metrics.json").read_text())


def _fail(tmp_path: Path, section: str, capsys: pytest.CaptureFixture) -> str:
    """Run `reachcast ee-labels` expecting failure; return stderr, checking nothing was written."""
    params = tmp_path / "params.yaml"
    params.write_text("roles: {joints: /joint_states, time_source: header}\n" + section + "\n")
    out = tmp_path / "ee.parquet"
    args = ["ee-labels", str(tmp_path / "rec.mcap"), "-o", str(out), "--params", str(params)]
    assert cli.main(args) == 1
    assert not out.exists() and not (tmp_path / "ee.metrics.json").exists()
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def _lab_ur5(tmp_path: Path, *, elbow: float) -> Path:
    """Write the bundled UR5 URDF with links and joints prefixed "lab_", an elbow limit of
    +-elbow rad and a gripper finger after lab_tool0."""
    text = arm.bundled_urdf("ur5").read_text()
    text = re.sub(r'(<(?:link|joint) name="|<(?:parent|child) link=")', r"\1lab_", text)
    text = text.replace('lower="-3.14159265359" upper="3.14159265359"',
                        f'lower="{-elbow}" upper="{elbow}"')
    finger = """<link name="lab_finger"/>
  <joint name="lab_finger_joint" type="prismatic"><parent link="lab_tool0"/>
    <child link="lab_finger"/><axis xyz="0 1 0"/>
    <limit effort="10" lower="0" upper="0.04" velocity="0.1"/></joint>
</robot>"""
    path = tmp_path / "lab arm.urdf"
    path.write_text(text.replace("</robot>", finger))
    return path


@pytest.mark.parametrize("robot", ["ur3", "ur10"])
def test_other_bundled_arms_with_prefixed_joint_names(tmp_path: Path, robot: str) -> None:
    q = ur5.Q_HOME + np.random.default_rng(3).uniform(-0.5, 0.5, (5, 6))
    names = ("ur_gripper_joint", *("ur_" + j for j in reversed(ur5.JOINT_NAMES)))
    with RecordingWriter(tmp_path / "rec.mcap") as w:
        for i, qi in enumerate(q):
            t = 5 * S + i * 8_000_000
            w.write("/joint_states", JointState(t, t, names, (0.01, *qi[::-1]), (), ()))
    df, m = _run(tmp_path, f"ee_labels: {{robot: {robot}, joint_prefix: ur_}}")
    expected = arm.load(robot).fk(q)
    np.testing.assert_allclose(df.select("x", "y", "z").to_numpy(), expected, atol=1e-12)
    assert np.abs(expected - ur5.fk(q)).max() > 0.05  # not the UR5's answer
    np.testing.assert_array_equal(df.select(ur5.JOINT_NAMES).to_numpy(), q)
    assert m["robot"] == robot and m["joints"][0] == "ur_shoulder_pan_joint"
    assert m["dropped"] == {} and m["states_kept"] == 5


def test_custom_urdf_file_its_limits_frames_and_gripper(tmp_path: Path) -> None:
    urdf = _lab_ur5(tmp_path, elbow=2.0)
    q = ur5.Q_HOME + np.random.default_rng(4).uniform(-0.3, 0.3, (6, 6))
    q[3, 2] = 2.5  # inside the UR5's +-pi, outside this URDF's +-2.0
    names = ("lab_finger_joint", *("lab_" + j for j in ur5.JOINT_NAMES))
    with RecordingWriter(tmp_path / "rec.mcap") as w:
        for i, qi in enumerate(q):
            t = 5 * S + i * 8_000_000
            w.write("/joint_states", JointState(t, t, names, (0.02, *qi), (), ()))
    section = (f"ee_labels: {{robot: '{urdf}', ee_frame: lab_tool0, base_frame: lab_base_link, "
               "joint_prefix: ''}")
    df, m = _run(tmp_path, section)
    keep = [0, 1, 2, 4, 5]
    np.testing.assert_allclose(df.select("x", "y", "z").to_numpy(), ur5.fk(q[keep]), atol=1e-12)
    assert m["dropped"] == {"out_of_limits": 1} and m["frame"] == "lab_base_link"
    assert m["ee_frame"] == "lab_tool0" and m["robot"] == str(urdf)


def test_bad_robot_params_are_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    _write(tmp_path / "rec.mcap", np.zeros((2, 6)))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'><joint")
    err = _fail(tmp_path, f"ee_labels: {{robot: '{broken}'}}", capsys)
    assert f"{broken}: does not parse as a URDF (" in err
    urdf = _lab_ur5(tmp_path, elbow=3.0)
    err = _fail(tmp_path, f"ee_labels: {{robot: '{urdf}'}}", capsys)
    assert f"{urdf}: no frame 'tool0' (ee_frame); its links: lab_world, lab_base_link" in err
    section = f"ee_labels: {{robot: '{urdf}', ee_frame: lab_finger, base_frame: lab_base_link}}"
    err = _fail(tmp_path, section, capsys)
    assert "the chain lab_base_link -> lab_finger has 7 joints" in err and "holds 6" in err
    err = _fail(tmp_path, "ee_labels: {robot: ur5e}", capsys)
    assert "ee_labels.robot: unknown robot 'ur5e': expected one of ur3, ur5, ur10" in err
    err = _fail(tmp_path, f"ee_labels: {{robot: '{tmp_path / 'gone.urdf'}'}}", capsys)
    assert "gone.urdf: cannot read URDF (No such file or directory)" in err
