"""bench_vision's measuring parts: recording excerpts, and CPU time that counts worker processes."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np

from stages.bench import vision as bv
from stages.core.parallel import parallel_map
from stages.io.reader import open_recording
from stages.io.records import CompressedImage
from stages.io.roles import Roles


def _jpeg(grey: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((8, 8, 3), grey, np.uint8))
    assert ok
    return buf.tobytes()


def test_excerpt_keeps_the_first_face_frames_and_the_messages_among_them(tmp_path: Path) -> None:
    face = [_jpeg(10 * i) for i in range(6)]
    hand = [_jpeg(200 - 10 * i) for i in range(6)]
    src = bv.write_recording(tmp_path / "src.mcap", hand=hand, face_jpegs=face)
    roles = Roles()
    assert bv.excerpt(src, tmp_path / "cut.mcap", 4, roles) == 4
    with open_recording(tmp_path / "cut.mcap") as rec:
        counts = {c.topic: c.count for c in rec.channels()}
        got = [r.data for _raw, r, _e in rec.decoded([roles.face_image])
               if isinstance(r, CompressedImage)]  # fmt: skip
    assert got == face[:4]
    assert counts[roles.face_info] == 1 and counts[roles.tf_static] == 1
    # both cameras log at the same times, camera b first: its 5th frame precedes face frame 5
    assert counts[roles.hand_image] == 5
    assert bv.excerpt(src, tmp_path / "all.mcap", 50, roles) == 6  # fewer than asked: all


def test_tree_cpu_counts_the_workers_of_a_pool(tmp_path: Path) -> None:
    items = [40_000] * 6
    c0 = time.process_time()
    for n in items:
        math.factorial(n)
    inline = time.process_time() - c0
    bv._stop_forkserver()
    c0 = bv._tree_cpu_s()
    own0 = time.process_time()
    assert len(list(parallel_map(math.factorial, items, workers=2))) == len(items)
    bv._stop_forkserver()
    tree, own = bv._tree_cpu_s() - c0, time.process_time() - own0
    assert tree >= 0.8 * inline  # the workers' factorials are counted
    assert own < 0.5 * inline  # this process did not do them itself


def test_face_runtimes_compares_all_three_on_the_same_crops(monkeypatch) -> None:
    """Every installed runtime is timed and checked against cv2.dnn; auto's pick is reported."""
    from stages.sim import render
    from stages.vision import face

    rng = np.random.default_rng(3)
    img = render.face_image(5.0, -10.0, 15.0, distance_m=0.65, rng=rng, noise_sigma=2.0)
    tracker = face.FaceTracker(runtime="cv2")
    lm, _, _ = tracker.step(img)
    assert lm is not None and tracker.roi is not None
    out = bv.bench_face_runtimes([(img, tracker.roi)] * 2, repeats=1)
    assert out["compared"] == ["cv2", "litert", "openvino"]
    for rt in ("litert", "openvino"):
        assert 0 <= out[f"{rt}_max_landmark_disagreement_px"] < 0.5
        assert out[f"{rt}_landmarks_per_cpu_second"] > 0
    assert out["agree_within_0_5_px"] is True
    assert out["fastest_agreeing"] in out["compared"]
    assert out["chosen"] == "openvino"
    assert math.isclose(out["openvino_over_litert_cpu"],
                        out["openvino_landmarks_per_cpu_second"]
                        / out["litert_landmarks_per_cpu_second"], rel_tol=0.02)
    # without OpenVINO installed, the bench compares the two others, and auto takes cv2.dnn:
    # LiteRT cannot be pinned to one CPU level (stages.cpu)
    monkeypatch.setattr(face, "openvino_installed", lambda: False)
    out = bv.bench_face_runtimes([(img, tracker.roi)], repeats=1)
    assert out["compared"] == ["cv2", "litert"] and out["chosen"] == "cv2"
    assert "openvino_over_litert_cpu" not in out
