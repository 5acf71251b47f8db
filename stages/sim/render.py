"""Camera model and image degradation, and the two renderers usable without a session.

`face_image` and `marker_image` make single test frames (for the perception stages' tests);
the session simulator calls the same drawing code with per-session backgrounds and noise.
Frames are uint8 BGR (H, W, 3); intrinsics K are 3x3 in pixels; poses are in the camera
optical frame (x right, y down, z forward), metres.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stages.core.geometry import head_rotation
from stages.sim import face as face_mod
from stages.sim import marker as marker_mod

WIDTH, HEIGHT = 640, 480
FACE_HFOV_DEG = 48.0  # camera-a: a face 150-250 px wide at 0.6-0.8 m
HAND_HFOV_DEG = 70.0  # camera-b: the whole reaching workspace


def camera_matrix(width: int = WIDTH, height: int = HEIGHT, hfov_deg: float = 60.0) -> np.ndarray:
    """Return the 3x3 pinhole intrinsics (pixels) for a horizontal field of view in degrees."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Return R_world_cam (3, 3): optical axes (x right, y down, z forward) as world columns."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]) if up is None else up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def line_kernel(dx_px: float, dy_px: float) -> np.ndarray | None:
    """Return a normalised motion-blur kernel along (dx, dy) pixels, or None below 0.5 px."""
    length = math.hypot(dx_px, dy_px)
    if length < 0.5:
        return None
    n = math.ceil(length) | 1
    size = n + 2
    k: np.ndarray = np.zeros((size * 4, size * 4), dtype=np.float32)
    c = (size * 4 - 1) / 2.0
    ux, uy = dx_px / length * 2.0, dy_px / length * 2.0
    p0 = (round((c - ux * length) * 16), round((c - uy * length) * 16))
    p1 = (round((c + ux * length) * 16), round((c + uy * length) * 16))
    cv2.line(k, p0, p1, 1.0, 2, cv2.LINE_AA, 4)
    k = cv2.resize(k, (size, size), interpolation=cv2.INTER_AREA)
    return k / k.sum()


