"""Recording faults and image effects of the lab preset: drops, jitter, gaps, light, occluders.

Pure functions of a numpy Generator and times (float seconds from the session start) or pixels,
so each stream draws them from its own generator and stays deterministic.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stages.sim.motion import SmoothNoise, Submovements

NS = 1_000_000_000
OCCLUDER_BGR = (176, 180, 184)  # a light-grey arm link (the UR5's housing)
OCCLUDER_EDGE_BGR = (110, 112, 116)


def drop_mask(rng: np.random.Generator, n: int, fraction: float, burst: float) -> np.ndarray:
    """Return (n,) bool: runs of dropped frames (mean length `burst`) covering ~fraction of n."""
    out = np.zeros(n, dtype=bool)
    want = round(fraction * n)
    for _ in range(10 * n + 10):
        if int(out.sum()) >= want:
            break
        length = int(rng.geometric(1.0 / burst))
        i = int(rng.integers(0, max(n, 1)))
        out[i : i + min(length, want - int(out.sum()))] = True
    return out


def jitter_ns(rng: np.random.Generator, n: int, sigma_ms: float) -> np.ndarray:
    """Return (n,) int64 Gaussian jitter, sigma_ms 1 sigma, clipped at 3 sigma, in ns."""
    if sigma_ms <= 0:
        return np.zeros(n, dtype=np.int64)
    j = np.clip(rng.standard_normal(n), -3.0, 3.0) * sigma_ms * 1e6
    return np.round(j).astype(np.int64)


def gap_mask(
    rng: np.random.Generator, t: np.ndarray, per_min: float, gap_s: tuple[float, float]
) -> np.ndarray:
    """Return (N,) bool: samples at times t inside gaps (Poisson, per_min per minute)."""
    out = np.zeros(t.size, dtype=bool)
    if t.size == 0:
        return out
    span = float(t[-1] - t[0])
    n = int(rng.poisson(per_min * span / 60.0))
    for start, length in zip(rng.uniform(t[0], t[-1], n), rng.uniform(*gap_s, n), strict=True):
        out |= (t >= start) & (t < start + length)
    return out


class Lighting:
    """Room light over time: slow gain and black-level drift, switched steps, mains flicker.

    The gain a frame sees is the light integrated over its exposure: flicker at 2 x mains_hz
    with depth m is attenuated by sinc(2 mains_hz exposure) and aliased by the frame rate
    (100 Hz at 30 fps beats at 10 Hz).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        t_end: float,
        *,
        drift: float,
        offset: float,
        steps_per_min: float,
        step: float,
        flicker_depth: float,
        mains_hz: float,
        exposure_s: float,
    ) -> None:
        self._gain = SmoothNoise(rng, t_end, drift, knot_s=4.0)
        self._offset = SmoothNoise(rng, t_end, offset, knot_s=6.0)
        self._steps = Submovements(start=np.zeros(1))
        level = 0.0
        for at in np.sort(rng.uniform(0.0, t_end, int(rng.poisson(steps_per_min * t_end / 60)))):
            new = float(rng.choice([-1.0, 0.0])) * step  # dimmer, or back to full
            self._steps.add(float(at), float(rng.uniform(0.05, 0.3)), np.array([new - level]))
            level = new
        w = 2 * math.pi * 2 * mains_hz
        self._flicker = flicker_depth * float(np.sinc(2 * mains_hz * exposure_s))
        self._w = w
        self._phase = float(rng.uniform(0, 2 * math.pi))

    def gain(self, t: np.ndarray) -> np.ndarray:
        """Return the illumination gain (N,) at capture times t (N,) s (1 = as rendered)."""
        t = np.asarray(t, dtype=np.float64)
        g = 1.0 + self._gain.at(t)[:, 0] + self._steps.at(t)[:, 0]
        g = g * (1.0 + self._flicker * np.cos(self._w * t + self._phase))
        return np.asarray(np.clip(g, 0.2, 2.0))

    def offset(self, t: np.ndarray) -> np.ndarray:
        """Return the black-level offset (N,) grey levels at times t (N,) s."""
        return np.asarray(self._offset.at(np.asarray(t, dtype=np.float64))[:, 0])


def band(
    centre: np.ndarray, angle: float, half_width: float, phase: float, reach: float
) -> np.ndarray:
    """Return a band's 4 corners (px): along `angle`, swept across `centre` as phase goes 0..1.

    At phase 0.5 the band's axis passes through centre; at 0 and 1 it lies `reach` px off it.
    """
    d = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-d[1], d[0]])
    c = np.asarray(centre, dtype=np.float64) + n * (2 * phase - 1) * reach
    length = 4 * reach + 2 * half_width
    return np.array(
        [
            c - d * length - n * half_width,
            c + d * length - n * half_width,
            c + d * length + n * half_width,
            c - d * length + n * half_width,
        ]
    )


def covered(quad: np.ndarray, poly: np.ndarray, ss: int = 4) -> float:
    """Return the share of convex quad (4, 2) px that convex poly (K, 2) px covers."""
    lo = np.floor(quad.min(0)) - 1
    size = (np.ceil(quad.max(0)) - lo + 2).astype(int) * ss
    if size.min() <= 0 or size.max() > 4096:
        return 0.0
    a = np.zeros((size[1], size[0]), dtype=np.uint8)
    b = np.zeros_like(a)
    cv2.fillConvexPoly(a, np.round((quad - lo) * ss * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    cv2.fillConvexPoly(b, np.round((poly - lo) * ss * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    area = int(a.sum())
    return float((a & b).sum() / area) if area else 0.0


def draw_band(frame: np.ndarray, poly: np.ndarray) -> None:
    """Draw the occluder band (an arm link) into frame in place, with darker edges."""
    pts = np.round(poly * 16).astype(np.int32)
    cv2.fillConvexPoly(frame, pts, OCCLUDER_BGR, cv2.LINE_AA, 4)
    for a, b in ((0, 1), (2, 3)):
        cv2.line(frame, tuple(pts[a]), tuple(pts[b]), OCCLUDER_EDGE_BGR, 2, cv2.LINE_AA, 4)
