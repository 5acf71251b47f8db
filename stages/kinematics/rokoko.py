"""Rokoko Studio live JSON v3 frames <-> the 24 Shadow Hand joint angles (report Table 2 order).

A frame is `{"version": 3, "scene": {"timestamp", "actors": [{"name", "meta": {"hasGloves", ...},
"body": {<joint>: {"position": {x,y,z} m, "rotation": {x,y,z,w}}}}]}}` with 63 joints (23 body,
40 finger), the layout of Rokoko's own T-pose file (tests/data/external/rokoko/tposeStudio.json).
Rotations are read as Hamilton unit quaternions (x, y, z, w) of each bone in Rokoko's y-up world.

Angles come from each bone's rotation relative to its parent, relative again to the same pair in
the T-pose: D = (R_parent_tpose^T R_child_tpose)^T R_parent^T R_child, so the T-pose is the neutral
pose (all angles 0). D is written in anatomical axes fixed to the T-pose hand: F distal (wrist to
fingertips; +x for the right hand, -x for the left), N dorsal (back of the hand, +y: palms face
down) and R radial (toward the thumb, +z); flexion axis = N x F (positive curls toward the palm),
radial axis = F x R (positive turns toward the thumb). Each joint pair is split as the intrinsic
sequence D = Rot(a1, first) Rot(a2, residual) Rot(a3, third), with the twist-like residual in the
middle so both reported angles span (-180, 180]:

  lowerArm -> hand          a1 radial   -> WR2 (deviation)   a3 flexion -> WR1 (flexion)
  hand -> ThumbProximal     a1 distal   -> TH5 (rotation)    a3 flexion -> TH4 (abduction)
  ThumbProximal -> Medial   a1 flexion  -> TH3               a3 radial  -> TH2
  ThumbMedial -> Distal     a1 radial   (residual)           a3 flexion -> TH1
  hand -> XProximal         a1 abduct   -> X4                a3 flexion -> X3 (MCP)
  XProximal -> XMedial      a1 abduct   (residual)           a3 flexion -> X2 (PIP)
  XMedial -> XDistal        a1 abduct   (residual)           a3 flexion -> X1 (DIP)

X is FF (Index), MF (Middle), RF (Ring), LF (Little). Abduction is positive toward the thumb for FF
and MF and away from it for RF and LF (the report: anti-clockwise vs clockwise positive). LF5 is 0
as in the report. The residual (about a2) is not a Shadow joint and is discarded. Angles are
degrees in (-180, 180]; the glove stage unwraps them over time. No public stream with gloves on
exists to check signs against (tests/data/external/rokoko/SOURCES.md): the T-pose is real, the
signs are this convention, and encode_frame is the parser's exact inverse.
"""

from __future__ import annotations

import json
from functools import cache, lru_cache
from typing import Any, Literal

import numpy as np
import orjson

from stages.core.errors import ReachcastError
from stages.core.geometry import quat_to_matrix

SHADOW_JOINTS: tuple[str, ...] = (
    "FF1", "MF1", "RF1", "LF1", "FF2", "MF2", "RF2", "LF2", "FF3", "MF3", "RF3", "LF3",
    "FF4", "MF4", "RF4", "LF4", "LF5", "TH1", "TH2", "TH3", "TH4", "TH5", "WR1", "WR2",
)  # fmt: skip
# Observed motion range of the report's data set (Table 2), degrees.
SHADOW_RANGES_DEG: dict[str, tuple[float, float]] = {
    "FF1": (0, 77), "MF1": (0, 82), "RF1": (0, 79), "LF1": (0, 71),
    "FF2": (0, 114), "MF2": (0, 121), "RF2": (0, 116), "LF2": (0, 105),
    "FF3": (-28, 84), "MF3": (-33, 92), "RF3": (-44, 101), "LF3": (-56, 106),
    "FF4": (-22, 14), "MF4": (-8, 33), "RF4": (-47, 0), "LF4": (-76, 0), "LF5": (0, 0),
    "TH1": (-18, 50), "TH2": (-27, 75), "TH3": (-63, 2), "TH4": (-34, 337), "TH5": (-335, 159),
    "WR1": (-179, 179), "WR2": (-179, 179),
}  # fmt: skip

