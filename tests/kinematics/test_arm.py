"""kinematics.arm: bundled UR arms against their DH parameters; a custom URDF; bad URDFs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from stages.kinematics import arm, ur5

# Universal Robots' published DH parameters (metres): d1, a2, a3, d4, d5, d6; alpha is the same
# for the three arms: (pi/2, 0, 0, pi/2, -pi/2, 0).
DH = {
    "ur3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "ur5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "ur10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
}
ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
# The ROS URDFs' base_link is the DH base (the URDF frame `base`) turned by pi about z.
RZ_PI = np.diag([-1.0, -1.0, 1.0])


def dh_fk(robot: str, q: np.ndarray) -> np.ndarray:
    """Return the DH flange origin (N, 3) m in the DH base, from the standard DH table."""
    d1, a2, a3, d4, d5, d6 = DH[robot]
    d, a = (d1, 0.0, 0.0, d4, d5, d6), (0.0, a2, a3, 0.0, 0.0, 0.0)
    n = q.shape[0]
    t = np.broadcast_to(np.eye(4), (n, 4, 4))
    for i in range(6):
        c, s = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = np.cos(ALPHA[i]), np.sin(ALPHA[i])
        m = np.zeros((n, 4, 4))
        m[:, 0] = np.stack([c, -s * ca, s * sa, a[i] * c], 1)
        m[:, 1] = np.stack([s, c * ca, -c * sa, a[i] * s], 1)
        m[:, 2, 1:] = (sa, ca, d[i])
        m[:, 3, 3] = 1.0
        t = t @ m
    return t[:, :3, 3]


def _configs(seed: int, n: int = 40) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-2 * np.pi, 2 * np.pi, (n, 6))


@pytest.mark.parametrize("robot", ["ur3", "ur5", "ur10"])
def test_bundled_arm_matches_its_dh_parameters_in_base_link(robot: str) -> None:
    a = arm.load(robot)
    assert a.joint_names == ur5.JOINT_NAMES and a.base_frame == "base_link"
    q = _configs(len(robot))
    err = np.abs(a.fk(q) - dh_fk(robot, q) @ RZ_PI.T).max()
    assert err <= 1e-6, f"{robot}: {err:.2e} m"
    assert np.abs(a.fk(q) - dh_fk(robot, q)).max() > 0.1  # without the turn: not base_link


@pytest.mark.parametrize("robot", ["ur3", "ur5", "ur10"])
def test_base_frame_base_is_the_dh_base(robot: str) -> None:
    # the URDF's own `base` frame is the DH base: no rotation needed there
    a = arm.load(robot, base_frame="base")
    q = _configs(10 + len(robot))
    assert np.abs(a.fk(q) - dh_fk(robot, q)).max() <= 1e-6
    m = a.model
    turn = m.frames[m.getFrameId("base")].placement.rotation
    np.testing.assert_allclose(turn, RZ_PI, atol=1e-9)


@pytest.mark.parametrize("robot", ["ur3", "ur5", "ur10"])
def test_bundled_fk_matches_pinocchio_and_limits_come_from_the_urdf(robot: str) -> None:
    a = arm.load(robot)
    q = _configs(20 + len(robot))
    data = a.model.createData()
    ref = np.stack([a.fk_pinocchio(x, data) for x in q])
    assert np.abs(a.fk(q) - ref).max() <= 1e-12
    # ROS-Industrial URDFs: +-2 pi everywhere but the elbow, +-pi
    np.testing.assert_allclose(a.upper, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3, atol=1e-9)
    np.testing.assert_array_equal(a.lower, -a.upper)


def test_ur5_module_is_the_bundled_ur5() -> None:
    q = _configs(3)
    np.testing.assert_array_equal(ur5.fk(q), arm.load("ur5").fk(q))
    assert arm.resolve("ur5").name == "ur5_robot.urdf" and arm.resolve("ur5").is_file()


def prefixed_ur5(
    tmp_path: Path, prefix: str = "ur_", *, world_xyz: str = "0 0 0", elbow: float | None = None
) -> Path:
    """Write the bundled UR5 URDF with every link and joint prefixed and a gripper after tool0."""
    text = arm.bundled_urdf("ur5").read_text()
    text = re.sub(r'(<(?:link|joint) name=")', rf"\1{prefix}", text)
    text = re.sub(r'(<(?:parent|child) link=")', rf"\1{prefix}", text)
    text = re.sub(r'(<joint name="[^"]*world_joint".*?<origin rpy="[^"]*" xyz=")[^"]*',
                  rf"\g<1>{world_xyz}", text, flags=re.S)
    if elbow is not None:
        text = text.replace('lower="-3.14159265359" upper="3.14159265359"',
                            f'lower="{-elbow}" upper="{elbow}"')
    gripper = f"""
  <link name="{prefix}finger"/>
  <joint name="{prefix}finger_joint" type="prismatic">
    <parent link="{prefix}tool0"/><child link="{prefix}finger"/>
    <origin rpy="0 0 0" xyz="0 0.01 0.05"/><axis xyz="0 1 0"/>
    <limit effort="10" lower="0" upper="0.04" velocity="0.1"/>
  </joint>
