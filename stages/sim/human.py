"""Participants: body layout, head-gaze coupling, reach end points, hand and arm geometry.

Head-gaze model: the eyes take the whole gaze shift, the head only part of it,
head = k * max(0, |gaze| - d) per axis (k, d per participant), so small shifts need no head
turn at all; the head starts 100 to 300 ms before the hand. Angles here are world turns of the
head: yaw about base_link +z, pitch positive looking up, in degrees. All positions are
base_link, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.core.geometry import FRONTAL, head_angles

# Neutral face frame in base_link: x = the person's left (-y), y = up, z = out of the face (-x).
FACE_NEUTRAL = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
FACE_FROM_PIVOT = np.array(
    [0.0, 0.06, 0.075]
)  # canonical face origin from the neck pivot, face axes
UPPER_ARM_M, FOREARM_M = 0.29, 0.27


@dataclass(frozen=True)
class Participant:
    """One simulated person's fixed traits."""

    index: int
    shoulder: np.ndarray  # (3,) right shoulder, base_link
    pivot: np.ndarray  # (3,) head rotation centre (top of the neck), base_link
    rest: np.ndarray  # (3,) marker position with the hand resting on the table
    head_gain: float  # k of head = k max(0, |gaze| - d)
    deadzone_deg: float  # d
    roll_per_yaw: float  # head roll that comes with a yaw turn, deg per deg
    neutral_deg: tuple[float, float, float]  # resting head offset: roll, pitch (down), yaw
    reach_mean_s: float  # mean reach duration
    reach_limit_m: float  # the farthest comfortable marker distance from the shoulder


def draw_participant(rng: np.random.Generator, index: int) -> Participant:
    """Draw a participant's traits (shoulder, head, gains, timing) from `rng`."""
    shoulder = np.array([0.93, 0.17, 0.30]) + rng.normal(0.0, [0.025, 0.03, 0.03])
    pivot = shoulder + np.array([0.04, -0.17, 0.19]) + rng.normal(0.0, [0.01, 0.01, 0.015])
    rest = np.array([0.80, 0.24, 0.035]) + rng.normal(0.0, [0.02, 0.02, 0.003])
    return Participant(
        index=index,
        shoulder=shoulder,
        pivot=pivot,
        rest=rest,
        head_gain=float(rng.uniform(0.2, 0.8)),
        deadzone_deg=float(rng.uniform(6.0, 20.0)),
        roll_per_yaw=float(rng.uniform(-0.15, 0.15)),
        neutral_deg=(
            float(rng.normal(0, 2.0)),
            float(rng.normal(6.0, 3.0)),
            float(rng.normal(0, 3.0)),
        ),
        reach_mean_s=float(rng.uniform(0.95, 1.25)),
        reach_limit_m=float(rng.uniform(0.60, 0.66)),
    )


def gaze_angles(eye: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Return the gaze (yaw about +z from facing -x, elevation) in degrees from eye to target."""
    v = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    yaw = np.degrees(np.arctan2(-v[1], -v[0]))
    pitch = np.degrees(np.arctan2(v[2], np.hypot(v[0], v[1])))
    return float(yaw), float(pitch)


def head_turn(gaze_deg: np.ndarray | float, gain: float, deadzone_deg: float) -> np.ndarray:
    """Return the head's share of a gaze shift: sign(g) * k * max(0, |g| - d), degrees."""
    g = np.asarray(gaze_deg, dtype=np.float64)
    return np.sign(g) * gain * np.maximum(0.0, np.abs(g) - deadzone_deg)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0], out[:, 1, 1], out[:, 1, 2], out[:, 2, 1], out[:, 2, 2] = 1.0, c, -s, s, c
    return out


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0], out[:, 0, 2], out[:, 1, 1], out[:, 2, 0], out[:, 2, 2] = c, s, 1.0, -s, c
    return out


def face_rotation(p: Participant, turn_deg: np.ndarray) -> np.ndarray:
    """Return R_base_face (N, 3, 3) for world turns (N, 3) = (yaw, pitch up, roll) degrees."""
    t = np.radians(np.asarray(turn_deg, dtype=np.float64).reshape(-1, 3))
    r0, p0, y0 = np.radians(p.neutral_deg)
    neutral = (
        FACE_NEUTRAL @ _ry(np.array([y0]))[0] @ _rx(np.array([p0]))[0] @ _rz(np.array([r0]))[0]
    )
    return _rz(t[:, 0]) @ neutral @ _rx(-t[:, 1]) @ _rz(t[:, 2])


def face_origin(p: Participant, r_base_face: np.ndarray) -> np.ndarray:
    """Return the canonical face origin (N, 3) in base_link for head rotations (N, 3, 3)."""
    return p.pivot + r_base_face @ FACE_FROM_PIVOT


def camera_head_angles(r_cam_base: np.ndarray, r_base_face: np.ndarray) -> np.ndarray:
    """Return (N, 3) roll, pitch, yaw degrees in the camera frame (geometry.head_rotation)."""
    r_head = r_cam_base @ r_base_face @ FRONTAL  # R_cam_face = R_head FRONTAL
    return np.array([head_angles(r) for r in r_head])


def end_point(rng: np.random.Generator, tool0: np.ndarray, shoulder: np.ndarray) -> np.ndarray:
    """Return where the marker stops: 1 to 2 cm from tool0, on the participant's side."""
    toward = np.asarray(shoulder) - np.asarray(tool0)
    toward /= np.linalg.norm(toward)
    d = toward + rng.normal(0.0, 0.45, 3)
    d /= np.linalg.norm(d)
    if d @ toward < 0.3:
        d = toward
    return np.asarray(tool0) + d * rng.uniform(0.011, 0.019)


def hand_rotation(pos: np.ndarray, shoulder: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """Return R_base_marker (N, 3, 3): normal up (palm down) tilted by tilt (N, 3); y to fingers."""
    n = np.array([0.0, 0.0, 1.0]) + np.asarray(tilt)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    u = np.asarray(pos) - np.asarray(shoulder)
    u[:, 2] *= 0.3  # fingers point mostly along the table
    y = u - np.sum(u * n, axis=1, keepdims=True) * n
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, n)
    return np.stack([x, y, n], axis=2)


def elbow_positions(marker: np.ndarray, r_marker: np.ndarray, shoulder: np.ndarray) -> np.ndarray:
    """Return elbow positions (N, 3): two-link arm from shoulder to wrist, elbow down and out."""
    wrist = marker - 0.07 * r_marker[:, :, 1] - 0.02 * r_marker[:, :, 2]
    v = wrist - shoulder
    d = np.clip(np.linalg.norm(v, axis=1, keepdims=True), 1e-6, UPPER_ARM_M + FOREARM_M - 1e-6)
    u = v / d
    a = (UPPER_ARM_M**2 - FOREARM_M**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(UPPER_ARM_M**2 - a**2, 0.0))
    e0 = np.array([0.0, 0.45, -1.0])
    e = e0 - np.sum(u * e0, axis=1, keepdims=True) * u
    e /= np.linalg.norm(e, axis=1, keepdims=True) + 1e-12
    return shoulder + a * u + h * e
