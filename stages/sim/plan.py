"""Session timelines: what the robot, the head, the hand and the glove do, and when.

A reaching trial: the robot carries tool0 to a new target while the hand returns to rest; a
short wait; the /trial "start" cue; after a reaction time the head turns toward tool0 and,
100 to 300 ms later, the hand reaches (minimum jerk, 0.8 to 1.4 s) to 1 to 2 cm from tool0,
sometimes with a corrective sub-movement; a hold; the "end" event; head and hand go back.
In a few trials the robot moves during the reach and the hand follows it with a correction.
A poses session: the glove performs each pose's repetitions with rests in between.
Times are float seconds from the session start.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stages.kinematics import ur5
from stages.sim import glove, human, robot
from stages.sim.human import Participant
from stages.sim.motion import SmoothNoise, Submovements


@dataclass(frozen=True)
class PlanParams:
    """The behaviour knobs of a session (from params.yaml `sample`)."""

    robot_moved_fraction: float
    corrective_fraction: float
    reach_min_s: float = 0.8
    reach_max_s: float = 1.4
    lead_min_s: float = 0.10
    lead_max_s: float = 0.30
    speed: float = 1.0  # the participant's reach durations are divided by this (lab preset)


@dataclass
class SessionPlan:
    """Everything that moves in one session, as functions of time, plus the trial table."""

    participant: Participant
    t_end: float
    trials: list[dict[str, Any]]
    glove: glove.GloveSignal
    robot: robot.RobotTrack | None = None
    hand: Submovements | None = None
    hand_noise: SmoothNoise | None = None
    tilt: Submovements | None = None
    tilt_noise: SmoothNoise | None = None
    head: Submovements | None = None
    head_noise: SmoothNoise | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def hand_position(self, t: np.ndarray) -> np.ndarray:
        """Return marker centre positions (N, 3) in base_link, metres."""
        assert self.hand is not None and self.hand_noise is not None
        return self.hand.at(t) + self.hand_noise.at(t)

    def hand_rotation(self, t: np.ndarray) -> np.ndarray:
        """Return R_base_marker (N, 3, 3)."""
        assert self.tilt is not None and self.tilt_noise is not None
        tilt = self.tilt.at(t) + self.tilt_noise.at(t)
        return human.hand_rotation(self.hand_position(t), self.participant.shoulder, tilt)

    def head_turn(self, t: np.ndarray) -> np.ndarray:
        """Return world head turns (N, 3): yaw, pitch up, roll in degrees."""
        assert self.head is not None and self.head_noise is not None
        return self.head.at(t) + self.head_noise.at(t)


def _eye(p: Participant) -> np.ndarray:
    r = human.face_rotation(p, np.zeros(3))
    return human.face_origin(p, r)[0] + r[0] @ np.array([0.0, 0.03, 0.0])


def plan_reach_session(
    rng: np.random.Generator, p: Participant, n_trials: int, pp: PlanParams
) -> SessionPlan:
    """Plan `n_trials` reaching trials for participant p."""
    track = robot.RobotTrack(ur5.Q_HOME)
    hand = Submovements(start=p.rest.copy())
    tilt = Submovements(start=np.zeros(3))
    head = Submovements(start=np.zeros(3))
    fingers = Submovements(start=glove.OPEN.copy())
    eye = _eye(p)
    trials: list[dict[str, Any]] = []
    target = None
    robot_onset = 0.4
    for i in range(1, n_trials + 1):
        target = robot.draw_target(rng, target, p)
        move_s = float(rng.uniform(0.9, 1.4))
        track.move_to(target, robot_onset, move_s)
        start = robot_onset + move_s + float(rng.uniform(0.1, 0.4))
        head_onset = start + float(rng.uniform(0.15, 0.30))
        lead = float(rng.uniform(pp.lead_min_s, pp.lead_max_s))
        onset = head_onset + lead
        dur = float(
            np.clip(rng.normal(p.reach_mean_s, 0.1) / pp.speed, pp.reach_min_s, pp.reach_max_s)
        )
        moved = bool(rng.random() < pp.robot_moved_fraction)
        corrective = moved or bool(rng.random() < pp.corrective_fraction)
        end = human.end_point(rng, target, p.shoulder)
        gaze = human.gaze_angles(eye, target)
        turn = human.head_turn(np.array(gaze), p.head_gain, p.deadzone_deg)
        roll = p.roll_per_yaw * turn[0]
        head_s = float(rng.uniform(0.45, 0.75))
        head.add(head_onset, head_s, np.array([turn[0], turn[1], roll]) - head.goal())
        reach_end = onset + dur
        label = target
        if moved:
            label = target
            while (
                np.linalg.norm(label - target) < 0.04
                or np.linalg.norm(label - p.shoulder) > p.reach_limit_m
                or not robot.robot_can_reach(label)
            ):
                label = target + rng.normal(0.0, 0.05, 3)
            rm_onset = onset + 0.25 * dur
            rm_s = float(rng.uniform(0.6, 0.8))
            track.move_to(label, rm_onset, rm_s)
            end2 = human.end_point(rng, label, p.shoulder)
            hand.add(onset, dur, end - hand.goal())
            c_onset = rm_onset + float(rng.uniform(0.2, 0.3))
            c_s = max(rm_onset + rm_s + 0.05 - c_onset, float(rng.uniform(0.35, 0.5)))
            hand.add(c_onset, c_s, end2 - end)
            gaze2 = human.gaze_angles(eye, label)
            turn2 = human.head_turn(np.array(gaze2), p.head_gain, p.deadzone_deg)
            head.add(
                rm_onset + 0.2,
                0.4,
                np.array([turn2[0], turn2[1], p.roll_per_yaw * turn2[0]]) - head.goal(),
            )
            reach_end = max(reach_end, c_onset + c_s)
            end, gaze, turn = end2, gaze2, turn2
        elif corrective:
            err = rng.normal(0.0, 1.0, 3)
            err *= rng.uniform(0.025, 0.05) / np.linalg.norm(err)
            hand.add(onset, dur, end + err - hand.goal())
            c_onset = onset + float(rng.uniform(0.75, 0.9)) * dur
            c_s = float(rng.uniform(0.25, 0.4))
            hand.add(c_onset, c_s, -err)
            reach_end = max(reach_end, c_onset + c_s)
        else:
            hand.add(onset, dur, end - hand.goal())
        twist = np.array([0.0, rng.uniform(0.2, 0.45), rng.uniform(-0.1, 0.1)])
        tilt.add(onset, dur, twist - tilt.goal())
        glove.add_reach_shaping(fingers, rng, onset, dur, reach_end + 0.1)
        t_end = reach_end + float(rng.uniform(0.25, 0.6))
        back = t_end + float(rng.uniform(0.05, 0.2))
        back_s = float(rng.uniform(0.8, 1.1))
        hand.add(back, back_s, p.rest + rng.normal(0.0, [0.01, 0.01, 0.0]) - hand.goal())
        tilt.add(back, back_s, -tilt.goal())
        head.add(
            t_end + float(rng.uniform(0.1, 0.3)),
            float(rng.uniform(0.6, 0.9)),
            rng.normal(0.0, [1.5, 1.0, 0.5]) - head.goal(),
        )
        trials.append(
            {
                "trial": i,
                "start_s": start,
                "end_s": t_end,
                "head_onset_s": head_onset,
                "onset_s": onset,
                "reach_s": dur,
                "reach_end_s": reach_end,
                "label": np.asarray(label, dtype=float),
                "end_point": end,
                "robot_moved": moved,
                "corrective": corrective,
                "gaze_yaw_deg": gaze[0],
                "gaze_pitch_deg": gaze[1],
                "head_yaw_deg": float(turn[0]),
                "head_pitch_deg": float(turn[1]),
            }
        )
        robot_onset = back + float(rng.uniform(0.25, 0.45))
        if rng.random() < 0.1:  # an occasional longer rest
            robot_onset += float(rng.uniform(1.0, 2.5))
    t_last = robot_onset + 0.5
    return SessionPlan(
        participant=p,
        t_end=t_last,
        trials=trials,
        glove=glove.GloveSignal(fingers, rng, t_last),
        robot=track,
        hand=hand,
        hand_noise=SmoothNoise(rng, t_last, 0.0004, knot_s=0.15, dim=3),
        tilt=tilt,
        tilt_noise=SmoothNoise(rng, t_last, 0.05, knot_s=0.5, dim=3),
        head=head,
        head_noise=SmoothNoise(rng, t_last, np.array([0.8, 0.6, 0.4]), knot_s=0.5, dim=3),
    )


def plan_pose_session(
    rng: np.random.Generator, p: Participant, poses: int, repetitions: int
) -> SessionPlan:
    """Plan `repetitions` of each of the first `poses` report poses for participant p."""
    fingers = Submovements(start=glove.OPEN.copy())
    scale = float(rng.uniform(0.85, 1.05))
    trials: list[dict[str, Any]] = []
    t = 1.0
    k = 0
    for pose in range(1, poses + 1):
        for rep in range(1, repetitions + 1):
            k += 1
            end = glove.add_pose(fingers, rng, pose, t, scale)
            trials.append(
                {
                    "trial": k,
                    "pose": pose,
                    "repetition": rep,
                    "start_s": t - 0.1,
                    "end_s": end + 0.1,
                }
            )
            t = end + float(rng.uniform(0.6, 1.0))
        t += float(rng.uniform(1.5, 2.5))
    t_last = t + 0.5
    return SessionPlan(
        participant=p, t_end=t_last, trials=trials, glove=glove.GloveSignal(fingers, rng, t_last)
    )