Hand = Literal["right", "left"]
# Drop reasons returned by parse_frame.
MALFORMED = "malformed_json"
NO_ACTOR = "no_actor"
NO_GLOVE = "no_glove"
MISSING_JOINT = "missing_joint"
NON_UNIT = "non_unit_quaternion"
REASONS = (MALFORMED, NO_ACTOR, NO_GLOVE, MISSING_JOINT, NON_UNIT)

_FINGERS = ("Index", "Middle", "Ring", "Little")
_CODES = ("FF", "MF", "RF", "LF")
# The bones the 24 angles need, per hand (the Tip joints carry no Shadow angle).
BONES: tuple[str, ...] = (
    "LowerArm", "Hand", "ThumbProximal", "ThumbMedial", "ThumbDistal",
    *(f"{f}{p}" for f in _FINGERS for p in ("Proximal", "Medial", "Distal")),
)  # fmt: skip
_B = {b: i for i, b in enumerate(BONES)}
# (parent, child, axes a1 a2 a3, joint of the first angle, joint of the third angle)
_PAIRS: tuple[tuple[str, str, tuple[str, str, str], str | None, str | None], ...] = (
    ("LowerArm", "Hand", ("rad", "dist", "flex"), "WR2", "WR1"),
    ("Hand", "ThumbProximal", ("dist", "rad", "flex"), "TH5", "TH4"),
    ("ThumbProximal", "ThumbMedial", ("flex", "dist", "rad"), "TH3", "TH2"),
    ("ThumbMedial", "ThumbDistal", ("rad", "dist", "flex"), None, "TH1"),
    *(
        pair
        for f, c in zip(_FINGERS, _CODES, strict=True)
        for pair in (
            ("Hand", f"{f}Proximal", (f"abd{c}", "dist", "flex"), f"{c}4", f"{c}3"),
            (f"{f}Proximal", f"{f}Medial", (f"abd{c}", "dist", "flex"), None, f"{c}2"),
            (f"{f}Medial", f"{f}Distal", (f"abd{c}", "dist", "flex"), None, f"{c}1"),
        )
    ),
)

# Rokoko Studio's T-pose (the plugin's tposeStudio.json, LGPL-3.0): joint -> (position m, xyzw).
_TPOSE_ACTOR = {"name": "DemoProfile", "color": [0, 138, 152],
                "dimensions": {"totalHeight": 1.93, "hipHeight": 1.02497}}  # fmt: skip
