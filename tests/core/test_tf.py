"""core.tf: chains through frames either way, loops, bad quaternions, /tf over time."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core import geometry
from stages.core import tf as tfm
from stages.io.records import Transform

# truth: base_link -> table -> camera_mount -> camera_optical, each hop a known rigid motion
R1, T1 = geometry.rz(30.0), np.array([0.5, -0.2, 0.0])  # table in base_link
R2, T2 = geometry.rx(-20.0) @ geometry.rz(90.0), np.array([0.1, 0.3, 0.7])  # mount in table
R3, T3 = geometry.ry(5.0) @ geometry.rx(-90.0), np.array([0.0, 0.02, 0.05])  # optical in mount
HOPS = [geometry.transform(r, t) for r, t in ((R1, T1), (R2, T2), (R3, T3))]
TRUTH = HOPS[0] @ HOPS[1] @ HOPS[2]  # T_base_optical


def _tr(parent: str, child: str, m: np.ndarray, stamp: int = 0) -> Transform:
    q = geometry.matrix_to_quat(m[:3, :3])
    t = m[:3, 3]
    return Transform(stamp, parent, child, (t[0], t[1], t[2]), (q[0], q[1], q[2], q[3]))


def _chain(reverse: tuple[bool, bool, bool] = (False, False, False)) -> list[Transform]:
    """The three hops, each published as child-in-parent or (reverse) parent-in-child."""
    names = ["base_link", "table", "camera_mount", "camera_optical"]
    out = []
    for i, (m, rev) in enumerate(zip(HOPS, reverse, strict=True)):
        a, b = names[i], names[i + 1]
        out.append(_tr(b, a, np.linalg.inv(m)) if rev else _tr(a, b, m))
    return out


@pytest.mark.parametrize("reverse", [(False, False, False), (True, False, True), (True,) * 3])
def test_three_hops_either_direction(reverse: tuple[bool, bool, bool]) -> None:
    trs = _chain(reverse)[::-1]  # order of publication does not matter
    got = tfm.frame_pose(trs, "base_link", "camera_optical")
    assert got is not None
    np.testing.assert_allclose(got, TRUTH, atol=1e-12)
    back = tfm.frame_pose(trs, "camera_optical", "base_link")
    assert back is not None
    np.testing.assert_allclose(back, np.linalg.inv(TRUTH), atol=1e-12)
    mid = tfm.frame_pose(trs, "table", "camera_optical")
    assert mid is not None
    np.testing.assert_allclose(mid, HOPS[1] @ HOPS[2], atol=1e-12)


def test_missing_frame_and_frames_of() -> None:
    trs = _chain()[:2]
    assert tfm.frame_pose(trs, "base_link", "camera_optical") is None
    assert tfm.frame_pose(trs, "base_link", "nowhere") is None
    assert tfm.frames_of(trs) == ["base_link", "camera_mount", "table"]
    np.testing.assert_array_equal(tfm.frame_pose(trs, "table", "table"), np.eye(4))


def test_consistent_loop_is_accepted() -> None:
    trs = [*_chain(), _tr("base_link", "camera_optical", TRUTH)]  # redundant, agrees
    got = tfm.frame_pose(trs, "base_link", "camera_optical")
    assert got is not None
    np.testing.assert_allclose(got, TRUTH, atol=1e-9)


def test_inconsistent_loop_is_an_error_and_does_not_hang() -> None:
    off = TRUTH.copy()
    off[0, 3] += 0.05  # a second calibration 50 mm away
    trs = [*_chain(), _tr("camera_optical", "base_link", np.linalg.inv(off))]
    with pytest.raises(tfm.LoopError, match=r"loop that disagrees: .* by 50\.0 mm"):
        tfm.frame_pose(trs, "base_link", "camera_optical")


def test_a_pair_published_twice_keeps_the_latest() -> None:
    old = _tr("base_link", "table", geometry.transform(np.eye(3), np.array([9.0, 9.0, 9.0])))
    trs = [old, *_chain()]  # the later base_link -> table replaces the old one
    got = tfm.frame_pose(trs, "base_link", "camera_optical")
    assert got is not None
    np.testing.assert_allclose(got, TRUTH, atol=1e-12)
    # the same pair published the other way round later: a 2-cycle, the latest wins
    rev = _tr("table", "base_link", np.linalg.inv(HOPS[0]))
    got = tfm.frame_pose([old, *_chain()[1:], rev], "base_link", "camera_optical")
    assert got is not None
    np.testing.assert_allclose(got, TRUTH, atol=1e-12)


def test_zero_quaternion_on_the_chain_is_an_error_elsewhere_ignored() -> None:
    bad = _chain()
    bad[1] = bad[1]._replace(rotation=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(tfm.NotFiniteError, match="table -> camera_mount has a quaternion of zero"):
        tfm.frame_pose(bad, "base_link", "camera_optical")
    other = Transform(0, "base_link", "camera_a_optical", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    got = tfm.frame_pose([*_chain(), other], "base_link", "camera_optical")
    assert got is not None
    np.testing.assert_allclose(got, TRUTH, atol=1e-12)


def test_extrinsics_matrix() -> None:
    q = geometry.matrix_to_quat(TRUTH[:3, :3])
    e = tfm.Extrinsics(tuple(TRUTH[:3, 3]), tuple(2.0 * q))  # not unit: normalised
    np.testing.assert_allclose(e.matrix(), TRUTH, atol=1e-12)
    with pytest.raises(tfm.NotFiniteError, match="zero norm"):
        tfm.Extrinsics((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)).matrix()
    with pytest.raises(tfm.TransformError, match=r"translation: \[x, y, z\]"):
        tfm.Extrinsics((0.0, 0.0), (0.0, 0.0, 0.0, 1.0)).matrix()


S = 1_000_000_000


def test_buffer_takes_the_latest_at_or_before_each_time() -> None:
    """base_link -> table static; table -> camera_mount on /tf, moving along x; mount -> optical."""
    hops = _chain()
    buf = tfm.TfBuffer([hops[0], hops[2]])
    for i in range(5):  # the mount moves 0.1 m along table x per second, published at 1 Hz
        m = HOPS[1].copy()
        m[0, 3] += 0.1 * i
        buf.add([_tr("table", "camera_mount", m, stamp=10 * S + i * S)])
    times = np.array([9 * S, 10 * S, 10 * S + S // 2, 12 * S, 99 * S], dtype=np.int64)
    got = buf.track("base_link", "camera_optical", times)
    assert np.isnan(got[0]).all()  # before the first /tf transform: no pose
    for j, step in ((1, 0), (2, 0), (3, 2), (4, 4)):
        m = HOPS[1].copy()
        m[0, 3] += 0.1 * step
        np.testing.assert_allclose(got[j], HOPS[0] @ m @ HOPS[2], atol=1e-12)
    assert len(buf) == 5
    assert buf.frames() == ["base_link", "camera_mount", "camera_optical", "table"]


def test_static_camera_on_tf_equals_the_static_case() -> None:
    buf = tfm.TfBuffer()
    for i in range(3):
        buf.add(_chain(), [i * S] * 3)
    got = buf.track("base_link", "camera_optical", np.arange(0, 3 * S, S // 4))
    np.testing.assert_allclose(got, np.broadcast_to(TRUTH, got.shape), atol=1e-12)
    pose = tfm.CameraPose("tf", None, buf, "base_link", "camera_optical")
    fixed = tfm.CameraPose("tf_static", TRUTH, None, "base_link", "camera_optical")
    assert pose.describe(2 * S) == pose.describe() == fixed.describe() | {"source": "tf"}
    np.testing.assert_allclose(pose.at(np.array([S])), fixed.at(np.array([S])), atol=1e-12)


def test_busy_tf_of_a_moving_arm_beside_a_camera_chain() -> None:
    """A robot's links at 500 Hz on /tf beside the camera chain, re-published with them.

    The camera's pose is the static truth at every frame; a late, earlier-stamped copy too.
    """
    buf = tfm.TfBuffer()
    for i in range(2000):
        t = 5 * S + i * 2_000_000
        arm = [
            _tr(f"link{j}", f"link{j + 1}", geometry.transform(geometry.rz(0.1 * i), np.ones(3)), t)
            for j in range(6)
        ]
        buf.add([_tr("base_link", "link0", np.eye(4), t), *arm, *_chain()], [t] * 10)
    buf.add(_chain(), [4 * S] * 3)  # late arrival, earlier stamp, same values: still holds then
    times = np.arange(4 * S, 9 * S, 33_333_333)
    got = buf.track("base_link", "camera_optical", times)
    np.testing.assert_allclose(got, np.broadcast_to(TRUTH, got.shape), atol=1e-12)
    tip = buf.track("base_link", "link6", np.array([5 * S + 10 * 2_000_000]))[0]
    np.testing.assert_allclose(tip[:3, :3], geometry.rz(6.0), atol=1e-9)  # 6 links x 1 deg


def test_an_inconsistent_loop_on_tf_is_an_error() -> None:
    off = TRUTH.copy()
    off[2, 3] += 0.01
    buf = tfm.TfBuffer(_chain())
    buf.add([_tr("base_link", "camera_optical", off, S)])
    before = buf.track("base_link", "camera_optical", np.array([0]))[0]  # the loop not yet closed
    np.testing.assert_allclose(before, TRUTH, atol=1e-12)
    with pytest.raises(tfm.LoopError, match=r"by 10\.0 mm"):
        buf.track("base_link", "camera_optical", np.array([2 * S]))
