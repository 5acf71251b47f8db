"""Lens models on arrays: OpenCV pinhole coefficients or an equidistant fisheye, and PnP input.

CameraInfo's distortion model and coefficients become a `Distortion` (`distortion`); `for_pnp`
turns image points and a Distortion into what cv2.solvePnP takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stages.core.errors import ReachcastError

_PINHOLE = {"plumb_bob": (4, 5), "rational_polynomial": (8,)}  # model: coefficient counts allowed
_FISHEYE = ("equidistant", "fisheye")  # cv2.fisheye: k1..k4



class IntrinsicsError(ReachcastError):
    """Camera intrinsics that cannot be right; the stage adds the recording and topic."""


@dataclass(frozen=True)
class Fisheye:
    """Equidistant (fisheye) lens distortion, k1..k4 as cv2.fisheye takes them."""

    coeffs: np.ndarray  # (4,)


Distortion = np.ndarray | Fisheye  # (n,) OpenCV pinhole coefficients (0, 4, 5 or 8), or Fisheye


def distortion(model: str, d: tuple[float, ...] | np.ndarray) -> Distortion:
    """Return the distortion of a CameraInfo model and coefficients; raise IntrinsicsError."""
    coeffs = np.asarray(d, dtype=np.float64).ravel()
    name = model.strip().lower()
    if not np.all(np.isfinite(coeffs)):
        raise IntrinsicsError(f"distortion coefficients are not finite ({coeffs.tolist()})")
    if coeffs.size == 0 or (name in ("", "none") and not coeffs.any()):
        return np.zeros(0)  # no distortion given
    if name in _FISHEYE:
        if coeffs.size != 4:
            raise IntrinsicsError(f"distortion model '{model}' needs 4 coefficients, "
                                  f"got {coeffs.size}")
        return Fisheye(coeffs)
    if name in _PINHOLE:
        if coeffs.size not in _PINHOLE[name]:
            want = " or ".join(str(n) for n in _PINHOLE[name])
            raise IntrinsicsError(f"distortion model '{model}' needs {want} coefficients, "
                                  f"got {coeffs.size}")
        return coeffs
    known = ", ".join([*_PINHOLE, *_FISHEYE])
    raise IntrinsicsError(f"unknown distortion model '{model}' (known: {known})")


def for_pnp(
    points_px: np.ndarray, k: np.ndarray, dist: Distortion | None
) -> tuple[np.ndarray, np.ndarray]:
    """Return (points px, coefficients) for cv2.solvePnP and projectPoints with K.

    Fisheye points are undistorted onto the pinhole image of K (cv2.fisheye.undistortPoints),
    so PnP then runs with zero distortion; pinhole coefficients pass through unchanged.
    """
    if isinstance(dist, Fisheye):
        pts = np.asarray(points_px, dtype=np.float64)
        flat = cv2.fisheye.undistortPoints(pts.reshape(-1, 1, 2), k, dist.coeffs, P=k)
        return flat.reshape(pts.shape), np.zeros(5)
    return points_px, np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
