"""Minimum-jerk sub-movements: the profile's known properties and superposition."""

from __future__ import annotations

import numpy as np

from stages.sim.motion import SmoothNoise, Submovements, min_jerk, min_jerk_velocity


def test_min_jerk_profile_endpoints_symmetry_and_peak() -> None:
    tau = np.linspace(0, 1, 1001)
    s = min_jerk(tau)
    v = min_jerk_velocity(tau)
    assert s[0] == 0.0 and s[-1] == 1.0 and abs(s[500] - 0.5) < 1e-12
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-12)  # point symmetric about the middle
    np.testing.assert_allclose(v, v[::-1], atol=1e-9)  # bell-shaped speed
    assert int(np.argmax(v)) == 500 and abs(v.max() - 1.875) < 1e-12
    acc = np.gradient(v, tau)
    assert abs(v[0]) < 1e-12 and abs(acc[0]) < 0.05 and abs(acc[-1]) < 0.05
    assert np.all(np.diff(s) >= 0) and min_jerk(np.array([-1.0, 2.0])).tolist() == [0.0, 1.0]


def test_submovements_superpose_and_velocity_matches_derivative() -> None:
    m = Submovements(start=np.array([0.0, 1.0]))
    m.add(0.5, 1.0, np.array([0.4, 0.0]))
    m.add(1.2, 0.4, np.array([-0.1, 0.2]))  # a correction starting before the first ends
    t = np.linspace(0.0, 2.5, 2501)
    x = m.at(t)
    np.testing.assert_allclose(x[0], [0.0, 1.0])
    np.testing.assert_allclose(x[-1], [0.3, 1.2], atol=1e-12)
    np.testing.assert_allclose(m.goal(), [0.3, 1.2])
    np.testing.assert_allclose(m.goal(until=1.0), [0.4, 1.0])
    num = np.gradient(x, t, axis=0)
    np.testing.assert_allclose(m.velocity(t)[5:-5], num[5:-5], atol=2e-3)
    # straight line while only the first sub-movement acts; peak speed 1.875 D / T at its middle
    v = np.linalg.norm(m.velocity(t[t < 1.2]), axis=1)
    assert abs(t[np.argmax(v)] - 1.0) < 2e-3 and abs(v.max() - 1.875 * 0.4) < 1e-3


def test_smooth_noise_is_seeded_and_smooth() -> None:
    a = SmoothNoise(np.random.default_rng(3), 10.0, 2.0, knot_s=0.5, dim=2)
    b = SmoothNoise(np.random.default_rng(3), 10.0, 2.0, knot_s=0.5, dim=2)
    t = np.linspace(0, 10, 1001)
    np.testing.assert_array_equal(a.at(t), b.at(t))
    assert 0.5 < a.at(t).std() < 4.0
    assert np.abs(np.diff(a.at(t), axis=0)).max() < 0.3  # no jumps between 10 ms samples
