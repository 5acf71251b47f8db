"""Shadow Dexterous Hand fingertip positions from the 24 joint angles (the report's Tables 4 to 6).

Standard DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) (the report's eq. 5); a fingertip is
the origin of the last frame of its chain, in millimetres in the chain's frame 0 at the wrist
(e_L = 0T_L e_0, eq. 6). At zero angles the fingers point along +x of frame 0 and lie at
y = -34 (FF), -12 (MF), +12 (RF), +34 (LF) mm. LF5 is not in the tables (it is 0 in the report's
data) and does not move a fingertip.
"""

from __future__ import annotations

import numpy as np

from stages.kinematics.rokoko import SHADOW_JOINTS, GloveError

FINGERS: tuple[str, ...] = ("FF", "MF", "RF", "LF", "TH")
_HALF_PI = np.pi / 2

# Per chain: rows (a mm, alpha rad, joint or None, theta offset rad, d mm).
_Row = tuple[float, float, str | None, float, float]


def _finger(code: str, a1: float, d1: float, sign: float) -> tuple[_Row, ...]:
    """Return the DH rows of Table 5 (sign +1: FF, MF) or Table 6 (sign -1: RF, LF)."""
    return (
        (34.0, _HALF_PI, "WR2", 0.0, 0.0),
        (a1, -sign * _HALF_PI, "WR1", 0.0, d1),
        (0.0, sign * _HALF_PI, f"{code}4", 0.0, 0.0),
        (45.0, 0.0, f"{code}3", 0.0, 0.0),
        (25.0, 0.0, f"{code}2", 0.0, 0.0),
        (26.0, -_HALF_PI, f"{code}1", 0.0, 0.0),
    )


CHAINS: dict[str, tuple[_Row, ...]] = {
    "FF": _finger("FF", 95.0, 34.0, 1.0),
    "MF": _finger("MF", 99.0, 12.0, 1.0),
    "RF": _finger("RF", 95.0, -12.0, -1.0),
    "LF": _finger("LF", 86.0, -34.0, -1.0),
    "TH": (  # Table 4
        (32.0, _HALF_PI, "WR2", 0.0, 0.0),
        (0.0, np.pi / 4, "WR1", _HALF_PI, 0.0),
        (0.0, -_HALF_PI, "TH5", 0.0, 44.7),
        (38.0, _HALF_PI, "TH4", -_HALF_PI, 0.0),
        (0.0, -_HALF_PI, "TH3", 0.0, 0.0),
        (32.0, -_HALF_PI, "TH2", 0.0, 0.0),
        (27.5, _HALF_PI, "TH1", 0.0, 0.0),
    ),
}


def dh(theta: np.ndarray, d: float, a: float, alpha: float) -> np.ndarray:
    """Return the DH transforms (N, 4, 4) Rz(theta) Tz(d) Tx(a) Rx(alpha); theta (N,) rad."""
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    t = np.zeros((theta.shape[0], 4, 4))
    t[:, 0, 0], t[:, 0, 1], t[:, 0, 2], t[:, 0, 3] = c, -ca * s, sa * s, a * c
    t[:, 1, 0], t[:, 1, 1], t[:, 1, 2], t[:, 1, 3] = s, ca * c, -sa * c, a * s
    t[:, 2, 1], t[:, 2, 2], t[:, 2, 3] = sa, ca, d
    t[:, 3, 3] = 1.0
    return t


def fingertips(angles_deg: np.ndarray) -> np.ndarray:
    """Return fingertip positions (N, 5, 3) mm, FINGERS order, of (N, 24) angles in degrees."""
    a = np.asarray(angles_deg, dtype=np.float64)
    single = a.ndim == 1
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != len(SHADOW_JOINTS):
        raise GloveError(f"fingertips expects (N, 24) angles (deg), got {np.shape(angles_deg)}")
    rad = np.radians(a)
    col = {j: i for i, j in enumerate(SHADOW_JOINTS)}
    out = np.empty((a.shape[0], len(FINGERS), 3))
    for k, finger in enumerate(FINGERS):
        t = np.broadcast_to(np.eye(4), (a.shape[0], 4, 4))
        for link_a, alpha, joint, offset, d in CHAINS[finger]:
            theta = offset + (rad[:, col[joint]] if joint else 0.0)
            t = t @ dh(np.broadcast_to(theta, (a.shape[0],)), d, link_a, alpha)
        out[:, k] = t[:, :3, 3]
    return out[0] if single else out


def fingertip_error_mm(pred_deg: np.ndarray, true_deg: np.ndarray) -> np.ndarray:
    """Return the Euclidean fingertip error (N, 5) mm between two (N, 24) angle series (deg)."""
    return np.asarray(np.linalg.norm(fingertips(pred_deg) - fingertips(true_deg), axis=-1))
