"""The face models on LiteRT against cv2.dnn: same landmarks and detections, runtime choice."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage import data

from stages.core.errors import ParamsError
from stages.io.roles import Roles
from stages.pipeline import head_pose as hp
from stages.sim import render
from stages.vision import face


@pytest.fixture(scope="module")
def trackers() -> tuple[face.FaceTracker, face.FaceTracker]:
    """Return (cv2.dnn tracker, LiteRT tracker)."""
    return face.FaceTracker(runtime="cv2"), face.FaceTracker(runtime="litert")


def _frames() -> list[np.ndarray]:
    """Return the astronaut photo and simulated camera-a frames (turned, blurred, noisy)."""
    rng = np.random.default_rng(5)
    k = render.camera_matrix()
    sim = [
        render.face_image(r, p, y, distance_m=d, k=k, rng=rng, blur_px=b, noise_sigma=2.0)
        for r, p, y, d, b in [(0, 0, 0, 0.6, 0), (10, -15, 25, 0.8, 2), (-12, 18, -30, 0.5, 3)]
    ]
    return [cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR), *sim]


def test_landmarks_agree_within_half_a_pixel(trackers) -> None:
    cv, lite = trackers
    assert (cv.runtime, lite.runtime) == ("cv2", "litert")
    worst = 0.0
    for img in _frames():
        cv.reset()
        lm, _, _ = cv.step(img)
        assert lm is not None and cv.roi is not None
        a, score_a = cv.landmarks_in(img, cv.roi)  # the same crop on both runtimes
        b, score_b = lite.landmarks_in(img, cv.roi)
        assert score_a > 0.9 and abs(score_a - score_b) < 1e-3
        worst = max(worst, float(np.abs(a[:, :2] - b[:, :2]).max()))
    assert worst < 0.5, f"landmarks differ by up to {worst:.4f} px"


def test_tracking_from_detection_agrees(trackers) -> None:
    """A whole step (detector, crop refinement, landmarks) ends on the same mesh on both."""
    cv, lite = trackers
    img = _frames()[0]
    da, db = cv.detect(img), lite.detect(img)
    assert len(da) == len(db) == 1
    np.testing.assert_allclose(db[0].box, da[0].box, atol=0.5)
    cv.reset()
    lite.reset()
    (a, _, red_a), (b, _, red_b) = cv.step(img), lite.step(img)
    assert red_a and red_b and a is not None and b is not None
    assert np.abs(a[:, :2] - b[:, :2]).max() < 0.5


def test_auto_picks_litert_when_installed(monkeypatch) -> None:
    assert face.litert_installed()
    assert face.resolve_runtime("auto") == "litert"
    assert face.resolve_runtime("cv2") == "cv2"
    monkeypatch.setattr(face, "litert_installed", lambda: False)
    assert face.resolve_runtime("auto") == "cv2"


def test_litert_asked_for_but_not_installed_is_one_error(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setattr(face, "litert_installed", lambda: False)
    with pytest.raises(ParamsError, match=r"head_pose\.runtime is litert but ai-edge-litert is"):
        face.FaceTracker(runtime="litert")
    with pytest.raises(ParamsError, match=r"pip install -c requirements.lock ai-edge-litert=="):
        hp.head_pose(tmp_path / "never_opened.mcap", hp.HeadPoseParams(runtime="litert"), Roles())
    with pytest.raises(ParamsError, match="must be one of auto, cv2, litert, got 'onnx'"):
        face.resolve_runtime("onnx")


def test_cli_prints_one_error_line(monkeypatch, tmp_path: Path, capsys) -> None:
    from stages import cli

    monkeypatch.setattr(face, "litert_installed", lambda: False)
    text = (Path(__file__).parents[2] / "params.yaml").read_text()
    assert text.count("  runtime: auto ") == 1
    params = tmp_path / "params.yaml"
    params.write_text(text.replace("  runtime: auto ", "  runtime: litert "))
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"")
    code = cli.main(["head-pose", str(rec), "-o", str(tmp_path / "o.parquet"),
                     "--params", str(params)])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert len(err) == 1 and err[0].startswith("error:") and "ai-edge-litert" in err[0], err
