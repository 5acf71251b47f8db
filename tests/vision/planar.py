"""Render a printed plane (one marker of any dictionary, a grid or ChArUco board) at a known pose.

Texture pixel (u, v) centres map to plane points through a 3x3 matrix S; the plane is warped into a
supersampled frame through K [r1 r2 t] S, composited on a background, defocused and noised.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import cv2
import numpy as np

from stages.core import geometry
from stages.io.records import CameraInfo, CompressedImage, TFMessage, Transform
from stages.io.writer import RecordingWriter
from stages.sim import render

PPM = 8000.0  # texture pixels per metre
QUIET = 0.012  # white border around a single marker or a board, metres


def marker_texture(dictionary: str, marker_id: int, side_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (grey texture, S) of one marker; plane frame as IPPE_SQUARE: centre, x right, y up."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    side, q = round(side_m * PPM), round(QUIET * PPM)
    tex = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(d, marker_id, side, borderBits=1),
                             q, q, q, q, cv2.BORDER_CONSTANT, value=255)  # fmt: skip
    o = (q - 0.5) / PPM + side_m / 2  # texture index -> metres from the marker centre
    s = np.array([[1 / PPM, 0, -o], [0, -1 / PPM, o], [0, 0, 1]])
    return tex, s


def board_texture(
    board: cv2.aruco.Board, extent_m: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Return (grey texture, S) of a board; plane frame: top-left corner, x right, y down."""
    w, h = round(extent_m[0] * PPM), round(extent_m[1] * PPM)
    q = round(QUIET * PPM)
    tex = board.generateImage((w + 2 * q, h + 2 * q), marginSize=q, borderBits=1)
    s = np.array([[1 / PPM, 0, (0.5 - q) / PPM], [0, 1 / PPM, (0.5 - q) / PPM], [0, 0, 1]])
    return tex, s


@cache
def _background(h: int, w: int) -> np.ndarray:
    return render.plain_background(h, w, seed=1)


def draw(
    tex: np.ndarray,
    s: np.ndarray,
    r: np.ndarray,
    t: np.ndarray,
    k: np.ndarray,
    *,
    rng: np.random.Generator,
    noise_sigma: float = 2.0,
    defocus_sigma: float = 0.6,
    hide: list[np.ndarray] | None = None,
    ss: int = 3,
    size: tuple[int, int] = (640, 480),
) -> np.ndarray:
    """Return a BGR frame of the texture at pose (r, t), camera frame; `hide`: plane quads, m."""
    w, h = size
    plane = k @ np.column_stack([r[:, 0], r[:, 1], t]) @ s  # texture index -> image px
    th, tw = tex.shape[:2]
    ends = np.array([[-0.5, -0.5, 1], [tw - 0.5, -0.5, 1], [tw - 0.5, th - 0.5, 1],
                     [-0.5, th - 0.5, 1]]) @ plane.T  # fmt: skip
    uv = ends[:, :2] / ends[:, 2:]
    x0, y0 = (max(int(np.floor(v)) - 2, 0) for v in uv.min(axis=0))
    x1, y1 = min(int(np.ceil(uv[:, 0].max())) + 3, w), min(int(np.ceil(uv[:, 1].max())) + 3, h)
    frame = _background(h, w).copy()
    if x1 > x0 and y1 > y0:  # warp only the box the print covers, supersampled ss x ss
        a = np.array([[ss, 0, (ss - 1) / 2 - ss * x0], [0, ss, (ss - 1) / 2 - ss * y0], [0, 0, 1]])
        big = ((x1 - x0) * ss, (y1 - y0) * ss)
        img = cv2.warpPerspective(tex, a @ plane, big, flags=cv2.INTER_LINEAR, borderValue=0)
        alpha = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), a @ plane, big,
                                    flags=cv2.INTER_LINEAR)  # fmt: skip
        box = (x1 - x0, y1 - y0)
        img = cv2.resize(img, box, interpolation=cv2.INTER_AREA).astype(np.float32)
        alpha = cv2.resize(alpha, box, interpolation=cv2.INTER_AREA)[..., None] / 255.0
        roi = frame[y0:y1, x0:x1].astype(np.float32)
        frame[y0:y1, x0:x1] = (roi * (1 - alpha) + img[..., None] * alpha).clip(0, 255)
    for quad in hide or []:  # a dark glove fold over part of the print
        pts = np.column_stack([quad, np.zeros(len(quad))]) @ r.T + t
        uv = pts[:, :2] / pts[:, 2:] * np.diag(k)[:2] + k[:2, 2]
        cv2.fillConvexPoly(frame, np.round(uv * 16).astype(np.int32), (48, 46, 44), cv2.LINE_AA, 4)
    return render.finish(frame, rng=rng, noise=None, noise_sigma=noise_sigma,
                         defocus_sigma=defocus_sigma)  # fmt: skip


FPS_NS = 33_333_333
T0 = 1_700_000_000_000_000_000
R_BASE_CAM = geometry.rz(90.0) @ geometry.rx(-120.0)  # a camera looking down at the table
T_BASE_CAM = np.array([0.4, -0.6, 0.8])


def write_recording(path: Path, frames: list[np.ndarray], k: np.ndarray) -> Path:
    """Write hand-camera JPEG frames with CameraInfo (K, no distortion) and /tf_static."""
    h, w = frames[0].shape[:2]
    p = (*k[0], 0.0, *k[1], 0.0, *k[2], 0.0)
    info = CameraInfo(T0, T0, "camera_b_optical", h, w, "plumb_bob", (0.0,) * 5, tuple(k.ravel()),
                      (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), p)  # fmt: skip
    q = tuple(float(v) for v in geometry.matrix_to_quat(R_BASE_CAM))
    cam = Transform(T0, "base_link", "camera_b_optical", tuple(T_BASE_CAM), q)  # type: ignore[arg-type]
    with RecordingWriter(path) as wr:
        wr.write("/camera_b/camera_info", info)
        wr.write("/tf_static", TFMessage(T0, T0, (cam,)))
        for i, img in enumerate(frames):
            t = T0 + i * FPS_NS
            data = render.encode_jpeg(img, 92)
            wr.write("/camera_b/image/compressed",
                     CompressedImage(t, t, "camera_b_optical", "jpeg", data))  # fmt: skip
    return path


def to_base(cam_points: np.ndarray) -> np.ndarray:
    """Return camera-frame points (N, 3) in base_link, metres."""
    return np.asarray(cam_points) @ R_BASE_CAM.T + T_BASE_CAM
