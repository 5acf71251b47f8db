"""Marker position on simulated camera-b frames against the rendered truth (0.3 to 1.0 m)."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core import geometry
from stages.sim import render
from stages.vision import marker

N = 120


@pytest.fixture(scope="module")
def measured() -> dict[str, np.ndarray]:
    """Render N frames: distance 0.3-1.0 m, tilt up to 40 deg, motion blur 0-5 px any direction."""
    rng = np.random.default_rng(21)
    k = render.camera_matrix()
    det = marker.make_detector("DICT_4X4_50")
    dist, blur, err, raw_err, found = [], [], [], [], []
    for _ in range(N):
        z = rng.uniform(0.3, 1.0)
        t = np.array([rng.uniform(-0.25, 0.25) * z, rng.uniform(-0.18, 0.18) * z, z])
        r = (
            geometry.rz(rng.uniform(-180, 180))
            @ geometry.rx(180 + rng.uniform(-40, 40))
            @ geometry.ry(rng.uniform(-40, 40))
        )
        length, ang = rng.uniform(0, 5), rng.uniform(0, 2 * np.pi)
        img = render.marker_image(
            r,
            t,
            k=k,
            rng=rng,
            noise_sigma=2.0,
            blur_px=(length * np.cos(ang), length * np.sin(ang)),
        )
        m = marker.find_marker(det, img, 7, 0.05, k)
        plain = marker.find_marker(det, img, 7, 0.05, k, edge_refine=False)
        dist.append(z)
        blur.append(length)
        found.append(m is not None)
        err.append(np.linalg.norm(m.tvec - t) * 1000 if m else np.nan)
        raw_err.append(np.linalg.norm(plain.tvec - t) * 1000 if plain else np.nan)
    return {
        k_: np.array(v)
        for k_, v in {
            "dist": dist,
            "blur": blur,
            "err": err,
            "raw": raw_err,
            "found": found,
        }.items()
    }


def test_detection_rate_with_motion_blur(measured) -> None:
    found = measured["found"]
    print(f"\nmarker detected in {found.mean():.1%} of {N} frames (blur up to 5 px)")
    assert found.mean() >= 0.98


def test_3d_error_median_and_p95(measured) -> None:
    e = measured["err"][measured["found"]]
    raw = measured["raw"][np.isfinite(measured["raw"])]
    med, p95 = np.median(e), np.percentile(e, 95)
    far = measured["dist"][measured["found"]] > 0.7
    print(
        f"\nmarker 3D error: median {med:.2f} mm, p95 {p95:.2f} mm "
        f"(beyond 0.7 m: median {np.median(e[far]):.2f}, p95 {np.percentile(e[far], 95):.2f}); "
        f"cornerSubPix alone: median {np.median(raw):.2f}, p95 {np.percentile(raw, 95):.2f} mm"
    )
    assert med <= 5.0
    assert p95 <= 15.0
    # the edge refinement is what makes the bar: it must beat cornerSubPix alone
    assert np.percentile(e, 95) < np.percentile(raw, 95)
