"""The face models on LiteRT and OpenVINO against cv2.dnn: same landmarks and detections, runtime
choice."""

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
def trackers() -> dict[str, face.FaceTracker]:
    """Return a tracker on each runtime: cv2.dnn, LiteRT, OpenVINO."""
    return {rt: face.FaceTracker(runtime=rt) for rt in ("cv2", "litert", "openvino")}


def _frames() -> list[np.ndarray]:
    """Return the astronaut photo and simulated camera-a frames (turned, blurred, noisy)."""
    rng = np.random.default_rng(5)
    k = render.camera_matrix()
    sim = [
        render.face_image(r, p, y, distance_m=d, k=k, rng=rng, blur_px=b, noise_sigma=2.0)
        for r, p, y, d, b in [(0, 0, 0, 0.6, 0), (10, -15, 25, 0.8, 2), (-12, 18, -30, 0.5, 3)]
    ]
    return [cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR), *sim]


@pytest.mark.parametrize("runtime", ["litert", "openvino"])
def test_landmarks_agree_within_half_a_pixel(trackers, runtime: str) -> None:
    cv, other = trackers["cv2"], trackers[runtime]
    assert (cv.runtime, other.runtime) == ("cv2", runtime)
    worst = 0.0
    for img in _frames():
        cv.reset()
        lm, _, _ = cv.step(img)
        assert lm is not None and cv.roi is not None
        a, score_a = cv.landmarks_in(img, cv.roi)  # the same crop on both runtimes
        b, score_b = other.landmarks_in(img, cv.roi)
        assert score_a > 0.9 and abs(score_a - score_b) < 1e-3
        worst = max(worst, float(np.abs(a[:, :2] - b[:, :2]).max()))
    assert worst < 0.5, f"landmarks differ by up to {worst:.4f} px"


@pytest.mark.parametrize("runtime", ["litert", "openvino"])
def test_tracking_from_detection_agrees(trackers, runtime: str) -> None:
    """A whole step (detector, crop refinement, landmarks) ends on the same mesh on both."""
    cv, other = trackers["cv2"], trackers[runtime]
    img = _frames()[0]
    da, db = cv.detect(img), other.detect(img)
    assert len(da) == len(db) == 1
    np.testing.assert_allclose(db[0].box, da[0].box, atol=0.5)
    cv.reset()
    other.reset()
    (a, _, red_a), (b, _, red_b) = cv.step(img), other.step(img)
    assert red_a and red_b and a is not None and b is not None
    assert np.abs(a[:, :2] - b[:, :2]).max() < 0.5


def test_openvino_gives_the_same_bytes_run_to_run(trackers) -> None:
    """A fresh OpenVINO model gives bit-identical landmarks (one thread, float32)."""
    img = _frames()[1]
    roi = face.Roi(320.0, 240.0, 300.0, 0.1)
    a, sa = trackers["openvino"].landmarks_in(img, roi)
    b, sb = face.FaceTracker(runtime="openvino").landmarks_in(img, roi)
    assert np.array_equal(a, b) and sa == sb


def test_auto_picks_the_fastest_installed_that_can_be_pinned(monkeypatch) -> None:
    assert face.litert_installed() and face.openvino_installed()
    assert face.resolve_runtime("auto") == "openvino"
    assert face.resolve_runtime("cv2") == "cv2"
    assert face.resolve_runtime("litert") == "litert"  # asked for by name: its bytes follow the CPU
    monkeypatch.setattr(face, "openvino_installed", lambda: False)
    assert face.resolve_runtime("auto") == "cv2"  # LiteRT has no ISA switch (stages.cpu)
    monkeypatch.setenv("REACHCAST_PORTABLE", "0")
    assert face.resolve_runtime("auto") == "litert"  # pins off: the fastest installed
    monkeypatch.setattr(face, "litert_installed", lambda: False)
    assert face.resolve_runtime("auto") == "cv2"


def test_openvino_runs_at_the_pinned_level(tmp_path: Path) -> None:
    """oneDNN inside OpenVINO takes the cap: every kernel it picks is an AVX2 (or lower) one."""
    import openvino as ov

    from stages.core import assets

    model = tmp_path / "landmarks.tflite"
    model.write_bytes(assets.task_member("face_landmarks_detector.tflite"))
    core = ov.Core()
    compiled = core.compile_model(core.read_model(str(model)), "CPU", {"INFERENCE_NUM_THREADS": 1})
    kinds = {op.get_rt_info()["primitiveType"].astype(str)
             for op in compiled.get_runtime_model().get_ops()}
    assert any("avx2" in k for k in kinds), kinds  # the JIT kernels are there, at AVX2
    assert not any("avx512" in k for k in kinds), kinds


@pytest.mark.parametrize(
    ("runtime", "package", "flag"),
    [
        ("litert", "ai-edge-litert", "litert_installed"),
        ("openvino", "openvino", "openvino_installed"),
    ],
)
def test_runtime_asked_for_but_not_installed_is_one_error(
    monkeypatch, tmp_path: Path, runtime: str, package: str, flag: str
) -> None:
    monkeypatch.setattr(face, flag, lambda: False)
    with pytest.raises(ParamsError, match=rf"head_pose\.runtime is {runtime} but {package} is"):
        face.FaceTracker(runtime=runtime)
    with pytest.raises(ParamsError, match=rf"pip install -c requirements.lock {package}=="):
        hp.head_pose(tmp_path / "never_opened.mcap", hp.HeadPoseParams(runtime=runtime), Roles())
    with pytest.raises(ParamsError, match="must be one of auto, cv2, litert, openvino, got 'onnx'"):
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