TPOSE: dict[str, tuple[tuple[float, float, float], tuple[float, float, float, float]]] = {
    "hip": ((-0.00032, 0.9449, 0.023), (0.0, 0.0, 0.0, -1.0)),
    "spine": ((-0.00032, 1.0374, -0.02005), (0.0, 0.0, -1.0, 0.0)),
    "chest": ((0.00028, 1.20295, -0.01746), (0.0, 0.0, -1.0, 0.0)),
    "neck": ((0.00028, 1.56374, -0.01746), (0.0, 0.0, -1.0, 0.0)),
    "head": ((0.00028, 1.67771, -0.01746), (0.0, 0.0, -1.0, 0.0)),
    "leftShoulder": ((-0.07649, 1.47839, 0.00341), (-0.0923, 0.0923, 0.70106, -0.70106)),
    "leftUpperArm": ((-0.21992, 1.47839, -0.03502), (-0.5, -0.5, 0.5, -0.5)),
    "leftLowerArm": ((-0.50451, 1.47839, -0.03502), (-0.5, -0.5, 0.5, -0.5)),
    "leftHand": ((-0.81789, 1.47839, -0.03502), (-0.5, -0.5, 0.5, -0.5)),
    "rightShoulder": ((0.07704, 1.47839, 0.00341), (0.0923, 0.0923, 0.70106, 0.70106)),
    "rightUpperArm": ((0.22048, 1.47839, -0.03502), (0.5, -0.5, 0.5, 0.5)),
    "rightLowerArm": ((0.50507, 1.47839, -0.03502), (0.5, -0.5, 0.5, 0.5)),
    "rightHand": ((0.81845, 1.47839, -0.03502), (0.5, -0.5, 0.5, 0.5)),
    "leftUpLeg": ((-0.08864, 0.9449, 0.023), (0.0, 0.70711, 0.0, 0.70711)),
    "leftLeg": ((-0.08864, 0.47385, 0.023), (0.0, 0.70711, 0.0, 0.70711)),
    "leftFoot": ((-0.08932, 0.0017, 0.023), (0.0, 0.70711, -0.70711, 0.0)),
    "leftToe": ((-0.08932, -0.06624, 0.16641), (0.0, 0.70711, -0.70711, 0.0)),
    "leftToeEnd": ((-0.08932, -0.07993, 0.24749), (0.0, 0.70711, -0.70711, 0.0)),
    "rightUpLeg": ((0.088, 0.9449, 0.023), (0.0, -0.70711, 0.0, 0.70711)),
    "rightLeg": ((0.088, 0.47385, 0.023), (0.0, -0.70711, 0.0, 0.70711)),
    "rightFoot": ((0.08868, 0.0017, 0.023), (0.0, -0.70711, 0.70711, 0.0)),
    "rightToe": ((0.08868, -0.06624, 0.16641), (0.0, -0.70711, 0.70711, 0.0)),
    "rightToeEnd": ((0.08868, -0.07993, 0.24749), (0.0, -0.70711, 0.70711, 0.0)),
    "leftThumbProximal": ((-0.84086, 1.47726, -0.00423), (-0.56099, -0.70106, 0.43046, -0.0923)),
    "leftThumbMedial": ((-0.87859, 1.47726, 0.01755), (-0.65328, -0.65328, 0.2706, -0.2706)),
    "leftThumbDistal": ((-0.91165, 1.47726, 0.01755), (-0.65328, -0.65328, 0.2706, -0.2706)),
    "leftThumbTip": ((-0.94943, 1.47726, 0.01755), (-0.65328, -0.65328, 0.2706, -0.2706)),
    "leftIndexProximal": ((-0.90681, 1.47726, -0.00677), (-0.5, -0.5, 0.5, -0.5)),
    "leftIndexMedial": ((-0.95795, 1.47726, -0.00677), (-0.5, -0.5, 0.5, -0.5)),
    "leftIndexDistal": ((-0.98942, 1.47726, -0.00677), (-0.5, -0.5, 0.5, -0.5)),
    "leftIndexTip": ((-1.02025, 1.47726, -0.00677), (-0.5, -0.5, 0.5, -0.5)),
    "leftMiddleProximal": ((-0.90779, 1.47726, -0.029), (-0.5, -0.5, 0.5, -0.5)),
    "leftMiddleMedial": ((-0.95975, 1.47726, -0.029), (-0.5, -0.5, 0.5, -0.5)),
    "leftMiddleDistal": ((-0.99402, 1.47726, -0.029), (-0.5, -0.5, 0.5, -0.5)),
    "leftMiddleTip": ((-1.02717, 1.47726, -0.029), (-0.5, -0.5, 0.5, -0.5)),
    "leftRingProximal": ((-0.90388, 1.47725, -0.05089), (-0.5, -0.5, 0.5, -0.5)),
    "leftRingMedial": ((-0.95292, 1.47726, -0.05089), (-0.5, -0.5, 0.5, -0.5)),
    "leftRingDistal": ((-0.98454, 1.47725, -0.05089), (-0.5, -0.5, 0.5, -0.5)),
    "leftRingTip": ((-1.01534, 1.47726, -0.05089), (-0.5, -0.5, 0.5, -0.5)),
    "leftLittleProximal": ((-0.89519, 1.47726, -0.06959), (-0.5, -0.5, 0.5, -0.5)),
    "leftLittleMedial": ((-0.93678, 1.47726, -0.06959), (-0.5, -0.5, 0.5, -0.5)),
    "leftLittleDistal": ((-0.96292, 1.47726, -0.06959), (-0.5, -0.5, 0.5, -0.5)),
    "leftLittleTip": ((-0.98954, 1.47726, -0.06959), (-0.5, -0.5, 0.5, -0.5)),
    "rightThumbProximal": ((0.84142, 1.47726, -0.00423), (0.56099, -0.70106, 0.43046, 0.0923)),
    "rightThumbMedial": ((0.87915, 1.47726, 0.01755), (0.65328, -0.65328, 0.2706, 0.2706)),
    "rightThumbDistal": ((0.91221, 1.47725, 0.01755), (0.65328, -0.65328, 0.2706, 0.2706)),
    "rightThumbTip": ((0.94999, 1.47726, 0.01755), (0.65328, -0.65328, 0.2706, 0.2706)),
    "rightIndexProximal": ((0.90737, 1.47726, -0.00677), (0.5, -0.5, 0.5, 0.5)),
    "rightIndexMedial": ((0.95851, 1.47726, -0.00677), (0.5, -0.5, 0.5, 0.5)),
    "rightIndexDistal": ((0.98997, 1.47726, -0.00677), (0.5, -0.5, 0.5, 0.5)),
    "rightIndexTip": ((1.02081, 1.47726, -0.00677), (0.5, -0.5, 0.5, 0.5)),
    "rightMiddleProximal": ((0.90835, 1.47726, -0.029), (0.5, -0.5, 0.5, 0.5)),
    "rightMiddleMedial": ((0.96031, 1.47726, -0.029), (0.5, -0.5, 0.5, 0.5)),
    "rightMiddleDistal": ((0.99458, 1.47726, -0.029), (0.5, -0.5, 0.5, 0.5)),
    "rightMiddleTip": ((1.02773, 1.47726, -0.029), (0.5, -0.5, 0.5, 0.5)),
    "rightRingProximal": ((0.90444, 1.47725, -0.05089), (0.5, -0.5, 0.5, 0.5)),
    "rightRingMedial": ((0.95348, 1.47725, -0.05089), (0.5, -0.5, 0.5, 0.5)),
    "rightRingDistal": ((0.9851, 1.47725, -0.05089), (0.5, -0.5, 0.5, 0.5)),
    "rightRingTip": ((1.01589, 1.47726, -0.05089), (0.5, -0.5, 0.5, 0.5)),
    "rightLittleProximal": ((0.89575, 1.47726, -0.06959), (0.5, -0.5, 0.5, 0.5)),
    "rightLittleMedial": ((0.93734, 1.47726, -0.06959), (0.5, -0.5, 0.5, 0.5)),
    "rightLittleDistal": ((0.96348, 1.47726, -0.06959), (0.5, -0.5, 0.5, 0.5)),
    "rightLittleTip": ((0.9901, 1.47726, -0.06959), (0.5, -0.5, 0.5, 0.5)),
}


