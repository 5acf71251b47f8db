"""ArUco marker detection with sub-pixel corners and square-marker PnP, on images only."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class MarkerPose:
    """One marker: id, corners (4, 2) px (TL, TR, BR, BL), its pose in the camera frame."""

    marker_id: int
    corners: np.ndarray  # (4, 2) float64, pixels
    rvec: np.ndarray  # (3,) Rodrigues vector, marker -> camera optical frame
    tvec: np.ndarray  # (3,) metres, marker centre in the camera optical frame
    reproj_err_px: float  # RMS corner reprojection error, pixels


def make_detector(
    dictionary: str = "DICT_4X4_50",
    *,
    subpix: bool = True,
    params: cv2.aruco.DetectorParameters | None = None,
) -> cv2.aruco.ArucoDetector:
    """Return an ArucoDetector for a predefined dictionary name, sub-pixel corner refinement on."""
    try:
        dict_id = getattr(cv2.aruco, dictionary)
    except AttributeError as err:
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}") from err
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


def refine_by_edges(
    gray: np.ndarray, corners: np.ndarray, *, passes: int = 2, max_half_px: float = 4.0
) -> np.ndarray:
    """Return corners (4, 2) px as intersections of lines fitted to the marker's four outer edges.

    cornerSubPix on a blurred L-shaped corner is pulled into the square (about 0.3 px with
    0.6 px defocus), which biases depth by ~1 % at 1 m. An edge's gradient centroid is unbiased
    under any symmetric blur (defocus, motion), so sub-pixel edge points sampled across the middle
    70 % of each side, fitted with lines, give corners without that bias.
    """
    img = gray.astype(np.float32)
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2).copy()
    for _ in range(passes):
        centre = c.mean(axis=0)
        lines = []
        for j in range(4):
            p0, p1 = c[j], c[(j + 1) % 4]
            length = float(np.linalg.norm(p1 - p0))
            if length < 8.0:
                return c
            u = (p1 - p0) / length
            n = np.array([u[1], -u[0]])
            if np.dot(n, (p0 + p1) / 2.0 - centre) < 0:
                n = -n  # outward normal: black inside, light outside
            half = float(np.clip(length / 12.0, 1.5, max_half_px))  # half a bit cell, at most
            ts = np.linspace(0.15, 0.85, int(np.clip(length, 8, 64)))
            offs = np.arange(-half, half + 1e-9, 0.25)
            pts = p0 + ts[:, None] * (p1 - p0)  # (N, 2)
            grid = pts[:, None, :] + offs[None, :, None] * n  # (N, M, 2)
            prof = cv2.remap(
                img,
                grid[..., 0].astype(np.float32),
                grid[..., 1].astype(np.float32),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            g = np.clip(np.diff(prof.astype(np.float64), axis=1), 0.0, None)  # rising outward
            mids = (offs[:-1] + offs[1:]) / 2.0
            w = g.sum(axis=1)
            ok = w > 1e-6
            if ok.sum() < 4:
                return c
            s = (g[ok] * mids).sum(axis=1) / w[ok]
            edge = pts[ok] + s[:, None] * n
            mean = edge.mean(axis=0)
            _, _, vt = np.linalg.svd(edge - mean)
            lines.append((mean, vt[0]))
        new = np.empty_like(c)
        for j in range(4):
            (a, da), (b, db) = lines[(j - 1) % 4], lines[j]
            m = np.column_stack([da, -db])
            if abs(np.linalg.det(m)) < 1e-9:
                return c
            k = np.linalg.solve(m, b - a)
            new[j] = a + k[0] * da
        if np.max(np.abs(new - c)) > 3.0:
            return c  # lines disagree with the detection: keep cornerSubPix's corners
        c = new
    return c


def object_points(size_m: float) -> np.ndarray:
    """Return the marker corners (4, 3) in the marker frame, metres, in IPPE_SQUARE order."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def solve_marker(
    corners: np.ndarray, size_m: float, k: np.ndarray, dist: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Return (rvec, tvec metres, RMS reprojection error px) of one square marker (IPPE_SQUARE)."""
    obj = object_points(size_m)
    img = np.asarray(corners, dtype=np.float64).reshape(4, 1, 2)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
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
    dist: np.ndarray | None = None,
    *,
    edge_refine: bool = True,
) -> MarkerPose | None:
    """Return the pose of marker `marker_id` in `image`, or None when it is not seen."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found = detect(detector, gray)
    if marker_id not in found:
        return None
    corners = refine_by_edges(gray, found[marker_id]) if edge_refine else found[marker_id]
    rvec, tvec, err = solve_marker(corners, size_m, k, dist)
    if not np.all(np.isfinite(tvec)):
        return None
    return MarkerPose(marker_id, corners, rvec, tvec, err)
