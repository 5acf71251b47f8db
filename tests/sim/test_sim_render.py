"""Renderers: the ArUco marker is found where it was drawn; the face texture lands on the mesh."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stages.core.geometry import FRONTAL, head_rotation, rx, ry, rz
from stages.sim import face, render
from stages.sim.marker import marker_corners_px

DETECTOR = cv2.aruco.ArucoDetector(
    cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
)


@pytest.mark.parametrize(
    ("tilt", "spin", "t", "blur"),
    [
        (0.0, 0.0, (0.0, 0.0, 0.3), (0.0, 0.0)),
        (30.0, 40.0, (0.05, -0.03, 0.6), (3.0, 1.0)),
        (-45.0, 160.0, (-0.1, 0.08, 1.0), (0.0, 2.0)),
    ],
)
def test_marker_is_detected_at_its_true_corners(
    tilt: float, spin: float, t: tuple, blur: tuple
) -> None:
    r = FRONTAL @ rx(tilt) @ rz(spin)  # marker z toward the camera, then tilted and spun
    k = render.camera_matrix(hfov_deg=render.HAND_HFOV_DEG)
    img = render.marker_image(
        r, np.array(t), k=k, marker_id=7, size_m=0.05, rng=np.random.default_rng(0), blur_px=blur
    )
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    corners, ids, _ = DETECTOR.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    assert ids is not None and ids.ravel().tolist() == [7]
    truth = marker_corners_px(r, np.array(t), k, 0.05)
    err = np.linalg.norm(corners[0].reshape(4, 2) - truth, axis=1)
    assert err.max() < 1.0 + 0.5 * np.hypot(*blur), err  # a blur streak moves corners


def test_marker_facing_away_is_not_drawn() -> None:
    r = ry(180.0) @ FRONTAL  # printed face away from the camera
    img = render.marker_image(
        r, np.array([0.0, 0.0, 0.5]), rng=np.random.default_rng(0), noise_sigma=0
    )
    ids = DETECTOR.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))[1]
    assert ids is None or len(ids) == 0


def test_face_is_textured_with_the_photo_at_the_landmarks() -> None:
    k = render.camera_matrix(hfov_deg=render.FACE_HFOV_DEG)
    img = render.face_image(
        0.0, 0.0, 0.0, distance_m=0.7, k=k, rng=np.random.default_rng(0), noise_sigma=0.0
    )
    m = face.face_model()
    r, t = head_rotation(0, 0, 0), np.array([0.0, 0.0, 0.7])
    uv = (m.vertices_m @ r.T + t) @ k.T
    uv = uv[:, :2] / uv[:, 2:]
    width = np.ptp(uv[:, 0])
    assert 150 < width < 250  # the brief's face size at the default distance
    # colours at projected landmarks match the photo at the same landmarks (texture mapping)
    pick = [1, 4, 33, 61, 133, 152, 199, 263, 291, 362]  # nose, eye corners, mouth, chin
    got = np.array([img[round(v), round(u)] for u, v in uv[pick]], dtype=float)
    want = np.array([m.texture[round(y), round(x)] for x, y in m.tex_xy[pick]], dtype=float)
    assert np.median(np.abs(got - want)) < 25
    assert img[5, 5].tolist() != got[0].tolist()


def test_face_rendering_is_deterministic_and_turns_with_yaw() -> None:
    a = render.face_image(2.0, -5.0, 25.0, rng=np.random.default_rng(5))
    b = render.face_image(2.0, -5.0, 25.0, rng=np.random.default_rng(5))
    c = render.face_image(2.0, -5.0, -25.0, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 2.0


def test_motion_blur_kernel_is_normalised_and_oriented() -> None:
    assert render.line_kernel(0.2, 0.1) is None
    k = render.line_kernel(8.0, 0.0)
    assert k is not None and abs(k.sum() - 1.0) < 1e-6
    rows = k.sum(axis=1)
    assert rows.argmax() == k.shape[0] // 2 and rows.max() > 0.8  # horizontal streak