class GloveError(ReachcastError):
    """Bad arguments to the glove conversion (not bad frames: those are dropped and counted)."""


def _side_axes(hand: Hand) -> dict[str, np.ndarray]:
    """Return the anatomical axes (world, T-pose) by name for one hand."""
    f = np.array([1.0, 0.0, 0.0]) if hand == "right" else np.array([-1.0, 0.0, 0.0])
    n = np.array([0.0, 1.0, 0.0])
    r = np.array([0.0, 0.0, 1.0])
    rad = np.cross(f, r)
    axes = {"dist": f, "flex": np.cross(n, f), "rad": rad}
    axes.update({"abdFF": rad, "abdMF": rad, "abdRF": -rad, "abdLF": -rad})
    return axes


class _Tables:
    """Per-hand constants: per joint pair left = B^T R_parent0 and right = R_child0^T B.

    B holds the pair's axes (a1, a2, a3) as columns (world, T-pose), R_*0 are T-pose rotations;
    then left (R_parent^T R_child) right is D written in the basis B: Rx(first) Ry(res) Rz(third).
    """

    def __init__(self, hand: Hand) -> None:
        if hand not in ("right", "left"):
            raise GloveError(f"hand must be 'right' or 'left', got {hand!r}")
        self.names = tuple(hand + b for b in BONES)
        rest = quat_to_matrix(np.array([TPOSE[n][1] for n in self.names]))  # (17, 3, 3)
        axes = _side_axes(hand)
        self.parent = np.array([_B[p] for p, *_ in _PAIRS])
        self.child = np.array([_B[c] for _, c, *_ in _PAIRS])
        left, right = [], []
        for p, c, (a1, a2, a3), _, _ in _PAIRS:
            basis = np.stack([axes[a1], axes[a2], axes[a3]], axis=1)
            if np.linalg.det(basis) < 0:  # the middle (residual) axis may be flipped freely
                basis[:, 1] *= -1
            left.append(basis.T @ rest[_B[p]])
            right.append(rest[_B[c]].T @ basis)
        self.left = np.stack(left)  # (16, 3, 3)
        self.right = np.stack(right)
        first = [(k, SHADOW_JOINTS.index(j)) for k, (*_, j, _) in enumerate(_PAIRS) if j]
        third = [(k, SHADOW_JOINTS.index(j)) for k, (*_, j) in enumerate(_PAIRS) if j]
        self.first = np.array(first)  # (pair, shadow column) pairs
        self.third = np.array(third)


@cache
def _tables(hand: Hand) -> _Tables:
    return _Tables(hand)


