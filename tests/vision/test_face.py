"""Face detector and landmark plumbing: crops, NMS, detection on a real photo, no-face frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import data

from stages.vision import face


def test_roi_affine_maps_crop_centre_and_axes() -> None:
    roi = face.Roi(cx=100.0, cy=50.0, size=64.0, angle=np.pi / 2)
    m = roi.crop_to_image(256)
    centre = m @ np.array([128.0, 128.0, 1.0])
    np.testing.assert_allclose(centre, [100.0, 50.0])
    # crop x axis runs along the image's +y when the face is turned a quarter clockwise
    step = m @ np.array([129.0, 128.0, 1.0]) - centre
    np.testing.assert_allclose(step, [0.0, 0.25], atol=1e-12)


def test_nms_keeps_best_of_overlapping() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30]], dtype=float)
    keep = face._nms(boxes, np.array([0.7, 0.9, 0.8]), 0.3)
    assert keep == [1, 2]


@pytest.mark.parametrize("runtime", ["cv2", "litert", "openvino"])
def test_detects_the_astronaut_and_finds_nothing_on_a_blank_image(runtime: str) -> None:
    img = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    tracker = face.FaceTracker(runtime=runtime)
    assert tracker.runtime == runtime
    dets = tracker.detect(img)
    assert len(dets) == 1 and dets[0].score > 0.8
    x0, y0, x1, y1 = dets[0].box
    assert 150 < (x0 + x1) / 2 < 300 and 60 < (y0 + y1) / 2 < 190  # her face, not the suit
    lm = face.landmarks(img)
    assert lm is not None and lm.shape == (468, 3)
    nose = lm[1, :2]
    assert x0 < nose[0] < x1 and y0 < nose[1] < y1
    blank = np.full((480, 640, 3), 128, np.uint8)
    assert face.landmarks(blank) is None
    # tracking: a second frame reuses the crop (no detector run)
    tracker.reset()
    _, _, first = tracker.step(img)
    _, score, second = tracker.step(img)
    assert first and not second and score > 0.9
