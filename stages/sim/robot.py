"""The UR5: tool0 targets, IK, minimum-jerk joint-space moves, joint states at 125 Hz.

Joint angles are radians in ur5.JOINT_NAMES order inside the simulator; JointState messages
list them in the fixed shuffled order JOINT_ORDER, so consumers must match joints by name.
"""

from __future__ import annotations

import numpy as np

from stages.kinematics import ur5
from stages.sim.human import Participant
from stages.sim.layout import TARGET_HIGH, TARGET_LOW
from stages.sim.motion import Submovements

# message order: a fixed permutation of ur5.JOINT_NAMES (indices into it)
JOINT_PERMUTATION = (2, 0, 5, 3, 1, 4)
JOINT_ORDER = tuple(ur5.JOINT_NAMES[i] for i in JOINT_PERMUTATION)


ROBOT_SHOULDER = np.array([0.0, 0.0, 0.089159])  # UR5 shoulder_lift axis height, base_link
ROBOT_REACH_M = 0.80  # keep targets inside the UR5's 0.85 m reach, away from singularities


def robot_can_reach(p: np.ndarray) -> bool:
    """Return whether tool0 can comfortably reach p (base_link, m)."""
    return bool(np.linalg.norm(np.asarray(p) - ROBOT_SHOULDER) < ROBOT_REACH_M)


def draw_target(
    rng: np.random.Generator, previous: np.ndarray | None, who: Participant
) -> np.ndarray:
    """Draw a tool0 target in the workspace box, >= 12 cm from the previous one, within reach."""
    for _ in range(1000):
        p = rng.uniform(TARGET_LOW, TARGET_HIGH)
        if previous is not None and np.linalg.norm(p - previous) < 0.12:
            continue
        if np.linalg.norm(p - who.shoulder) > who.reach_limit_m - 0.03:
            continue
        if np.linalg.norm(p - who.shoulder) < 0.25 or not robot_can_reach(p):
            continue
        return p
    raise RuntimeError("no reachable tool0 target found in 1000 draws")  # layout bug, not input


# IK starts tried after q_prev when its solution leaves the URDF limits or flips the elbow
_STARTS = tuple(
    ur5.Q_HOME + np.array(off)
    for off in (
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, -0.3, 0.5, -0.2, 0.0, 0.0),
        (0.0, 0.3, -0.5, 0.2, 0.0, 0.0),
        (0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
        (-0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, -0.6, 0.9, -0.3, 0.0, 0.0),
    )
)


def _near(q: np.ndarray, q_prev: np.ndarray) -> np.ndarray:
    """Return q unwrapped by whole turns to lie near q_prev (rad)."""
    return np.asarray(q_prev + (q - q_prev + np.pi) % (2 * np.pi) - np.pi)


def _inside(q: np.ndarray) -> bool:
    a = ur5.ur5()
    return bool(np.all((q >= a.lower) & (q <= a.upper)))


def solve(target: np.ndarray, q_prev: np.ndarray) -> np.ndarray:
    """Return IK joint angles for tool0 at `target` near q_prev, inside the URDF limits (rad).

    The solution from q_prev is kept when it lies inside the limits with the elbow on q_prev's
    side (the elbow joint is limited to [-pi, pi]: a move may not wrap it); else the first of
    _STARTS that gives one.
    """
    goal = np.asarray(target, dtype=np.float64)
    q = _near(ur5.ik(goal, q0=q_prev), q_prev)
    if _inside(q) and np.sign(q[2]) == np.sign(q_prev[2]):
        return q
    for start in _STARTS:
        c = _near(ur5.ik(goal, q0=start), q_prev)
        if not _inside(c):  # the elbow unwrapped past pi: take it as IK gave it
            c[2] = (c[2] + np.pi) % (2 * np.pi) - np.pi
        if _inside(c) and np.sign(c[2]) == np.sign(q_prev[2]):
            return c
    raise ur5.UnreachableError(f"no IK solution inside the joint limits for {goal.tolist()}")


class RobotTrack:
    """The arm's joint trajectory as minimum-jerk moves between IK solutions."""

    def __init__(self, q_start: np.ndarray) -> None:
        self.moves = Submovements(start=np.asarray(q_start, dtype=np.float64))

    def goal(self) -> np.ndarray:
        """Return the joint angles after every move so far."""
        return self.moves.goal()

    def move_to(self, target: np.ndarray, onset: float, duration: float) -> np.ndarray:
        """Move tool0 to `target` (base_link, m) from `onset` over `duration` s; return goal q."""
        q_prev = self.goal()
        q = solve(target, q_prev)
        self.moves.add(onset, duration, q - q_prev)
        return q

    def joints(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return positions (N, 6) rad and velocities (N, 6) rad/s at times t (N,) s."""
        return self.moves.at(t), self.moves.velocity(t)

    def tool0(self, t: np.ndarray) -> np.ndarray:
        """Return tool0 positions (N, 3) in base_link, metres, at times t (N,) s."""
        return ur5.fk(self.moves.at(t))