def _loads(text: str | bytes) -> Any:
    """json.loads, through orjson where it can: 1.6x faster on Rokoko frames (json.loads was 60 %
    of the glove stage), the same values. What orjson refuses and json takes (NaN, Infinity,
    integers beyond 64 bits) goes to json.loads, so every frame is read, or dropped, as before."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def parse_frame(
    text: str | bytes, *, hand: Hand = "right", actor: str | None = None, norm_tol: float = 1e-3
) -> np.ndarray | str:
    """Return the (17, 4) xyzw rotations of BONES for `hand`, or the reason the frame is dropped.

    `actor` picks the actor by name (None: the first); the frame is dropped when its meta says
    there is no glove on that hand, a needed joint is missing, or a quaternion's norm is more than
    `norm_tol` away from 1 (or not finite).
    """
    try:
        doc = _loads(text)
        actors = doc["scene"]["actors"]
    except (ValueError, TypeError, KeyError, RecursionError):  # RecursionError: deep nesting
        return MALFORMED
    if not isinstance(actors, list):
        return MALFORMED
    chosen = next(
        (a for a in actors if actor is None or (isinstance(a, dict) and a.get("name") == actor)),
        None,
    )
    if not isinstance(chosen, dict):
        return NO_ACTOR
    meta = chosen.get("meta") or {}
    if not isinstance(meta, dict):
        return NO_GLOVE
    side = "hasRightGlove" if hand == "right" else "hasLeftGlove"
    if meta.get("hasGloves") is not True or meta.get(side, True) is not True:
        return NO_GLOVE
    body = chosen.get("body")
    if not isinstance(body, dict):
        return MISSING_JOINT
    try:
        rows = [body[hand + b]["rotation"] for b in BONES]
        quats = np.array([(r["x"], r["y"], r["z"], r["w"]) for r in rows], dtype=np.float64)
    except (KeyError, TypeError):
        return MISSING_JOINT
    except (ValueError, OverflowError):  # OverflowError: an integer beyond float range
        return NON_UNIT
    norm = np.sqrt(np.einsum("ij,ij->i", quats, quats))
    if not np.all(np.abs(norm - 1.0) <= norm_tol):  # False for NaN as well
        return NON_UNIT
    return quats


def to_shadow(quats: np.ndarray, *, hand: Hand = "right") -> np.ndarray:
    """Return the Shadow joint angles, degrees in (-180, 180]: (..., 17, 4) xyzw -> (..., 24)."""
    q = np.asarray(quats, dtype=np.float64)
    if q.shape[-2:] != (len(BONES), 4):
        raise GloveError(f"to_shadow expects (..., {len(BONES)}, 4) quaternions, got {q.shape}")
    t = _tables(hand)
    rot = quat_to_matrix(q)  # (..., 17, 3, 3)
    rel = np.swapaxes(rot[..., t.parent, :, :], -1, -2) @ rot[..., t.child, :, :]
    d = t.left @ rel @ t.right  # (..., 16, 3, 3): Rx(first) Ry(residual) Rz(third)
    out = np.zeros((*q.shape[:-2], len(SHADOW_JOINTS)))
    k, col = t.first[:, 0], t.first[:, 1]
    out[..., col] = np.arctan2(-d[..., k, 1, 2], d[..., k, 2, 2])
    k, col = t.third[:, 0], t.third[:, 1]
    out[..., col] = np.arctan2(-d[..., k, 0, 1], d[..., k, 0, 0])
    return np.degrees(out)


def _rot(axis: int, a: np.ndarray) -> np.ndarray:
    """Return rotations (..., 3, 3) about basis axis 0, 1 or 2 by angles a (rad)."""
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((*np.shape(a), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i], m[..., j, j], m[..., i, j], m[..., j, i] = c, c, -s, s
    return m


def _matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Return xyzw quaternions (w >= 0) of rotation matrices (..., 3, 3), Shepperd's method."""
    w2 = 1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    x2 = 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2]
    y2 = 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2]
    z2 = 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]
    big = np.argmax(np.stack([x2, y2, z2, w2], -1), -1)
    d21, s12 = m[..., 2, 1] - m[..., 1, 2], m[..., 1, 2] + m[..., 2, 1]
    d02, s02 = m[..., 0, 2] - m[..., 2, 0], m[..., 0, 2] + m[..., 2, 0]
    d10, s01 = m[..., 1, 0] - m[..., 0, 1], m[..., 0, 1] + m[..., 1, 0]
    cand = np.stack([
        np.stack([x2, s01, s02, d21], -1), np.stack([s01, y2, s12, d02], -1),
        np.stack([s02, s12, z2, d10], -1), np.stack([d21, d02, d10, w2], -1),
    ], -2)  # fmt: skip
    q = np.take_along_axis(cand, big[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def bone_rotations(angles_deg: np.ndarray, *, hand: Hand = "right") -> np.ndarray:
    """Return world rotations (..., 17, 3, 3) of BONES with the lower arm held at the T-pose."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    if a.shape[-1] != len(SHADOW_JOINTS):
        raise GloveError(f"expected (..., 24) Shadow angles, got shape {a.shape}")
    t = _tables(hand)
    first = np.zeros((*a.shape[:-1], len(_PAIRS)))
    third = np.zeros_like(first)
    first[..., t.first[:, 0]] = a[..., t.first[:, 1]]
    third[..., t.third[:, 0]] = a[..., t.third[:, 1]]
    d = _rot(0, first) @ _rot(2, third)  # residual (middle) angle 0
    rel = np.swapaxes(t.left, -1, -2) @ d @ np.swapaxes(t.right, -1, -2)  # R_p^T R_c
    out = np.empty((*a.shape[:-1], len(BONES), 3, 3))
    out[..., 0, :, :] = quat_to_matrix(np.array(TPOSE[t.names[0]][1]))
    for k in range(len(_PAIRS)):  # parents come before children in _PAIRS
        out[..., t.child[k], :, :] = out[..., t.parent[k], :, :] @ rel[..., k, :, :]
    return out


def _hand_joints(hand: Hand) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Return `hand`'s LowerArm, Hand and 20 finger joint names, parent index, BONES index (-1)."""
    names = [hand + "LowerArm", hand + "Hand"]
    for finger in ("Thumb", *_FINGERS):
        names += [f"{hand}{finger}{p}" for p in ("Proximal", "Medial", "Distal", "Tip")]
    parents = [-1, 0] + [1 if k % 4 == 2 else k - 1 for k in range(2, len(names))]
    bones = [_B.get(n[len(hand):], -1) for n in names]
    return tuple(names), np.array(parents), np.array(bones)


def encode_frames(
    angles_deg: np.ndarray,
    *,
    timestamps_s: np.ndarray,
    actor: str = "glove",
    has_gloves: bool = True,
    fps: float = 100.0,
) -> list[str]:
    """Return one Rokoko Studio live JSON v3 frame per row of (N, 24) Shadow angles in degrees.

    Both hands carry the same angles (each in its own mirrored convention); the body stays in
    the T-pose; zeros give the T-pose hands of Rokoko's file. parse_frame + to_shadow map a frame
    back to its angles wrapped to (-180, 180].
    """
    a = np.asarray(angles_deg, dtype=np.float64)
    stamps = np.asarray(timestamps_s, dtype=np.float64).reshape(-1)
    if a.ndim != 2 or a.shape[1] != len(SHADOW_JOINTS) or not np.all(np.isfinite(a)):
        raise GloveError(f"encode_frames expects (N, 24) finite angles in degrees, got {a.shape}")
    if stamps.shape != (a.shape[0],):
        raise GloveError(f"need one timestamp per frame, got {stamps.shape} for {a.shape[0]}")
    dynamic: dict[str, np.ndarray] = {}  # joint -> (N, 7) position m + quaternion xyzw
    for hand in ("right", "left"):
        names, parents, bones = _hand_joints(hand)
        rest = quat_to_matrix(np.array([TPOSE[n][1] for n in names]))  # (22, 3, 3)
        p0 = np.array([TPOSE[n][0] for n in names])
        bone_rot = bone_rotations(a, hand=hand)  # (N, 17, 3, 3)
        world = np.empty((a.shape[0], len(names), 3, 3))
        pos = np.empty((a.shape[0], len(names), 3))
        world[:, 0], pos[:, 0] = rest[0], p0[0]
        for k in range(1, len(names)):  # parents come first
            back = world[:, parents[k]] @ rest[parents[k]].T  # parent's turn from its T-pose
            world[:, k] = bone_rot[:, bones[k]] if bones[k] >= 0 else back @ rest[k]  # Tip: rigid
            pos[:, k] = pos[:, parents[k]] + back @ (p0[k] - p0[parents[k]])
        both = np.concatenate([pos, _matrix_to_quat(world)], axis=-1)
        dynamic.update({n: both[:, k] for k, n in enumerate(names) if k > 0})
    if a.shape[0] == 0:
        return []
    # (N, 1 + 7 x moving joints): the timestamp, then each joint's position and rotation
    values = np.concatenate([stamps[:, None], *(dynamic[n] for n in _moving())], axis=1)
    return [_frame_template(actor, bool(has_gloves), float(fps)) % row for row in _floats(values)]


def _floats(values: np.ndarray) -> list[tuple[str, ...]]:
    """Return repr() of each float of a 2-D array, row by row: the text json.dumps writes.

    orjson writes the same shortest round-trip digits as repr in one C call (5x faster than
    repr per float); only below 1e-4 (and from 1e16) does repr switch to an exponent, so those
    few are written by repr itself.
    """
    text = orjson.dumps(values, option=orjson.OPT_SERIALIZE_NUMPY).decode()
    rows = [row.split(",") for row in text[2:-2].split("],[")]
    mag = np.abs(values)
    for i, j in np.argwhere((mag < 1e-4) | (mag >= 1e16)).tolist():
        rows[i][j] = repr(float(values[i, j]))
    return [tuple(row) for row in rows]


def _compact(obj: object) -> str:
    """Return obj as compact JSON (json.dumps without spaces)."""
    return json.dumps(obj, separators=(",", ":"))


_JOINT = '"{}":{{"position":{{"x":%s,"y":%s,"z":%s}},"rotation":{{"x":%s,"y":%s,"z":%s,"w":%s}}}}'


@cache
def _moving() -> tuple[str, ...]:
    """Return the joints encode_frames moves (both hands but the lower arms), in TPOSE order."""
    moving = set(_hand_joints("right")[0][1:] + _hand_joints("left")[0][1:])
    return tuple(n for n in TPOSE if n in moving)


@cache
def _tpose_pieces() -> dict[str, str]:
    """Return each T-pose joint serialised as `"name":{...}` (compact JSON)."""
    return {
        n: _compact({n: {"position": dict(zip("xyz", p, strict=True)),
                         "rotation": dict(zip("xyzw", q, strict=True))}})[1:-1]
        for n, (p, q) in TPOSE.items()
    }  # fmt: skip


@lru_cache(maxsize=64)
def _frame_template(actor: str, has_gloves: bool, fps: float) -> str:
    """Return a frame's compact JSON as a %-template of the timestamp then 7 values per moving
    joint (position x y z, rotation x y z w; the joints in TPOSE order), each a %s of its text.

    Filled with _floats' texts, the frame is what json.dumps(separators=(",", ":")) writes for
    its document; the constant parts (actor, meta, the T-pose joints) are serialised once here,
    their % escaped.
    """
    meta = {"hasGloves": has_gloves, "hasLeftGlove": has_gloves, "hasRightGlove": has_gloves,
            "hasBody": True, "hasFace": False}  # fmt: skip
    actor_head = _compact({"name": actor, "color": _TPOSE_ACTOR["color"], "meta": meta,
                           "dimensions": _TPOSE_ACTOR["dimensions"]})  # fmt: skip
    moving, fixed = set(_moving()), _tpose_pieces()
    body = ",".join(_JOINT.format(n) if n in moving else fixed[n].replace("%", "%%") for n in TPOSE)
    head = f'{{"version":3.0,"timecode":0.0,"fps":{_compact(fps)},"scene":{{"timestamp":'
    tail = f',"props":[],"actors":[{actor_head[:-1].replace("%", "%%")},"body":{{'
    return f"{head}%s{tail}{body}}}}}]}}}}"


def encode_frame(
    angles_deg: np.ndarray,
    *,
    timestamp_s: float,
    actor: str = "glove",
    has_gloves: bool = True,
    fps: float = 100.0,
) -> str:
    """Return one Rokoko Studio live JSON v3 frame showing the (24,) Shadow angles (degrees)."""
    a = np.asarray(angles_deg, dtype=np.float64)
    if a.shape != (len(SHADOW_JOINTS),):
        raise GloveError(f"encode_frame expects 24 angles in degrees, got shape {a.shape}")
    return encode_frames(
        a[None], timestamps_s=np.array([timestamp_s]), actor=actor, has_gloves=has_gloves, fps=fps
    )[0]
