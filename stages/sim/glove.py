"""The hand inside the Rokoko glove: the report's five poses as Shadow joint angles (degrees).

Poses (report section 4.1), each starting and ending with the open, neutral hand:
1 close and open the hand without the thumb; 2 make a fist with the thumb laid on the fingers,
then open; 3 bend the fingers one by one from the little finger to the thumb, then straighten
them from the thumb to the little finger; 4 close the fingers while flexing the wrist, then
straighten them while extending the wrist; 5 close the hand, then extend thumb, index and middle
finger. Angles follow SHADOW_JOINTS (report Table 2 order) and stay inside Table 2's ranges.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from stages.kinematics.rokoko import SHADOW_JOINTS, SHADOW_RANGES_DEG
from stages.sim.motion import SmoothNoise, Submovements

POSES = 5
_IDX = {n: i for i, n in enumerate(SHADOW_JOINTS)}
LOW = np.array([SHADOW_RANGES_DEG[n][0] for n in SHADOW_JOINTS], dtype=np.float64)
HIGH = np.array([SHADOW_RANGES_DEG[n][1] for n in SHADOW_JOINTS], dtype=np.float64)
FINGERS = ("FF", "MF", "RF", "LF")


def _vec(values: Mapping[str, float]) -> np.ndarray:
    out = np.zeros(len(SHADOW_JOINTS))
    for k, v in values.items():
        out[_IDX[k]] = v
    return out


OPEN = _vec(
    {
        "FF1": 3,
        "MF1": 3,
        "RF1": 4,
        "LF1": 4,
        "FF2": 5,
        "MF2": 6,
        "RF2": 6,
        "LF2": 7,
        "FF3": 4,
        "MF3": 5,
        "RF3": 6,
        "LF3": 8,
        "FF4": -3,
        "MF4": 2,
        "RF4": -5,
        "LF4": -10,
        "TH1": 5,
        "TH2": 8,
        "TH3": -8,
        "TH4": 15,
        "TH5": -20,
    }
)
# flexion (change from OPEN) of each finger when the hand closes
_CLOSE = {
    "FF": {"FF1": 60, "FF2": 92, "FF3": 68, "FF4": 2},
    "MF": {"MF1": 66, "MF2": 98, "MF3": 74, "MF4": 3},
    "RF": {"RF1": 62, "RF2": 94, "RF3": 78, "RF4": -3},
    "LF": {"LF1": 55, "LF2": 86, "LF3": 80, "LF4": -6},
    "TH": {"TH1": 34, "TH2": 50, "TH3": -36, "TH4": 40, "TH5": -45},
}


def _close(parts: tuple[str, ...], scale: float) -> np.ndarray:
    out = np.zeros(len(SHADOW_JOINTS))
    for p in parts:
        out += _vec(_CLOSE[p]) * scale
    return out


def _wrist(wr1: float) -> np.ndarray:
    return _vec({"WR1": wr1})


def add_pose(
    sub: Submovements, rng: np.random.Generator, pose: int, t0: float, scale: float
) -> float:
    """Add one repetition of `pose` (1..5) starting at t0 s; return the time it ends."""

    def dur() -> float:
        return float(rng.uniform(0.45, 0.75))

    def hold() -> float:
        return float(rng.uniform(0.2, 0.45))

    s = scale * float(rng.uniform(0.94, 1.06))
    t = t0
    if pose in (1, 2):
        parts = FINGERS if pose == 1 else (*FINGERS, "TH")
        d = dur()
        sub.add(t, d, _close(FINGERS, s))
        if pose == 2:
            sub.add(t + 0.15, d, _close(("TH",), s))
        t += d + 0.15 + hold()
        d = dur()
        sub.add(t, d, -_close(parts, s))
        return t + d + 0.15
    if pose == 3:
        order = ("LF", "RF", "MF", "FF", "TH")
        for k, part in enumerate(order):
            sub.add(t + k * rng.uniform(0.25, 0.35), 0.45, _close((part,), s))
        t += 4 * 0.35 + 0.45 + hold()
        for k, part in enumerate(reversed(order)):
            sub.add(t + k * rng.uniform(0.25, 0.35), 0.45, -_close((part,), s))
        return t + 4 * 0.35 + 0.45
    if pose == 4:
        flex, ext = float(rng.uniform(45, 60)), -float(rng.uniform(35, 50))
        d = dur()
        sub.add(t, d, _close(FINGERS, s) + _wrist(flex))
        t += d + hold()
        d = dur()
        sub.add(t, d, -_close(FINGERS, s) + _wrist(ext - flex))
        t += d + hold()
        d = dur()
        sub.add(t, d, _wrist(-ext))
        return t + d
    if pose == 5:
        d = dur()
        sub.add(t, d, _close((*FINGERS, "TH"), s))
        t += d + hold()
        d = dur()
        sub.add(t, d, -_close(("TH", "FF", "MF"), s))
        t += d + hold()
        d = dur()
        sub.add(t, d, -_close(("RF", "LF"), s))
        return t + d
    raise ValueError(f"pose must be 1..{POSES}, got {pose}")


def add_reach_shaping(
    sub: Submovements, rng: np.random.Generator, onset: float, duration: float, release: float
) -> None:
    """Open the hand early in a reach, curl the fingers slightly at contact, relax at `release`."""
    aperture = -0.15 * _close(FINGERS, 1.0)
    sub.add(onset, 0.45 * duration, aperture)
    curl = _close(FINGERS, float(rng.uniform(0.15, 0.3))) + _close(("TH",), 0.2)
    sub.add(onset + 0.55 * duration, 0.5 * duration, curl - aperture)
    sub.add(release, float(rng.uniform(0.5, 0.8)), -curl)


class GloveSignal:
    """Shadow angles over time: sub-movements + natural variation, clipped to Table 2."""

    def __init__(self, sub: Submovements, rng: np.random.Generator, t_end: float) -> None:
        self.sub = sub
        sigma = np.full(len(SHADOW_JOINTS), 1.5)
        sigma[_IDX["WR1"]] = sigma[_IDX["WR2"]] = 2.5
        sigma[_IDX["LF5"]] = 0.0
        self.noise = SmoothNoise(rng, t_end, sigma, knot_s=0.3, dim=len(SHADOW_JOINTS))

    def at(self, t: np.ndarray) -> np.ndarray:
        """Return (N, 24) angles in degrees at times t (N,) seconds."""
        return np.clip(self.sub.at(t) + self.noise.at(t), LOW, HIGH)