</robot>"""
    path = tmp_path / "lab_ur5.urdf"
    path.write_text(text.replace("</robot>", gripper))
    return path


def test_custom_urdf_with_prefix_gripper_and_offset_root(tmp_path: Path) -> None:
    path = prefixed_ur5(tmp_path, world_xyz="0.5 -0.2 0.8")  # arm on a table in `world`
    a = arm.load(str(path), "ur_tool0", "ur_base_link")
    assert a.joint_names == tuple("ur_" + j for j in ur5.JOINT_NAMES)  # no finger joint
    q = _configs(7)
    np.testing.assert_allclose(a.fk(q), ur5.fk(q), atol=1e-12)  # in base_link, not world
    in_world = arm.load(str(path), "ur_tool0", "ur_world").fk(q)
    np.testing.assert_allclose(in_world, ur5.fk(q) + np.array([0.5, -0.2, 0.8]), atol=1e-12)


def test_prismatic_joint_on_the_chain(tmp_path: Path) -> None:
    a = arm.load(str(prefixed_ur5(tmp_path)), "ur_finger", "ur_base_link")
    assert len(a.joint_names) == 7 and a.chain.prismatic.tolist() == [False] * 6 + [True]
    assert (a.lower[-1], a.upper[-1]) == (0.0, 0.04)
    q = np.hstack([_configs(8), np.linspace(0, 0.04, 40)[:, None]])
    data = a.model.createData()
    ref = np.stack([a.fk_pinocchio(x, data) for x in q])
    assert np.abs(a.fk(q) - ref).max() <= 1e-12


def test_continuous_and_unaligned_joints(tmp_path: Path) -> None:
    path = tmp_path / "odd.urdf"
    path.write_text("""<robot name="odd"><link name="base_link"/><link name="b"/><link name="tip"/>
  <joint name="spin" type="continuous"><parent link="base_link"/><child link="b"/>
    <origin rpy="0.1 0.2 0.3" xyz="0 0 0.1"/><axis xyz="0 0.6 0.8"/></joint>
  <joint name="slide" type="prismatic"><parent link="b"/><child link="tip"/>
    <origin rpy="0 0 0" xyz="0.2 0 0"/><axis xyz="0.6 0 -0.8"/>
    <limit effort="1" lower="-0.5" upper="0.5" velocity="1"/></joint>
