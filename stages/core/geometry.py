"""Rotations and transforms shared by the simulator and the perception stages.

Head pose convention (DESIGN.md): R = Rz(roll) @ Ry(yaw) @ Rx(pitch), angles in degrees, in the
camera optical frame (x right, y down, z forward), relative to the frontal pose FRONTAL in which
the face looks straight into the camera. A point p of MediaPipe's canonical face (centimetres; x to
the image's right in a frontal view, y up, z out of the face toward the camera) maps to the camera
as p_cam = R @ FRONTAL @ p + t. Pitch turns about camera x, yaw about camera y (pointing down),
roll about camera z (pointing away from the camera), all right-handed.
"""

from __future__ import annotations

import numpy as np

FRONTAL = np.diag([1.0, -1.0, -1.0])  # canonical face frame -> camera frame at zero head pose


def rx(deg: float) -> np.ndarray:
    """Return the rotation about x by `deg` degrees."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(deg: float) -> np.ndarray:
    """Return the rotation about y by `deg` degrees."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(deg: float) -> np.ndarray:
    """Return the rotation about z by `deg` degrees."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def head_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Return R = Rz(roll) Ry(yaw) Rx(pitch) (degrees), the head's turn away from frontal."""
    return rz(roll) @ ry(yaw) @ rx(pitch)


def head_angles(r: np.ndarray) -> tuple[float, float, float]:
    """Invert head_rotation: return (roll, pitch, yaw) in degrees, yaw in [-90, 90]."""
    yaw = np.degrees(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    roll = np.degrees(np.arctan2(r[1, 0], r[0, 0]))
    pitch = np.degrees(np.arctan2(r[2, 1], r[2, 2]))
    return float(roll), float(pitch), float(yaw)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Return rotation matrices of quaternions q = (x, y, z, w): (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Return quaternion (x, y, z, w) with w >= 0 of a rotation matrix (3, 3)."""
    m = np.asarray(r, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.asarray(q)
    out /= np.linalg.norm(out)
    return out if out[3] >= 0 else -out


def transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Return the 4x4 homogeneous transform of a rotation (3, 3) and translation (3,) in metres."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t
