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
) -> MarkerPose | None:
    """Return the pose of marker `marker_id` in `image`, or None when it is not seen."""
    found = detect(detector, image)
    if marker_id not in found:
        return None
    rvec, tvec, err = solve_marker(found[marker_id], size_m, k, dist)
    if not np.all(np.isfinite(tvec)):
        return None
    return MarkerPose(marker_id, found[marker_id], rvec, tvec, err)
