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


def test_noise_bank_applies_light_and_noise_in_one_pass() -> None:
    rng = np.random.default_rng(3)
    bank = render.NoiseBank(rng, 2.0)
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    dy, dx = (int(v) for v in np.random.default_rng(9).integers(0, bank.margin, size=2))
    got = bank.apply(frame, np.random.default_rng(9), 1.2, -3.0)
    noise = bank.noise[dy : dy + 480, dx : dx + 640].astype(float) - 128.0
    want = np.clip(np.round(frame * 1.2 - 3.0 + noise), 0, 255)
    assert np.abs(got - want).max() <= 1 and np.mean(got != want) < 0.01
    flat = np.full((480, 640, 3), 100, dtype=np.uint8)
    plain = bank.apply(flat, np.random.default_rng(9)).astype(float) - 100.0  # gain 1, offset 0
    np.testing.assert_array_equal(plain, noise)  # exact: frame + noise
    assert abs(plain.std() - 2.0 * np.hypot(1.0, 0.35)) < 0.1  # luma + chroma noise, sigma 2


def test_over_composites_premultiplied_bgra() -> None:
    from stages.sim.composite import over

    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (60, 70, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, (50, 40, 1))
    colour = (rng.integers(0, 256, (50, 40, 3)) * alpha / 255).astype(np.uint8)
    want = frame[5:55, 10:50] * (1 - alpha / 255.0) + colour
    over(frame[5:55, 10:50], np.dstack([colour, alpha.astype(np.uint8)]))  # in place
    assert np.abs(frame[5:55, 10:50] - want).max() <= 1
    on = alpha > 127  # a binary patch (premultiplied: no colour where alpha is 0)
    binary = np.dstack([np.where(on, colour, 0), np.where(on, 255, 0)]).astype(np.uint8)
    before = frame.copy()
    over(frame[5:55, 10:50], binary)
    np.testing.assert_array_equal(frame[5:55, 10:50], np.where(on, colour, before[5:55, 10:50]))


def test_texture_table_maps_each_triangle_onto_its_photo_corners() -> None:
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 200, (50, 3, 2))
    tex = rng.uniform(0, 500, (50, 3, 2))
    n = rng.normal(size=(50, 3))
    table = face._texture_table(p, tex, n / np.linalg.norm(n, axis=1, keepdims=True))
    assert table.shape == (51, 7) and not table[-1].any()  # the last row: no triangle
    a = table[:-1, :6].astype(float).reshape(50, 2, 3)
    got = np.einsum("tij,tkj->tki", a, np.concatenate([p, np.ones((50, 3, 1))], axis=2))
    np.testing.assert_allclose(got, tex, atol=0.05)  # float32 coefficients
    assert (table[:-1, 6] >= 0.72).all() and (table[:-1, 6] <= 1.05 + 1e-6).all()


def test_face_cache_stays_within_its_tolerance_of_an_exact_render() -> None:
    k = render.camera_matrix(hfov_deg=render.FACE_HFOV_DEG)
    bg = render.plain_background()
    cache = face.FaceCache(tol_px=0.5, max_turn_deg=1.5)
    t, torso = np.array([0.02, -0.01, 0.7]), np.array([0.0, 0.2, 0.76])
    yaws = np.concatenate([np.linspace(10.0, 11.0, 20), [30.0]])  # slow sway, then a turn
    diffs = []
    for yaw in yaws:
        exact, cached = bg.copy(), bg.copy()
        face.draw_face(exact, head_rotation(1.0, -4.0, yaw), t, k, torso_m=torso)
        cache.draw(cached, head_rotation(1.0, -4.0, yaw), t, k, torso_m=torso)
        diffs.append(np.abs(exact.astype(int) - cached).mean(axis=2))
        if yaw in (10.0, 30.0):  # a render, not a warp: the exact image
            np.testing.assert_array_equal(exact, cached)
    assert 2 <= cache.renders < len(yaws) // 2  # most frames are warps of a render
    face_px = np.abs(bg.astype(int) - exact).max(axis=2) > 0
    worst = max(float(d[face_px].mean()) for d in diffs)
    assert worst < 3.0, worst  # grey levels, over the face: a sub-pixel shift of its edges


def test_finish_blurs_what_the_light_saturates_as_lit_then_blurred() -> None:
    frame = np.full((480, 640, 3), 30, dtype=np.uint8)
    frame[200:300, 300:400] = 238  # a marker's white square
    box = (280, 180, 420, 320)
    got = render.finish(
        frame.copy(), rng=np.random.default_rng(0), noise=None, noise_sigma=0.0, box=box,
        gain=1.3, offset=-2.0,
    )  # fmt: skip
    lit = np.clip(np.round(frame * 1.3 - 2.0), 0, 255).astype(np.uint8)  # 238 saturates
    want = lit.copy()
    want[176:324, 276:424] = cv2.GaussianBlur(lit[176:324, 276:424], (0, 0), 0.6)
    assert np.abs(got.astype(int) - want).max() <= 2
    edge = got[250, 295:305, 1].astype(int)  # across the square's left edge
    np.testing.assert_allclose(edge, want[250, 295:305, 1], atol=2)  # the edge stays put
