"""Head pose on simulated camera-a frames against the rendered truth, and on a real photo."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stages.sim import render
from stages.vision import face


def _walk(rng: np.random.Generator, n: int, lim: np.ndarray) -> np.ndarray:
    """Return (n, 3) smooth (roll, pitch, yaw) degrees inside +-lim, like a head turning."""
    knots = rng.uniform(-lim, lim, size=(4, 3))
    s = np.linspace(0, 3, n)
    return np.column_stack([np.interp(s, np.arange(4), knots[:, j]) for j in range(3)])


@pytest.fixture(scope="module")
def tracked() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Track 3 sequences of 40 frames (blur 0-3 px, noise, 0.5-0.9 m); return truth, est, found."""
    rng = np.random.default_rng(11)
    k = render.camera_matrix()
    tracker = face.FaceTracker()
    truth, est, found = [], [], []
    for _ in range(3):
        tracker.reset()
        dist = rng.uniform(0.5, 0.9)
        for roll, pitch, yaw in _walk(rng, 40, np.array([15.0, 20.0, 30.0])):
            img = render.face_image(
                roll,
                pitch,
                yaw,
                distance_m=dist,
                k=k,
                rng=rng,
                blur_px=float(rng.uniform(0, 3)),
                noise_sigma=2.0,
                offset_m=(float(rng.uniform(-0.05, 0.05)), 0.0),
            )
            lm, _, _ = tracker.step(img)
            pose = None if lm is None else face.solve_head_pose(lm, k)
            truth.append((roll, pitch, yaw))
            found.append(pose is not None)
            est.append((pose.roll, pose.pitch, pose.yaw) if pose else (np.nan,) * 3)
    return np.array(truth), np.array(est), np.array(found)


def test_median_error_within_2_deg_and_face_found(tracked) -> None:
    truth, est, found = tracked
    assert found.mean() >= 0.99, f"face found in {found.mean():.1%}"
    err = np.abs(est[found] - truth[found])
    med = np.median(err, axis=0)
    print(
        f"\nhead pose median |error| roll {med[0]:.2f} pitch {med[1]:.2f} yaw {med[2]:.2f} deg"
        f" (p95 {np.percentile(err, 95, axis=0).round(2)}), found {found.mean():.1%}"
    )
    assert np.all(med <= 2.0), med


def test_yaw_error_curve_to_60_deg() -> None:
    """Record the yaw error curve (fresh detection per frame) and bound its central part."""
    rng = np.random.default_rng(12)
    k = render.camera_matrix()
    curve = {}
    for yaw in range(-60, 61, 15):
        lm = face.landmarks(render.face_image(0.0, 5.0, float(yaw), k=k, rng=rng))
        assert lm is not None, f"no face at yaw {yaw}"
        pose = face.solve_head_pose(lm, k)
        assert pose is not None
        curve[yaw] = (pose.roll, pose.pitch - 5.0, pose.yaw - yaw)
    print("\nyaw error curve (deg): " + ", ".join(f"{y}: {e[2]:+.1f}" for y, e in curve.items()))
    assert all(abs(e[2]) <= 3.0 for y, e in curve.items() if abs(y) <= 30)
    assert all(abs(e[2]) <= 12.0 for e in curve.values())  # degrades, but stays a head turn


def test_real_photo_rotated_in_plane() -> None:
    """skimage astronaut rotated about the principal point: roll follows, pitch and yaw steady."""
    from skimage import data

    img = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    side = 900  # pad so that no rotation cuts the face
    canvas = np.zeros((side, side, 3), np.uint8)
    o = (side - img.shape[0]) // 2
    canvas[o : o + img.shape[0], o : o + img.shape[1]] = img
    k = np.array([[700.0, 0, side / 2], [0, 700.0, side / 2], [0, 0, 1]])
    poses = {}
    for deg in range(-60, 61, 20):
        m = cv2.getRotationMatrix2D((side / 2, side / 2), deg, 1.0)
        lm = face.landmarks(cv2.warpAffine(canvas, m, (side, side), flags=cv2.INTER_LINEAR))
        assert lm is not None, f"no face at {deg} deg"
        pose = face.solve_head_pose(lm, k)
        assert pose is not None
        poses[deg] = np.array([pose.roll, pose.pitch, pose.yaw])
    base = poses[0]
    for deg, p in poses.items():
        # cv2 turns the picture counter-clockwise for deg > 0: roll (clockwise positive) drops
        assert abs(p[0] - (base[0] - deg)) <= 1.0, (deg, p, base)
    spread = np.ptp(np.array(list(poses.values()))[:, 1:], axis=0)
    assert np.all(spread <= 1.0), f"pitch/yaw spread {spread}"
