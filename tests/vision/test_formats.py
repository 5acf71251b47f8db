"""Every camera format labs record, on frames of known marker pose: decoded, detected, within mm.

Each frame is the glove marker rendered at a known pose (stages.sim.render), converted to one
encoding (raw sensor_msgs/Image or CompressedImage with image_transport's format strings),
decoded by stages.camera.frames as the stages do, and the marker found by stages.vision.marker.
Lens models: the pinhole rendering is warped with a known plumb_bob, rational_polynomial or
equidistant (cv2.fisheye) distortion, and the pose recovered through the CameraInfo path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from stages.camera import frames, stream
from stages.core import assets, geometry
from stages.io.records import CameraInfo, CompressedImage, Image, TFMessage, Transform
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.pipeline import hand_track as ht
from stages.sim import render
from stages.vision import face, lens, marker

MARKER_ID, SIZE_M = 7, 0.05
BAR_MM = 1.0  # mm, marker position error allowed for every format (measured: 0.02 to 0.5 mm)
R_MARKER = geometry.rx(180.0 + 20.0) @ geometry.ry(10.0)  # printed face toward the camera, tilted
T_MARKER = np.array([0.06, -0.04, 0.45])  # metres, camera optical frame
DET = marker.make_detector("DICT_4X4_50")


def _scene(width: int, height: int, t: np.ndarray = T_MARKER) -> tuple[np.ndarray, np.ndarray]:
    """Return (BGR frame, K) of the marker at (R_MARKER, t) seen by a 70 degree camera."""
    k = render.camera_matrix(width, height, render.HAND_HFOV_DEG)
    bg = render.plain_background(height, width, seed=1)
    img = render.marker_image(R_MARKER, t, k=k, rng=np.random.default_rng(5), noise_sigma=1.0,
                              background=bg)  # fmt: skip
    return img, k


def _raw(enc: str, arr: np.ndarray, *, pad: int = 0, big_endian: bool = False) -> Image:
    """Return a sensor_msgs/Image of `arr` rows (H, W[, C]) with `pad` bytes after each row."""
    h, w = arr.shape[:2]
    rows = arr.reshape(h, -1).view(np.uint8).reshape(h, -1)
    data = np.hstack([rows, np.full((h, pad), 7, np.uint8)]).tobytes()
    return Image(1, 1, "cam", h, w, enc, int(big_endian), rows.shape[1] + pad, data)


def _bayer(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """Return the one-channel mosaic of `pattern` (ROS order: the 2x2 cell's TL, TR, BL, BR)."""
    out = np.empty(bgr.shape[:2], np.uint8)
    ch = {"b": 0, "g": 1, "r": 2}
    for (dy, dx), c in zip([(0, 0), (0, 1), (1, 0), (1, 1)], pattern, strict=True):
        out[dy::2, dx::2] = bgr[dy::2, dx::2, ch[c]]
    return out


def _mono16(bgr: np.ndarray, big_endian: bool) -> Image:
    g12 = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 16  # a 12-bit sensor
    return _raw("mono16", g12.astype(">u2" if big_endian else "<u2"), pad=4, big_endian=big_endian)


def _png(arr: np.ndarray) -> bytes:
    return cv2.imencode(".png", arr)[1].tobytes()


def _jpg(arr: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", arr, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes()


def _ci(fmt: str, data: bytes) -> CompressedImage:
    return CompressedImage(1, 1, "cam", fmt, data)


def _gray(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


# encoding label -> BGR frame to the record a lab's camera driver would publish
ENCODERS: dict[str, Callable[[np.ndarray], Image | CompressedImage]] = {
    "mono8": lambda b: _raw("mono8", _gray(b), pad=3),
    "mono16": lambda b: _mono16(b, big_endian=False),
    "mono16 big-endian": lambda b: _mono16(b, big_endian=True),
    "rgb8": lambda b: _raw("rgb8", b[..., ::-1].copy(), pad=1),
    "bgr8": lambda b: _raw("bgr8", b),
    "rgba8": lambda b: _raw("rgba8", cv2.cvtColor(b, cv2.COLOR_BGR2RGBA)),
    "bgra8": lambda b: _raw("bgra8", cv2.cvtColor(b, cv2.COLOR_BGR2BGRA), pad=8),
    "bayer_rggb8": lambda b: _raw("bayer_rggb8", _bayer(b, "rggb")),
    "bayer_bggr8": lambda b: _raw("bayer_bggr8", _bayer(b, "bggr")),
    "bayer_gbrg8": lambda b: _raw("bayer_gbrg8", _bayer(b, "gbrg")),
    "bayer_grbg8": lambda b: _raw("bayer_grbg8", _bayer(b, "grbg"), pad=2),
    "yuv422 (uyvy)": lambda b: _raw("yuv422", cv2.cvtColor(b, cv2.COLOR_BGR2YUV_UYVY)),
    "yuv422_yuy2 (yuyv)": lambda b: _raw("yuv422_yuy2", cv2.cvtColor(b, cv2.COLOR_BGR2YUV_YUY2)),
    "jpeg": lambda b: _ci("jpeg", _jpg(b)),
    "png": lambda b: _ci("png", _png(b)),
    "bgr8; jpeg compressed bgr8": lambda b: _ci("bgr8; jpeg compressed bgr8", _jpg(b)),
    "rgb8; jpeg compressed bgr8": lambda b: _ci("rgb8; jpeg compressed bgr8", _jpg(b)),
    "rgb8; png compressed rgb8": lambda b: _ci("rgb8; png compressed rgb8", _png(b[..., ::-1])),
    "mono8; jpeg compressed mono8": lambda b: _ci("mono8; jpeg compressed mono8", _jpg(_gray(b))),
    "mono16; png compressed mono16": lambda b: _ci(
        "mono16; png compressed mono16", _png(_gray(b).astype(np.uint16) * 16)
    ),
}
LOSSLESS = {"rgb8", "bgr8", "rgba8", "bgra8", "png", "rgb8; png compressed rgb8"}


def _error_mm(img: np.ndarray, k: np.ndarray, dist: lens.Distortion | None = None,
              truth: np.ndarray = T_MARKER) -> float:  # fmt: skip
    m = marker.find_marker(DET, img, MARKER_ID, SIZE_M, k, dist)
    assert m is not None, "marker not found"
    return float(np.linalg.norm(m.tvec - truth) * 1000.0)


@pytest.fixture(scope="module")
def scene() -> tuple[np.ndarray, np.ndarray]:
    return _scene(640, 480)


@pytest.mark.parametrize("label", sorted(ENCODERS))
def test_every_format_gives_the_marker_position_within_mm(
    label: str, scene: tuple[np.ndarray, np.ndarray]
) -> None:
    bgr, k = scene
    rec = ENCODERS[label](bgr)
    gray, reason = frames.decode(rec, gray=True)  # as hand_track decodes
    assert reason is None and gray is not None and gray.shape == bgr.shape[:2]
    colour, reason = frames.decode(rec)  # as head_pose decodes
    assert reason is None and colour is not None and colour.shape == bgr.shape
    err = _error_mm(gray, k)
    print(f"\n{label}: marker position error {err:.2f} mm")
    assert err < BAR_MM
    assert _error_mm(colour, k) < BAR_MM
    if label in LOSSLESS:
        np.testing.assert_array_equal(colour, bgr)


def _rainbow(h: int = 48, w: int = 64) -> np.ndarray:
    """Return a smooth image whose three channels differ everywhere (B ramps in x, R in y)."""
    yy, xx = np.mgrid[0:h, 0:w]
    return np.dstack([40 + 3 * xx, np.full((h, w), 128), 40 + 4 * yy]).astype(np.uint8)


@pytest.mark.parametrize("label", sorted(k for k in ENCODERS if "mono" not in k))
def test_colour_order_survives_every_colour_format(label: str) -> None:
    """A swapped R and B (or a wrong Bayer phase) moves the mean by 50+ levels; 6 are allowed."""
    bgr = _rainbow()
    got, reason = frames.decode(ENCODERS[label](bgr))
    assert reason is None and got is not None
    inner = (slice(2, -2), slice(2, -2))  # demosaicing is least exact at the border
    diff = np.abs(got[inner].astype(int) - bgr[inner].astype(int)).mean(axis=(0, 1))
    assert diff.max() < 6.0, diff


@pytest.mark.parametrize(("width", "height"), [(1280, 960), (1920, 1080), (800, 600), (642, 481)])
@pytest.mark.parametrize("label", ["bgr8", "mono8", "jpeg", "bayer_rggb8", "yuv422 (uyvy)"])
def test_other_resolutions(label: str, width: int, height: int) -> None:
    if "yuv" in label and width % 2:
        pytest.skip("a UYVY pair spans two pixels: odd widths do not exist")
    bgr, k = _scene(width, height)
    img, reason = frames.decode(ENCODERS[label](bgr), gray=True)
    assert reason is None and img is not None and img.shape == (height, width)
    assert _error_mm(img, k) < BAR_MM


# --- lens distortion ---------------------------------------------------------------------------

_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def distort(pinhole: np.ndarray, k_pin: np.ndarray, k: np.ndarray, d: np.ndarray,
            fisheye: bool) -> np.ndarray:  # fmt: skip
    """Return the image a lens (K, D) sees of a scene rendered through the pinhole K_pin."""
    h, w = pinhole.shape[:2]
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 1, 2)
    grid = grid.astype(np.float64)
    if fisheye:
        und = cv2.fisheye.undistortPoints(grid, k, d, R=np.eye(3), P=k_pin, criteria=_CRIT)
    else:
        und = cv2.undistortPoints(grid, k, d, R=np.eye(3), P=k_pin, criteria=_CRIT)
    m = und.reshape(h, w, 2).astype(np.float32)
    return cv2.remap(pinhole, m[..., 0], m[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)  # fmt: skip


LENSES = {  # model: (coefficients, focal length px of the 640 x 480 camera)
    "plumb_bob": ((-0.28, 0.09, 0.0012, -0.0008, -0.012), 460.0),
    "rational_polynomial": ((-0.2, 0.05, 0.001, -0.001, 0.0, 0.1, 0.01, 0.0), 460.0),
    "equidistant": ((0.08, -0.02, 0.004, -0.001), 320.0),
}
T_OFF_AXIS = np.array([0.15, 0.09, 0.42])  # metres: 22 degrees off the axis, where lenses bend


def _lens_info(model: str, k: np.ndarray) -> CameraInfo:
    d = LENSES[model][0]
    return CameraInfo(1, 1, "camera_b_optical", 480, 640, model, d, tuple(k.ravel()),
                      (1, 0, 0, 0, 1, 0, 0, 0, 1), (*k[0], 0, *k[1], 0, *k[2], 0))  # fmt: skip


@pytest.fixture(scope="module")
def lens_frames() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Return model -> (distorted BGR frame, K) with the marker at T_OFF_AXIS."""
    out = {}
    for model, (d, f) in LENSES.items():
        k = np.array([[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]])
        bg = render.plain_background(480, 640, seed=1)
        pin = render.marker_image(R_MARKER, T_OFF_AXIS, k=k, rng=np.random.default_rng(6),
                                  noise_sigma=0.0, background=bg)  # fmt: skip
        img = distort(pin, k, k, np.array(d), fisheye=model == "equidistant")
        out[model] = (render.finish(img, rng=np.random.default_rng(7), noise=None,
                                    noise_sigma=1.0, defocus_sigma=0.0), k)  # fmt: skip
    return out


@pytest.mark.parametrize("model", sorted(LENSES))
@pytest.mark.parametrize("encoding", ["bgr8", "yuv422 (uyvy)", "bgr8; jpeg compressed bgr8"])
def test_distortion_models_through_camera_info(
    model: str, encoding: str, lens_frames: dict[str, tuple[np.ndarray, np.ndarray]]
) -> None:
    img, k = lens_frames[model]
    got = stream.intrinsics_from_info(_lens_info(model, k))
    assert got is not None
    k_info, dist = got
    assert isinstance(dist, lens.Fisheye) == (model == "equidistant")
    gray, reason = frames.decode(ENCODERS[encoding](img), gray=True)
    assert reason is None and gray is not None
    err = _error_mm(gray, k_info, dist, truth=T_OFF_AXIS)
    ignored = _error_mm(gray, k_info, None, truth=T_OFF_AXIS)
    print(f"\n{model} / {encoding}: {err:.2f} mm (distortion ignored: {ignored:.1f} mm)")
    assert err < BAR_MM
    assert ignored > 10 * BAR_MM  # the frames really are distorted: the model is what fixes it


def test_fisheye_coefficients_read_as_plumb_bob_miss() -> None:
    """The model name matters: k1..k4 of an equidistant lens read as pinhole ones go wrong."""
    frames_ = {}
    d, f = LENSES["equidistant"]
    k = np.array([[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]])
    bg = render.plain_background(480, 640, seed=1)
    pin = render.marker_image(R_MARKER, T_OFF_AXIS, k=k, rng=np.random.default_rng(6),
                              noise_sigma=0.0, background=bg)  # fmt: skip
    frames_["img"] = distort(pin, k, k, np.array(d), fisheye=True)
    as_fisheye = _error_mm(frames_["img"], k, lens.Fisheye(np.array(d)), truth=T_OFF_AXIS)
    as_pinhole = _error_mm(frames_["img"], k, np.array([*d[:2], 0.0, 0.0]), truth=T_OFF_AXIS)
    assert as_fisheye < BAR_MM < 10 * BAR_MM < as_pinhole


def test_fisheye_head_pose_from_landmarks() -> None:
    """SQPnP + LM on canonical-face landmarks projected through a fisheye lens: exact pose."""
    obj = assets.canonical_face().vertices.astype(np.float64)  # (468, 3) cm
    d = np.array(LENSES["equidistant"][0])
    k = np.array([[320.0, 0.0, 319.5], [0.0, 320.0, 239.5], [0.0, 0.0, 1.0]])
    r = geometry.head_rotation(5.0, -8.0, 25.0) @ geometry.FRONTAL
    rvec, _ = cv2.Rodrigues(r)
    tvec = np.array([18.0, -6.0, 55.0])  # cm, 20 degrees off the axis
    lm, _ = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, k, d)
    lm = lm.reshape(-1, 2)
    pose = face.solve_head_pose(lm, k, lens.Fisheye(d))
    assert pose is not None
    np.testing.assert_allclose((pose.roll, pose.pitch, pose.yaw), (5.0, -8.0, 25.0), atol=0.05)
    np.testing.assert_allclose(pose.t_cm, tvec, atol=0.01)
    plain = face.solve_head_pose(lm, k)
    assert plain is not None and np.abs(np.subtract(plain.t_cm, tvec)).max() > 0.5


def test_hand_track_stage_with_a_fisheye_camera_and_raw_yuv_frames(
    lens_frames: dict[str, tuple[np.ndarray, np.ndarray]], tmp_path: Path
) -> None:
    """End to end: the Fisheye model goes through the stage's worker processes."""
    img, k = lens_frames["equidistant"]
    rec = tmp_path / "fisheye.mcap"
    t0 = 1_700_000_000_000_000_000
    with RecordingWriter(rec) as w:
        w.write("/tf_static", TFMessage(t0, t0, (
            Transform(t0, "base_link", "camera_b_optical", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        )))  # fmt: skip
        w.write("/camera_b/camera_info", _lens_info("equidistant", k))
        for i in range(3):
            frame = ENCODERS["yuv422_yuy2 (yuyv)"](img)._replace(stamp=t0 + i, log_time=t0 + i)
            w.write("/camera_b/image_raw", frame)
    p = ht.HandTrackParams(workers=2, chunk_frames=1)
    df, m = ht.hand_track(rec, p, Roles(hand_image="/camera_b/image_raw"))
    assert m["rows_kept"] == 3 and m["detected"] == 3 and m["dropped"] == {}
    xyz = df.select("x", "y", "z").to_numpy()
    err_mm = np.linalg.norm(xyz - T_OFF_AXIS, axis=1) * 1000.0
    assert err_mm.max() < BAR_MM, err_mm