def blur_region(
    frame: np.ndarray, box: tuple[int, int, int, int], kernel: np.ndarray | None
) -> None:
    """Convolve frame[y0:y1, x0:x1] with `kernel` in place (box = x0, y0, x1, y1, clipped)."""
    if kernel is None:
        return
    h, w = frame.shape[:2]
    pad = kernel.shape[0]
    x0, y0 = max(box[0] - pad, 0), max(box[1] - pad, 0)
    x1, y1 = min(box[2] + pad, w), min(box[3] + pad, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return
    frame[y0:y1, x0:x1] = cv2.filter2D(
        frame[y0:y1, x0:x1], -1, kernel, borderType=cv2.BORDER_REPLICATE
    )


class NoiseBank:
    """Pre-drawn Gaussian sensor noise; each frame takes a random crop (fast, seeded).

    The noise is kept as uint8 with 128 added, so that one saturating cv2.addWeighted pass
    gives frame * gain + offset + noise (the room light and the sensor noise) for a whole frame.
    """

    def __init__(
        self, rng: np.random.Generator, sigma: float, shape: tuple[int, int] = (HEIGHT, WIDTH)
    ) -> None:
        self.shape = shape
        self.margin = 48
        h, w = shape[0] + self.margin, shape[1] + self.margin
        luma = rng.standard_normal((h, w, 1), dtype=np.float32) * sigma
        chroma = rng.standard_normal((h, w, 3), dtype=np.float32) * (0.35 * sigma)
        self.noise = (np.round(luma + chroma).clip(-128, 127) + 128).astype(np.uint8)

    def apply(
        self, frame: np.ndarray, rng: np.random.Generator, gain: float = 1.0, offset: float = 0.0
    ) -> np.ndarray:
        """Return frame * gain + offset + a random crop of the noise, saturated to uint8."""
        dy, dx = (int(v) for v in rng.integers(0, self.margin, size=2))
        h, w = self.shape
        crop = self.noise[dy : dy + h, dx : dx + w]
        return cv2.addWeighted(frame, float(gain), crop, 1.0, float(offset) - 128.0)


def finish(
    frame: np.ndarray,
    *,
    rng: np.random.Generator,
    noise: NoiseBank | None,
    noise_sigma: float,
    defocus_sigma: float = 0.6,
    box: tuple[int, int, int, int] | None = None,
    gain: float = 1.0,
    offset: float = 0.0,
) -> np.ndarray:
    """Apply lens defocus (Gaussian sigma, px), the light and sensor noise; return the frame.

    With `box` (x0, y0, x1, y1) only that region is defocused (the rest, a pre-blurred
    background, already is). The light scales the frame by `gain` and adds `offset` grey levels
    (the lab preset's room light; 1 and 0: as rendered). What the light saturates is clipped
    first, so the defocus spreads saturated white (as if lit, then blurred) and the noise shows on
    it, then light and noise go on in one pass.
    """
    if gain != 1.0 or offset != 0.0:
        top = math.ceil((255.0 - offset) / gain)  # grey levels from here on saturate when lit
        if top < 255:
            cv2.min(frame, (float(max(top, 0)),) * 4, dst=frame)  # a scalar per channel
    if defocus_sigma > 0:
        if box is None:
            frame = cv2.GaussianBlur(frame, (0, 0), defocus_sigma)
        else:
            h, w = frame.shape[:2]
            x0, y0 = max(box[0] - 4, 0), max(box[1] - 4, 0)
            x1, y1 = min(box[2] + 4, w), min(box[3] + 4, h)
            if x1 > x0 and y1 > y0:
                frame[y0:y1, x0:x1] = cv2.GaussianBlur(frame[y0:y1, x0:x1], (0, 0), defocus_sigma)
    if noise is None and noise_sigma > 0:
        noise = NoiseBank(rng, noise_sigma, frame.shape[:2])
    if noise is not None:
        return noise.apply(frame, rng, gain, offset)
    if gain == 1.0 and offset == 0.0:
        return frame
    return cv2.addWeighted(frame, float(gain), frame, 0.0, float(offset))


def encode_jpeg(frame: np.ndarray, quality: int) -> bytes:
    """Return JPEG bytes of a BGR frame."""
    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed")
    return buf.tobytes()


def plain_background(height: int = HEIGHT, width: int = WIDTH, seed: int = 0) -> np.ndarray:
    """Return a soft, slightly textured grey-beige background (BGR)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    base = 150 + 30 * (xx / width) - 20 * (yy / height)
    tex = cv2.GaussianBlur(rng.standard_normal((height, width), dtype=np.float32), (0, 0), 9) * 40
    img = np.stack([base + tex - 8, base + tex, base + tex + 6], axis=-1)
    return img.clip(0, 255).astype(np.uint8)


def wall_background(rng: np.random.Generator) -> np.ndarray:
    """Return a room wall behind the participant: soft gradient, a door frame, a poster."""
    img = plain_background(seed=int(rng.integers(1 << 31)))
    x = int(rng.integers(20, 120))
    cv2.rectangle(img, (x, 40), (x + 150, HEIGHT + 10), (120, 128, 136), -1, cv2.LINE_AA)
    cv2.rectangle(img, (x + 10, 50), (x + 140, HEIGHT + 10), (150, 160, 168), -1, cv2.LINE_AA)
    px = int(rng.integers(440, 520))
    cv2.rectangle(img, (px, 70), (px + 90, 190), (70, 110, 150), -1, cv2.LINE_AA)
    cv2.rectangle(img, (px + 8, 78), (px + 82, 150), (160, 190, 210), -1, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.3)


def table_background(rng: np.random.Generator) -> np.ndarray:
    """Return a table top seen from above: light wood tone, grain, a sheet of paper, a cable."""
    h, w = HEIGHT, WIDTH
    grain = cv2.GaussianBlur(
        rng.standard_normal((h, w), dtype=np.float32), (0, 0), sigmaX=40, sigmaY=2
    )
    base = np.array([120, 150, 175], dtype=np.float32)  # BGR light wood
    img = (base + grain[..., None] * np.array([12, 15, 18], dtype=np.float32)).clip(0, 255)
    img = img.astype(np.uint8)
    x, y = int(rng.integers(30, 200)), int(rng.integers(280, 380))
    cv2.fillConvexPoly(
        img,
        np.array([[x, y], [x + 150, y - 20], [x + 175, y + 90], [x + 25, y + 110]]),
        (228, 230, 232),
        cv2.LINE_AA,
    )
    pts = np.array([[w - 10, 20], [w - 120, 140], [w - 90, 300], [w - 200, h - 5]], dtype=np.int32)
    cv2.polylines(img, [pts], False, (40, 40, 40), 5, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


def face_image(
    roll: float,
    pitch: float,
    yaw: float,
    *,
    distance_m: float = 0.7,
    k: np.ndarray | None = None,
    rng: np.random.Generator,
    offset_m: tuple[float, float] = (0.0, 0.0),
    blur_px: float = 0.0,
    noise_sigma: float = 2.0,
    background: np.ndarray | None = None,
) -> np.ndarray:
    """Render the textured face at head pose (roll, pitch, yaw) degrees (geometry convention).

    The canonical face origin sits at (offset_m[0], offset_m[1], distance_m) in the camera frame;
    blur_px is a horizontal motion blur length in pixels; returns uint8 BGR (480, 640, 3).
    """
    k = camera_matrix(hfov_deg=FACE_HFOV_DEG) if k is None else k
    frame = (plain_background() if background is None else background).copy()
    t = np.array([offset_m[0], offset_m[1], distance_m])
    face_mod.draw_face(
        frame, head_rotation(roll, pitch, yaw), t, k, torso_m=t + np.array([0.0, 0.2, 0.06])
    )
    if blur_px > 0:
        blur_region(frame, (0, 0, frame.shape[1], frame.shape[0]), line_kernel(blur_px, 0.0))
    return finish(frame, rng=rng, noise=None, noise_sigma=noise_sigma)


def marker_image(
    r_cam_marker: np.ndarray,
    t_cam_marker: np.ndarray,
    *,
    k: np.ndarray | None = None,
    marker_id: int = 7,
    size_m: float = 0.05,
    rng: np.random.Generator,
    blur_px: tuple[float, float] = (0.0, 0.0),
    noise_sigma: float = 2.0,
    background: np.ndarray | None = None,
) -> np.ndarray:
    """Render the glove's ArUco marker (DICT_4X4_50) at pose (R, t) in the camera frame.

    Marker frame as cv2.aruco/IPPE_SQUARE: x to the marker's right, y up, z out of the printed
    face; t is the marker centre in metres; blur_px is the motion-blur vector (dx, dy) in pixels.
    Returns uint8 BGR (480, 640, 3).
    """
    k = camera_matrix(hfov_deg=HAND_HFOV_DEG) if k is None else k
    frame = (plain_background(seed=1) if background is None else background).copy()
    box = marker_mod.draw_hand(
        frame, r_cam_marker, t_cam_marker, k, marker_id=marker_id, size_m=size_m
    )
    if box is not None:
        blur_region(frame, box, line_kernel(*blur_px))
    return finish(frame, rng=rng, noise=None, noise_sigma=noise_sigma)
