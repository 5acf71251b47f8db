"""Batched landmark runs: the same bytes as one crop at a time, and step_many as step()."""

from __future__ import annotations

import numpy as np
import pytest

from stages.sim import render
from stages.vision import face

POSES = [
    (0, 0, 0, 0.6), (10, -15, 25, 0.8), (-12, 18, -30, 0.5), (5, 8, 12, 0.7), (-3, -6, -9, 0.65)
]  # fmt: skip


def _frames(seed: int, poses: list[tuple[float, float, float, float]]) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    k = render.camera_matrix()
    return [
        render.face_image(r, p, y, distance_m=d, k=k, rng=rng, noise_sigma=2.0)
        for r, p, y, d in poses
    ]


@pytest.fixture(scope="module")
def tracker() -> face.FaceTracker:
    t = face.FaceTracker(runtime="openvino", batch=4)
    assert t._mesh.batch == 4
    return t


def test_batched_model_runs_give_the_bytes_of_single_runs(tracker: face.FaceTracker) -> None:
    """6 crops: one full batch of 4, then 2 in a batch whose other slots hold older crops."""
    images = _frames(1, [*POSES, (2, 4, -20, 0.75)])
    rois = []
    for img in images:
        tracker.reset()
        lm, _, _ = tracker.step(img)
        assert lm is not None and tracker.roi is not None
        rois.append(tracker.roi)
    single = [tracker.landmarks_in(img, roi) for img, roi in zip(images, rois, strict=True)]
    for order in (list(range(6)), [5, 3, 1, 0, 2, 4]):  # each crop in another batch slot
        many = tracker.landmarks_many([images[i] for i in order], [rois[i] for i in order])
        for i, (lm, score) in zip(order, many, strict=True):
            assert np.array_equal(lm, single[i][0]) and score == single[i][1]
    assert tracker._mesh._batched is not None  # the batched request did run


@pytest.mark.parametrize("runtime", ["openvino", "litert", "cv2"])
def test_step_many_matches_each_stream_tracked_alone(runtime: str) -> None:
    """Streams of different lengths, two losing their face for a frame: step()'s results.

    LiteRT and cv2.dnn run a batch's crops one at a time; OpenVINO as one batch.
    """
    tracker = face.FaceTracker(runtime=runtime, batch=4)
    faces = _frames(2, POSES)
    empty = render.plain_background()
    streams = [
        [faces[0], faces[1], faces[2], faces[3]],
        [faces[4], empty, faces[0], faces[1]],  # lost, then re-detected
        [faces[2], faces[3]],
        [empty, faces[1], faces[4], faces[2]],
        [faces[1], faces[0], faces[3]],
    ]
    alone = []
    for frames in streams:
        tracker.reset()
        alone.append([tracker.step(img) for img in frames])
    rois: list[face.Roi | None] = [None] * len(streams)
    together: list[list[tuple[np.ndarray | None, float, bool]]] = [[] for _ in streams]
    for j in range(max(len(s) for s in streams)):
        live = [c for c, s in enumerate(streams) if j < len(s)]
        res, nxt = tracker.step_many([streams[c][j] for c in live], [rois[c] for c in live])
        for c, r, roi in zip(live, res, nxt, strict=True):
            together[c].append(r)
            rois[c] = roi
    redetected = 0
    for a_stream, b_stream in zip(alone, together, strict=True):
        assert len(a_stream) == len(b_stream)
        for (lm_a, s_a, re_a), (lm_b, s_b, re_b) in zip(a_stream, b_stream, strict=True):
            assert (lm_a is None) == (lm_b is None) and s_a == s_b and re_a == re_b
            if lm_a is not None:
                assert np.array_equal(lm_a, lm_b)
            redetected += re_a
    # every stream's first frame, the frames after the empty ones, and the empty ones themselves
    assert redetected == 5 + 2 + 1