</robot>""")
    a = arm.load(str(path), "tip")
    assert a.joint_names == ("spin", "slide") and a.lower[0] == -np.inf
    q = np.random.default_rng(9).uniform(-4, 4, (30, 2))
    data = a.model.createData()
    ref = np.stack([a.fk_pinocchio(x, data) for x in q])
    assert np.abs(a.fk(q) - ref).max() <= 1e-12
    # at zero: the tip is 0.2 m along spin's frame x, which the origin's rpy turns
    c, s = np.cos, np.sin
    ry, rz = 0.2, 0.3  # (roll 0.1 does not move the x axis)
    x_axis = [c(rz) * c(ry), s(rz) * c(ry), -s(ry)]  # first column of Rz Ry Rx
    expected = 0.2 * np.array(x_axis) + np.array([0, 0, 0.1])
    np.testing.assert_allclose(a.fk(np.zeros(2)), expected, atol=1e-15)


def test_joint_index_by_name_with_prefix() -> None:
    a = arm.load("ur5")
    names = ("gripper", *("ur_" + j for j in reversed(ur5.JOINT_NAMES)))
    np.testing.assert_array_equal(a.joint_index(names, "ur_"), [6, 5, 4, 3, 2, 1])
    with pytest.raises(arm.MissingJointError, match="ur_shoulder_pan_joint") as info:
        a.joint_index(names[:-1], "ur_")
    assert info.value.missing == ("ur_shoulder_pan_joint",)


def test_rotation_about_an_unaligned_axis_is_rodrigues() -> None:
    k = np.array([1.0, 2.0, 2.0]) / 3.0
    angle = np.array([0.3, -1.2])
    v = [np.array([0.1, 0.5]), np.array([-0.4, 0.2]), np.array([0.9, 0.0])]
    got = np.stack(arm._rotate(k, np.cos(angle), np.sin(angle), v), axis=1)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    for i, a in enumerate(angle):
        r = np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx
        np.testing.assert_allclose(got[i], r @ np.array([x[i] for x in v]), atol=1e-15)


def test_urdf_that_does_not_parse(tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link")
    with pytest.raises(arm.UrdfError, match=r"broken\.urdf: does not parse as a URDF \(.*XML"):
        arm.load(str(bad))
    assert capfd.readouterr().err == ""  # urdfdom's own print is kept for the message
    no_limits = tmp_path / "limits.urdf"
    no_limits.write_text("""<robot name="x"><link name="a"/><link name="b"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
</robot>""")
    with pytest.raises(arm.UrdfError, match=r"limits\.urdf: .*\[j1\] .* does not specify limits"):
        arm.load(str(no_limits))


def test_urdf_that_lacks_the_frames(tmp_path: Path) -> None:
    path = prefixed_ur5(tmp_path)
    with pytest.raises(arm.UrdfError, match=r"lab_ur5\.urdf: no frame 'tool0' \(ee_frame\); "
                       r"its links: .*ur_tool0"):
        arm.load(str(path))
    with pytest.raises(arm.UrdfError, match=r"no frame 'base_link' \(base_frame\)"):
        arm.load(str(path), "ur_tool0")
    with pytest.raises(arm.UrdfError, match="'ur_tool0' moves with joint 'ur_wrist_3_joint'"):
        arm.load(str(path), "ur_finger", "ur_tool0")


def test_unreadable_unknown_and_unsupported(tmp_path: Path) -> None:
    with pytest.raises(arm.UrdfError, match=r"nope\.urdf: cannot read URDF \(No such file"):
        arm.load(str(tmp_path / "nope.urdf"))
    (tmp_path / "dir.urdf").mkdir()
    with pytest.raises(arm.UrdfError, match="not a regular file"):
        arm.load(str(tmp_path / "dir.urdf"))
    with pytest.raises(arm.KinematicsError, match="unknown robot 'ur5e': expected one of ur3"):
        arm.load("ur5e")
    planar = tmp_path / "planar.urdf"
    planar.write_text("""<robot name="x"><link name="base_link"/><link name="b"/>
  <joint name="floor" type="planar"><parent link="base_link"/><child link="b"/>
    <axis xyz="0 0 1"/></joint></robot>""")
    with pytest.raises(arm.UrdfError, match="joint 'floor' is a JointModelPlanar; only revolute"):
        arm.load(str(planar), "b")
