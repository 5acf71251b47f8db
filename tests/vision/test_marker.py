"""Marker search near the previous corners, and the edge refinement against rendered truth."""

from __future__ import annotations

import cv2
import numpy as np

from stages.core import geometry
from stages.sim import render
from stages.vision import marker

K = render.camera_matrix()


def _frame(t: np.ndarray, seed: int = 0) -> np.ndarray:
    img = render.marker_image(geometry.rx(195.0), t, k=K, rng=np.random.default_rng(seed))
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def test_search_near_previous_corners_and_fall_back() -> None:
    det = marker.make_detector()
    t = np.array([0.05, -0.02, 0.6])
    gray = _frame(t)
    full = marker.find_marker(det, gray, 7, 0.05, K)
    assert full is not None
    near = marker.find_marker(det, gray, 7, 0.05, K, near=full.corners + 3.0)
    assert near is not None
    assert np.abs(near.tvec - full.tvec).max() < 0.002  # metres
    # stale corners far from the marker: the window misses, the whole frame finds it
    far = np.array([[10.0, 10.0], [40.0, 10.0], [40.0, 40.0], [10.0, 40.0]])
    again = marker.find_marker(det, gray, 7, 0.05, K, near=far)
    assert again is not None and np.linalg.norm(again.tvec - t) < 0.005
    assert marker.search_box(far, gray.shape) == (0, 0, 88, 88)
    assert marker.find_marker(det, gray, 8, 0.05, K) is None  # another id is not ours


def test_edge_refinement_removes_the_inward_corner_bias() -> None:
    det = marker.make_detector()
    rv, _ = cv2.Rodrigues(geometry.rx(195.0))
    t = np.array([0.0, 0.0, 0.9])
    gray = _frame(t, seed=3)
    truth, _ = cv2.projectPoints(marker.object_points(0.05), rv, t, K, None)
    truth = truth.reshape(4, 2)
    sub = marker.detect(det, gray)[7]
    ref = marker.refine_by_edges(gray, sub)
    assert np.abs(ref - truth).max() < 0.1 < np.abs(sub - truth).max()
