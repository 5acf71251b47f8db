"""Session plans: reach timing and end points, head leading the hand, robot motion, poses."""

from __future__ import annotations

import numpy as np
import pytest

from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.sim import glove, human
from stages.sim.plan import PlanParams, plan_pose_session, plan_reach_session
from stages.sim.session import participant_of


@pytest.fixture(scope="module")
def reach_plan():  # type: ignore[no-untyped-def]
    p = participant_of(11, 1)
    return plan_reach_session(np.random.default_rng(4), p, 12, PlanParams(0.0, 0.25))


def test_reaches_end_1_to_2_cm_from_tool0(reach_plan) -> None:  # type: ignore[no-untyped-def]
    for tr in reach_plan.trials:
        t = np.array([tr["reach_end_s"]])
        tool0 = reach_plan.robot.tool0(t)[0]
        np.testing.assert_allclose(tool0, tr["label"], atol=1e-6)  # the robot is still there
        d = np.linalg.norm(reach_plan.hand_position(t)[0] - tool0)
        assert 0.009 < d < 0.021, (tr["trial"], d)
        assert 0.8 <= tr["reach_end_s"] - tr["onset_s"] <= 1.4 + 0.4  # + a correction
        assert 0.099 <= tr["onset_s"] - tr["head_onset_s"] <= 0.301  # head leads the hand
        assert tr["start_s"] < tr["head_onset_s"] < tr["reach_end_s"] < tr["end_s"]


def test_robot_is_still_during_reaches_and_moves_between(reach_plan) -> None:  # type: ignore[no-untyped-def]
    for a, b in zip(reach_plan.trials, reach_plan.trials[1:], strict=False):
        t = np.linspace(a["start_s"], a["end_s"], 50)
        assert np.ptp(reach_plan.robot.tool0(t), axis=0).max() < 1e-6
        assert np.linalg.norm(b["label"] - a["label"]) >= 0.12


def test_plain_reach_has_a_minimum_jerk_speed_profile(reach_plan) -> None:  # type: ignore[no-untyped-def]
    tr = next(x for x in reach_plan.trials if not x["corrective"])
    t = np.linspace(tr["onset_s"], tr["reach_end_s"], 401)
    v = np.linalg.norm(np.gradient(reach_plan.hand_position(t), t, axis=0), axis=1)
    dur = tr["reach_end_s"] - tr["onset_s"]
    assert abs(t[np.argmax(v)] - (tr["onset_s"] + dur / 2)) < 0.05 * dur  # bell centred
    dist = np.linalg.norm(reach_plan.hand.at(t[-1:]) - reach_plan.hand.at(t[:1]))
    assert v.max() == pytest.approx(1.875 * dist / dur, rel=0.05)
    assert v[0] < 0.05 * v.max() and v[-1] < 0.05 * v.max()


def test_head_turn_follows_the_gaze_law(reach_plan) -> None:  # type: ignore[no-untyped-def]
    p = reach_plan.participant
    for tr in reach_plan.trials:
        want = human.head_turn(
            np.array([tr["gaze_yaw_deg"], tr["gaze_pitch_deg"]]), p.head_gain, p.deadzone_deg
        )
        np.testing.assert_allclose([tr["head_yaw_deg"], tr["head_pitch_deg"]], want)
        got = reach_plan.head_turn(np.array([tr["reach_end_s"]]))[0, :2]
        np.testing.assert_allclose(got, want, atol=3.0)  # + head sway
        assert abs(want[0]) < abs(tr["gaze_yaw_deg"])  # only part of the gaze shift


def test_robot_moving_during_the_reach_is_followed_by_the_hand() -> None:
    p = participant_of(11, 2)
    plan = plan_reach_session(np.random.default_rng(5), p, 4, PlanParams(1.0, 0.0))
    for tr in plan.trials:
        assert tr["robot_moved"] and tr["corrective"]
        before = plan.robot.tool0(np.array([tr["onset_s"]]))[0]
        after = plan.robot.tool0(np.array([tr["reach_end_s"]]))[0]
        assert np.linalg.norm(after - before) > 0.035
        np.testing.assert_allclose(after, tr["label"], atol=1e-6)
        d = np.linalg.norm(plan.hand_position(np.array([tr["reach_end_s"]]))[0] - after)
        assert 0.009 < d < 0.021


def test_pose_sessions_stay_in_table_2_ranges_and_close_the_hand() -> None:
    plan = plan_pose_session(np.random.default_rng(6), participant_of(11, 1), 5, 2)
    assert [(t["pose"], t["repetition"]) for t in plan.trials] == [
        (p, r) for p in range(1, 6) for r in (1, 2)
    ]
    t = np.arange(0, plan.t_end, 0.01)
    a = plan.glove.at(t)
    assert np.all(a >= glove.LOW) and np.all(a <= glove.HIGH)
    ff2 = SHADOW_JOINTS.index("FF2")
    wr1 = SHADOW_JOINTS.index("WR1")
    for tr in plan.trials:
        seg = a[(t >= tr["start_s"]) & (t <= tr["end_s"])]
        assert seg[:, ff2].max() > 60 and seg[0, ff2] < 20 and seg[-1, ff2] < 25  # close and reopen
        if tr["pose"] == 4:
            assert seg[:, wr1].max() > 35 and seg[:, wr1].min() < -25  # wrist flexes and extends
