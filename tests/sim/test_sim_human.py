"""Participants: the head-gaze law, reach end points, head pose in the camera frame."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core.geometry import head_angles
from stages.sim import human, layout
from stages.sim.render import look_at


def test_head_turn_is_k_times_the_excess_over_the_dead_zone() -> None:
    g = np.array([-40.0, -10.0, 0.0, 5.0, 10.0, 25.0])
    np.testing.assert_allclose(human.head_turn(g, 0.5, 10.0), [-15.0, 0.0, 0.0, 0.0, 0.0, 7.5])
    assert human.head_turn(30.0, 0.2, 6.0) == pytest.approx(4.8)


def test_participants_are_drawn_within_the_design_ranges() -> None:
    for i in range(20):
        p = human.draw_participant(np.random.default_rng(i), i)
        assert 0.2 <= p.head_gain <= 0.8 and 6.0 <= p.deadzone_deg <= 20.0
        assert 0.8 <= p.reach_mean_s <= 1.4


def test_end_point_is_1_to_2_cm_from_tool0_on_the_participant_side() -> None:
    rng = np.random.default_rng(0)
    tool0, shoulder = np.array([0.5, 0.1, 0.3]), np.array([0.93, 0.17, 0.3])
    for _ in range(200):
        e = human.end_point(rng, tool0, shoulder)
        assert 0.01 <= np.linalg.norm(e - tool0) <= 0.02
        assert (e - tool0) @ (shoulder - tool0) > 0


def test_gaze_angles_signs() -> None:
    eye = np.array([1.0, 0.0, 0.5])
    assert human.gaze_angles(eye, np.array([0.5, 0.0, 0.5])) == pytest.approx((0.0, 0.0))
    yaw, pitch = human.gaze_angles(eye, np.array([0.5, -0.5, 0.0]))
    assert yaw == pytest.approx(45.0) and pitch == pytest.approx(-35.26, abs=0.01)


def test_head_yaw_turn_reads_as_camera_yaw_for_a_camera_in_front() -> None:
    p = human.draw_participant(np.random.default_rng(1), 1)
    p = human.Participant(**{**p.__dict__, "neutral_deg": (0.0, 0.0, 0.0)})
    head = human.face_origin(p, human.face_rotation(p, np.zeros(3)))[0]
    cam_r = look_at(head + np.array([-0.7, 0.0, 0.0]), head)
    turns = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, -15.0, 0.0]])
    ang = human.camera_head_angles(cam_r.T, human.face_rotation(p, turns))
    np.testing.assert_allclose(ang[0], 0.0, atol=1e-9)  # facing the camera: frontal
    assert abs(abs(ang[1, 2]) - 20.0) < 1e-6 and abs(ang[1, 1]) < 1e-6  # pure yaw
    assert abs(abs(ang[2, 1]) - 15.0) < 1e-6 and abs(ang[2, 2]) < 1e-6  # pure pitch
    assert ang[2, 1] > 0  # looking down reads as positive pitch (face turned down)
    r = human.face_rotation(p, turns[1:2])[0]
    assert head_angles(cam_r.T @ r @ np.diag([1.0, -1.0, -1.0]))[2] == pytest.approx(ang[1, 2])


def test_cameras_see_their_subjects() -> None:
    p = human.draw_participant(np.random.default_rng(2), 2)
    fc, hc = layout.face_camera(), layout.hand_camera()
    face = fc.to_camera(human.face_origin(p, human.face_rotation(p, np.zeros(3))))
    uv = fc.project(face)[0]
    assert 0.55 < face[0, 2] < 0.8 and 100 < uv[0] < 540 and 80 < uv[1] < 400
    rest = hc.to_camera(p.rest[None])
    assert 0.3 < np.linalg.norm(rest) < 1.0
