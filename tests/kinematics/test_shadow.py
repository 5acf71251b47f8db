"""Shadow Hand fingertips: hand-checked DH cases."""

from __future__ import annotations

import numpy as np
import pytest

from stages.kinematics.rokoko import SHADOW_JOINTS, GloveError
from stages.kinematics.shadow import FINGERS, fingertip_error_mm, fingertips

COL = {j: i for i, j in enumerate(SHADOW_JOINTS)}
R2 = np.sqrt(0.5)


def pose(**deg: float) -> np.ndarray:
    a = np.zeros(24)
    for joint, value in deg.items():
        a[COL[joint]] = value
    return a


def test_all_zeros() -> None:
    tips = fingertips(pose())
    # Fingers: x = 34 + a1 + 45 + 25 + 26, y = -d1 (FF, MF) or -d1 of Table 6 (RF, LF), z = 0.
    expected = {"FF": (225, -34, 0), "MF": (229, -12, 0), "RF": (225, 12, 0), "LF": (216, 34, 0)}
    # Thumb: 32 along x, then 44.7 + 38 + 32 + 27.5 mm along (1, -1, 0)/sqrt(2).
    expected["TH"] = (32 + 142.2 * R2, -142.2 * R2, 0)
    for k, finger in enumerate(FINGERS):
        np.testing.assert_allclose(tips[k], expected[finger], atol=1e-9)


def test_ff3_90_points_the_finger_along_z() -> None:
    tips = fingertips(pose(FF3=90))
    np.testing.assert_allclose(tips[0], (34 + 95, -34, 45 + 25 + 26), atol=1e-9)
    np.testing.assert_allclose(tips[1:], fingertips(pose())[1:], atol=1e-12)


def test_ff1_90_bends_only_the_last_link() -> None:
    np.testing.assert_allclose(fingertips(pose(FF1=90))[0], (34 + 95 + 45 + 25, -34, 26), atol=1e-9)


def test_wr2_90_turns_every_finger_about_frame0_z() -> None:
    base = fingertips(pose())
    turned = fingertips(pose(WR2=90))
    # theta_WRJ2 is the first DH angle: a rotation about z0 maps (x, y, z) -> (-y, x, z).
    np.testing.assert_allclose(turned[:, 0], -base[:, 1], atol=1e-9)
    np.testing.assert_allclose(turned[:, 1], base[:, 0], atol=1e-9)


def test_lf5_does_not_move_a_tip_and_error_is_zero_for_equal_inputs() -> None:
    np.testing.assert_allclose(fingertips(pose(LF5=30)), fingertips(pose()), atol=1e-12)
    a = np.random.default_rng(0).uniform(-60, 60, (8, 24))
    assert fingertip_error_mm(a, a).shape == (8, 5)
    assert np.abs(fingertip_error_mm(a, a)).max() == 0.0
    err = fingertip_error_mm(pose(FF1=90)[None], pose()[None])
    assert err[0, 0] == pytest.approx(26 * np.sqrt(2))


def test_bad_shape() -> None:
    with pytest.raises(GloveError):
        fingertips(np.zeros((3, 23)))
