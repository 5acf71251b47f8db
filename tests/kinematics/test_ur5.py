"""UR5 kinematics: vectorised FK equals pinocchio and the UR5 DH parameters; IK; joint names."""

from __future__ import annotations

import numpy as np
import pytest

from stages.kinematics import arm, ur5

# UR5 DH parameters (Universal Robots), metres and radians.
D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
RZ_PI = np.diag([-1.0, -1.0, 1.0])  # DH base -> base_link: a turn by pi about z, made explicit


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Return tool0 in base_link (N, 3) m from the DH chain, vectorised over N configurations."""
    n = q.shape[0]
    t = np.broadcast_to(np.eye(4), (n, 4, 4))
    for i in range(6):
        c, s = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = np.cos(ALPHA[i]), np.sin(ALPHA[i])
        m = np.zeros((n, 4, 4))
        m[:, 0] = np.stack([c, -s * ca, s * sa, A[i] * c], 1)
        m[:, 1] = np.stack([s, c * ca, -c * sa, A[i] * s], 1)
        m[:, 2, 1:] = (sa, ca, D[i])
        m[:, 3, 3] = 1.0
        t = t @ m
    return t[:, :3, 3] @ RZ_PI.T


def test_fk_matches_dh_parameters_over_1000_configurations() -> None:
    q = np.random.default_rng(4).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    assert np.abs(ur5.fk(q) - dh_fk(q)).max() <= 1e-9


def test_fk_matches_pinocchio() -> None:
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (200, 6))
    data = ur5.model().createData()
    ref = np.stack([ur5.fk_pinocchio(x, data) for x in q])
    assert np.abs(ur5.fk(q) - ref).max() <= 1e-12


def test_zero_configuration_by_hand() -> None:
    # Arm along +x of base_link (-x of the DH base): x = -(a2 + a3), y = d4 + d6, z = d1 - d5.
    expected = [0.81725, 0.19145, 0.089159 - 0.09465]
    np.testing.assert_allclose(ur5.fk(np.zeros(6)), expected, atol=1e-12)


def test_frames_are_the_urdf_base_link_and_tool0() -> None:
    m = ur5.model()
    base = m.frames[m.getFrameId("base_link")].placement
    dh_base = m.frames[m.getFrameId("base")].placement
    np.testing.assert_allclose(base.homogeneous, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(dh_base.rotation, RZ_PI, atol=1e-9)


def test_fk_shapes() -> None:
    assert ur5.fk(np.zeros(6)).shape == (3,)
    assert ur5.fk(np.zeros((4, 6))).shape == (4, 3)
    with pytest.raises(ur5.KinematicsError):
        ur5.fk(np.zeros((4, 5)))


def test_ik_reaches_targets_deterministically() -> None:
    rng = np.random.default_rng(6)
    q_true = ur5.Q_HOME + rng.uniform(-0.6, 0.6, (20, 6))
    for target in ur5.fk(q_true):
        q = ur5.ik(target)
        assert np.linalg.norm(ur5.fk(q) - target) < 1e-6
        np.testing.assert_array_equal(q, ur5.ik(target))
        assert np.all(np.abs(q) <= np.pi)


def test_ik_from_a_start_stays_close_to_it() -> None:
    q0 = ur5.Q_HOME + 0.1
    q = ur5.ik(ur5.fk(q0 + 0.01), q0)
    assert np.abs(q - (q0 + 0.01)).max() < 0.05


def test_ik_unreachable_raises() -> None:
    with pytest.raises(ur5.UnreachableError, match="cannot reach"):
        ur5.ik(np.array([2.0, 0.0, 0.3]))


def test_joint_vector_by_name() -> None:
    names = ("wrist_3_joint", "gripper", *reversed(ur5.JOINT_NAMES[:-1]))
    positions = (6.0, 99.0, 5.0, 4.0, 3.0, 2.0, 1.0)
    np.testing.assert_array_equal(ur5.joint_vector(names, positions), [1, 2, 3, 4, 5, 6])
    with pytest.raises(ur5.KinematicsError, match="elbow_joint"):
        ur5.joint_vector(("shoulder_pan_joint",), (0.0,))
    with pytest.raises(ur5.KinematicsError, match="2 names but 1"):
        ur5.joint_vector(("a", "b"), (0.0,))


def test_rotation_about_an_unaligned_axis_is_rodrigues() -> None:
    k = np.array([1.0, 2.0, 2.0]) / 3.0
    angle = np.array([0.3, -1.2])
    v = [np.array([0.1, 0.5]), np.array([-0.4, 0.2]), np.array([0.9, 0.0])]
    got = np.stack(arm._rotate(k, np.cos(angle), np.sin(angle), v), axis=1)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    for i, a in enumerate(angle):
        r = np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx
        np.testing.assert_allclose(got[i], r @ np.array([x[i] for x in v]), atol=1e-15)
