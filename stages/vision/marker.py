"""ArUco marker detection with sub-pixel corners and square-marker PnP, on images only."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stages.vision import lens


@dataclass(frozen=True)
class MarkerPose:
    """One marker: id, corners (4, 2) px (TL, TR, BR, BL), its pose in the camera frame."""

    marker_id: int
    corners: np.ndarray  # (4, 2) float64, pixels
    rvec: np.ndarray  # (3,) Rodrigues vector, marker -> camera optical frame
    tvec: np.ndarray  # (3,) metres, marker centre in the camera optical frame
    reproj_err_px: float  # RMS corner reprojection error, pixels


# every predefined cv2.aruco dictionary, one name each (cv2 also exposes upper-case aliases,
# DICT_APRILTAG_36H11 for DICT_APRILTAG_36h11 and so on, with the same value)
DICTIONARIES = (
    *(f"DICT_{n}X{n}_{k}" for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)),
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11", "DICT_ARUCO_MIP_36h12",
)  # fmt: skip


def dictionary_id(dictionary: str) -> int:
    """Return the cv2.aruco constant of a predefined dictionary name (ValueError if unknown)."""
    value = getattr(cv2.aruco, dictionary, None) if dictionary.startswith("DICT_") else None
    if not isinstance(value, int):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
    return value


def dictionary_size(dictionary: str) -> int:
    """Return how many marker ids a predefined dictionary holds (ids 0..size-1)."""
    return int(cv2.aruco.getPredefinedDictionary(dictionary_id(dictionary)).bytesList.shape[0])


def make_detector(
    dictionary: str = "DICT_4X4_50",
    *,
    subpix: bool = True,
    params: cv2.aruco.DetectorParameters | None = None,
) -> cv2.aruco.ArucoDetector:
    """Return an ArucoDetector for a predefined dictionary name, sub-pixel corner refinement on."""
    dict_id = dictionary_id(dictionary)
    p = params if params is not None else cv2.aruco.DetectorParameters()
    if subpix:
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dict_id), p)


def detect(detector: cv2.aruco.ArucoDetector, image: np.ndarray) -> dict[int, np.ndarray]:
    """Return {marker id: corners (4, 2) px} for every marker found (first instance of an id)."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(gray)
    out: dict[int, np.ndarray] = {}
    if ids is None:
        return out
    for c, i in zip(corners, ids.ravel(), strict=True):
        out.setdefault(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
    return out


_EDGE_T = np.linspace(0.15, 0.85, 24)  # where along each side edge points are taken
_EDGE_U = np.linspace(-1.0, 1.0, 25)  # samples across the edge, in units of the half-window
_PREV = np.array([3, 0, 1, 2])  # corner j is where side j-1 meets side j
_NEXT = np.array([1, 2, 3, 0])


def refine_by_edges(
    gray: np.ndarray,
    corners: np.ndarray,
    *,
    passes: int = 1,
    max_half_px: float = 4.0,
    half_bits: float = 0.8,
    recentre: int = 2,
) -> np.ndarray:
    """Return corners (4, 2) px as intersections of lines fitted to the marker's four outer edges.

    cornerSubPix on a blurred L-shaped corner is pulled into the square (about 0.3 px with
    0.6 px defocus), which biases depth by ~1 % at 1 m. An edge's gradient centroid is unbiased
    under any symmetric blur (defocus, motion), so sub-pixel edge points sampled across the middle
    70 % of each side, fitted with lines, give corners without that bias. Each edge point is the
    centroid of the rising gradient across the edge, re-centred `recentre` times in a narrower
    window; `passes` repeats the whole fit from the new corners. Falls back to the given
    corners when the marker is tiny or the lines disagree with them by over 3 px.
    """
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    h, w = gray.shape[:2]
    pad = int(max_half_px) + 3
    lo = (np.floor(c0.min(axis=0)).astype(int) - pad).clip(0)
    hi = np.ceil(c0.max(axis=0)).astype(int) + pad
    sub = gray[lo[1] : min(hi[1], h), lo[0] : min(hi[0], w)].astype(np.float32)
    c = c0 - lo
    for _ in range(passes):
        side = c[_NEXT] - c  # side j runs from corner j to corner j+1
        length = np.sqrt((side**2).sum(axis=1))
        if length.min() < 8.0:
            break
        n = np.column_stack([side[:, 1], -side[:, 0]]) / length[:, None]
        if np.sum(n[0] * (c[0] + c[1] - 2.0 * c.mean(axis=0))) < 0:
            n = -n  # outward (corner order is consistent, so one test fixes all four)
        # search window: `half_bits` of a bit cell each side (4x4 marker + border = 6 cells), so
        # the next black->white step inside the marker (one cell in) stays outside it
        half = np.minimum(np.maximum(length / 6.0 * half_bits, 1.5), max_half_px)
        pts = c[:, None, :] + _EDGE_T[None, :, None] * side[:, None, :]  # (4, S, 2)
        offs = _EDGE_U[None, :] * half[:, None]  # (4, O)
        grid = pts[:, :, None, :] + offs[:, None, :, None] * n[:, None, None, :]  # (4, S, O, 2)
        grid = grid.reshape(-1, _EDGE_U.size, 2).astype(np.float32)
        prof = cv2.remap(
            sub, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        ).reshape(4, _EDGE_T.size, -1)
        g = np.maximum(prof[..., 1:] - prof[..., :-1], 0.0)  # intensity rising outward
        mids = (offs[:, :-1] + offs[:, 1:]) * 0.5  # (4, O-1)
        wsum = g.sum(axis=2)  # (4, S)
        if (wsum > 1e-6).sum(axis=1).min() < 4:
            break
        shift = (g * mids[:, None, :]).sum(axis=2) / np.maximum(wsum, 1e-6)
        for _ in range(recentre):  # re-centre on the edge so the window cannot pull it
            inner = (half * 0.6)[:, None, None]
            gw = g * (np.abs(mids[:, None, :] - shift[..., None]) <= inner)
            ws = np.maximum(gw.sum(axis=2), 1e-6)
            shift = (gw * mids[:, None, :]).sum(axis=2) / ws
        edge = pts + shift[..., None] * n[:, None, :]  # (4, S, 2) sub-pixel edge points
        wt = (wsum > 1e-6)[..., None]
        mean = (edge * wt).sum(axis=1) / wt.sum(axis=1)
        d = (edge - mean[:, None, :]) * wt
        sxx, syy = (d[..., 0] ** 2).sum(axis=1), (d[..., 1] ** 2).sum(axis=1)
        sxy = (d[..., 0] * d[..., 1]).sum(axis=1)
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # total-least-squares direction per side
        dx, dy = np.cos(ang), np.sin(ang)
        # corner j: mean[p] + k dir[p] = mean[j] + l dir[j], p = j - 1 (Cramer's rule for k)
        det = dx[_PREV] * -dy + dx * dy[_PREV]
        if np.abs(det).min() < 1e-9:
            break
        r = mean - mean[_PREV]
        k = (-dy * r[:, 0] + dx * r[:, 1]) / det
        new = mean[_PREV] + k[:, None] * np.column_stack([dx[_PREV], dy[_PREV]])
        if np.abs(new - c).max() > 3.0:
            break  # the lines disagree with the detection: keep what we have
        c = new
    return c + lo


def search_box(near: np.ndarray, shape: tuple[int, ...], margin: float = 1.0) -> tuple[int, ...]:
    """Return (x0, y0, x1, y1) px: the corners' box grown by `margin` x its size, 48 px or more."""
    lo, hi = near.min(axis=0), near.max(axis=0)
    grow = max(float(np.max(hi - lo)) * margin, 48.0)
    h, w = shape[:2]
    x0, y0 = (int(max(v - grow, 0)) for v in lo)
    x1, y1 = int(min(hi[0] + grow, w)), int(min(hi[1] + grow, h))
    return x0, y0, x1, y1


def detect_near(
    detector: cv2.aruco.ArucoDetector, gray: np.ndarray, near: np.ndarray
) -> dict[int, np.ndarray]:
    """Return detect() on the window around `near` corners, in full-image pixels."""
    x0, y0, x1, y1 = search_box(np.asarray(near, dtype=np.float64).reshape(4, 2), gray.shape)
    if x1 - x0 < 16 or y1 - y0 < 16:
        return {}
    found = detect(detector, np.ascontiguousarray(gray[y0:y1, x0:x1]))
    return {i: c + np.array([x0, y0], dtype=np.float64) for i, c in found.items()}


def object_points(size_m: float) -> np.ndarray:
    """Return the marker corners (4, 3) in the marker frame, metres, in IPPE_SQUARE order."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def solve_marker(
    corners: np.ndarray, size_m: float, k: np.ndarray, dist: lens.Distortion | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Return (rvec, tvec metres, RMS reprojection error px) of one square marker (IPPE_SQUARE)."""
    obj = object_points(size_m)
    pts = np.asarray(corners, dtype=np.float64).reshape(4, 1, 2)
    img, d = lens.for_pnp(pts, k, dist)  # fisheye: undistorted points, zero distortion
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return np.full(3, np.nan), np.full(3, np.nan), float("nan")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - img.reshape(4, 2)) ** 2, axis=1))))
    return rvec.ravel(), tvec.ravel(), err


def find_marker(
    detector: cv2.aruco.ArucoDetector,
    image: np.ndarray,
    marker_id: int,
    size_m: float,
    k: np.ndarray,
    dist: lens.Distortion | None = None,
    *,
    edge_refine: bool = True,
    near: np.ndarray | None = None,
) -> MarkerPose | None:
    """Return the pose of marker `marker_id` in `image`, or None when it is not seen.

    `near`: the marker's corners (4, 2) px in the previous frame; the detector first searches a
    window around them (a fraction of the full-frame cost) and falls back to the whole frame.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found = detect_near(detector, gray, near) if near is not None else {}
    if marker_id not in found:
        found = detect(detector, gray)
    if marker_id not in found:
        return None
    cells = detector.getDictionary().markerSize + 2  # bits + black border, a side
    half = 0.8 if cells == 6 else 0.8 * 6 / cells  # the window stays within one cell
    corners = (
        refine_by_edges(gray, found[marker_id], half_bits=half) if edge_refine else found[marker_id]
    )
    rvec, tvec, err = solve_marker(corners, size_m, k, dist)
    if not np.all(np.isfinite(tvec)):
        return None
    return MarkerPose(marker_id, corners, rvec, tvec, err)
