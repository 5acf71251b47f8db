"""Draw the gloved hand with its ArUco marker into the hand camera (supersampled warp).

The marker (cv2.aruco DICT_4X4_50, `size_m` the side of its black square) sits on the back
of a dark glove inside a white quiet border. Marker frame as cv2.aruco and IPPE_SQUARE use it:
x to the marker's right, y up (toward the fingers), z out of the printed face; origin at the
marker centre, metres.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

from stages.sim.composite import over

SUPERSAMPLE = 2
QUIET_M = 0.010  # white border around the black square, each side
GLOVE_BGR = (48, 46, 44)
SLEEVE_BGR = (120, 84, 60)
_EXTENT = (-0.058, 0.058, -0.075, 0.135)  # patch bounds in the marker plane: x0, x1, y0, y1 (m)
_LEVELS = (1000.0, 2000.0, 4000.0, 8000.0)  # texture resolutions, pixels per metre


@cache
def glove_texture(marker_id: int, size_m: float, ppm: float) -> np.ndarray:
    """Return the glove patch as premultiplied BGRA uint8 at `ppm` pixels per metre."""
    x0, x1, y0, y1 = _EXTENT
    w, h = round((x1 - x0) * ppm), round((y1 - y0) * ppm)

    def px(x: float, y: float) -> tuple[int, int]:
        return round((x - x0) * ppm * 16), round((y1 - y) * ppm * 16)

    mask: np.ndarray = np.zeros((h, w), dtype=np.uint8)
    r = int(0.012 * ppm)
    palm = (px(-0.046, 0.052), px(0.046, -0.060))
    cv2.rectangle(mask, palm[0], palm[1], 255, -1, cv2.LINE_8, 4)
    fingers = ((-0.034, 0.112), (-0.012, 0.128), (0.011, 0.124), (0.033, 0.108))
    for fx, top in fingers:
        cv2.line(mask, px(fx, 0.04), px(fx, top), 255, max(int(0.019 * ppm), 1), cv2.LINE_8, 4)
    cv2.line(
        mask, px(-0.040, -0.030), px(-0.056, 0.020), 255, max(int(0.022 * ppm), 1), cv2.LINE_8, 4
    )
    mask = cv2.dilate(
        mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (max(r // 4, 1) * 2 + 1,) * 2)
    )
    bgr = np.zeros((h, w, 3), dtype=np.uint8)
    bgr[:] = GLOVE_BGR
    rng = np.random.default_rng(marker_id)  # fixed fabric texture
    fabric = (
        cv2.GaussianBlur(
            rng.standard_normal((h, w), dtype=np.float32), (0, 0), max(ppm / 2000, 0.5)
        )
        * 10
    )
    bgr = (bgr.astype(np.float32) + fabric[..., None]).clip(0, 255).astype(np.uint8)
    q = size_m / 2 + QUIET_M
    cv2.rectangle(bgr, px(-q, q), px(q, -q), (238, 238, 236), -1, cv2.LINE_8, 4)
    side = round(size_m * ppm)
    tag = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), marker_id, side, borderBits=1
    )
    ax, ay = px(-size_m / 2, size_m / 2)
    ax, ay = round(ax / 16), round(ay / 16)
    bgr[ay : ay + side, ax : ax + side] = np.where(tag[..., None] > 127, 238, 18).astype(np.uint8)
    mask[
        ay - int(QUIET_M * ppm) : ay + side + int(QUIET_M * ppm),
        ax - int(QUIET_M * ppm) : ax + side + int(QUIET_M * ppm),
    ] = 255
    bgra = np.dstack([bgr, mask])
    bgra[mask == 0] = 0
    return bgra


def _project(pts: np.ndarray, k: np.ndarray) -> np.ndarray:
    return np.stack(
        [k[0, 0] * pts[:, 0] / pts[:, 2] + k[0, 2], k[1, 1] * pts[:, 1] / pts[:, 2] + k[1, 2]], -1
    )


def marker_corners_px(r: np.ndarray, t: np.ndarray, k: np.ndarray, size_m: float) -> np.ndarray:
    """Return the 4 marker corners in pixels (4, 2), in cv2.aruco order (TL, TR, BR, BL)."""
    s = size_m / 2
    obj = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
    return _project(obj @ np.asarray(r).T + np.asarray(t), k)


def _draw_sleeve(
    frame: np.ndarray, wrist: np.ndarray, elbow: np.ndarray, k: np.ndarray
) -> tuple[int, int, int, int] | None:
    """Draw the forearm as a tapered quad between wrist and elbow (camera frame, metres)."""
    if wrist[2] < 0.05 or elbow[2] < 0.05:
        return None
    a, b = _project(np.stack([wrist, elbow]), k)
    d = b - a
    n = np.array([-d[1], d[0]]) / (np.hypot(*d) + 1e-9)
    wa, wb = 0.032 * k[0, 0] / wrist[2], 0.042 * k[0, 0] / elbow[2]
    quad = np.array([a + n * wa, b + n * wb, b - n * wb, a - n * wa])
    cv2.fillConvexPoly(frame, np.round(quad * 16).astype(np.int32), SLEEVE_BGR, cv2.LINE_AA, 4)
    lo, hi = quad.min(0), quad.max(0)
    return int(lo[0]), int(lo[1]), int(hi[0]) + 1, int(hi[1]) + 1


def draw_hand(
    frame: np.ndarray,
    r: np.ndarray,
    t: np.ndarray,
    k: np.ndarray,
    *,
    marker_id: int,
    size_m: float,
    elbow_cam_m: np.ndarray | None = None,
) -> tuple[int, int, int, int] | None:
    """Draw sleeve and glove with the marker at pose (r, t) into frame in place; return its box.

    The box (x0, y0, x1, y1) in pixels bounds what moved (for motion blur); None if nothing
    of the hand is in front of the camera.
    """
    h, w = frame.shape[:2]
    r = np.asarray(r, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    boxes = []
    if elbow_cam_m is not None:
        wrist = r @ np.array([0.0, -0.07, -0.02]) + t
        sb = _draw_sleeve(frame, wrist, np.asarray(elbow_cam_m, dtype=np.float64), k)
        if sb is not None:
            boxes.append(sb)
    x0e, x1e, y0e, y1e = _EXTENT
    corners = (
        np.array([[x0e, y1e, 0.0], [x1e, y1e, 0.0], [x1e, y0e, 0.0], [x0e, y0e, 0.0]]) @ r.T + t
    )
    if (
        corners[:, 2].min() > 0.05 and float(r[:, 2] @ t) < 0
    ):  # in front, printed face toward camera
        uv = _project(corners, k)
        bx0, by0 = np.floor(uv.min(0)).astype(int) - 2
        bx1, by1 = np.ceil(uv.max(0)).astype(int) + 3
        bx0, by0, bx1, by1 = max(bx0, 0), max(by0, 0), min(bx1, w), min(by1, h)
        if bx1 > bx0 and by1 > by0:
            ss = SUPERSAMPLE
            need = ss * k[0, 0] / float(corners[:, 2].min())
            ppm = next((lv for lv in _LEVELS if lv >= need), _LEVELS[-1])
            tex = glove_texture(marker_id, size_m, ppm)
            s_tex = np.array(
                [[1 / ppm, 0, x0e + 0.5 / ppm], [0, -1 / ppm, y1e - 0.5 / ppm], [0, 0, 1]]
            )
            a_roi = np.array(
                [[ss, 0, (ss - 1) / 2 - ss * bx0], [0, ss, (ss - 1) / 2 - ss * by0], [0, 0, 1]]
            )
            hom = a_roi @ k @ np.column_stack([r[:, 0], r[:, 1], t]) @ s_tex
            size = ((bx1 - bx0) * ss, (by1 - by0) * ss)
            big = cv2.warpPerspective(
                tex, hom, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
            )
            small = cv2.resize(big, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_AREA)
            over(frame[by0:by1, bx0:bx1], small)
            boxes.append((int(bx0), int(by0), int(bx1), int(by1)))
    if not boxes:
        return None
    b = np.array(boxes)
    return int(b[:, 0].min()), int(b[:, 1].min()), int(b[:, 2].max()), int(b[:, 3].max())
