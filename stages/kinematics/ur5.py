"""UR5 forward and inverse kinematics from example-robot-data's URDF, in the base_link frame.

Frames: the URDF has world -> base_link (identity) -> base (turned by -pi about z: the frame the
UR controller and the DH parameters use) and wrist_3_link -> tool0. Pinocchio's world (universe)
frame is the URDF root, which coincides with base_link; every position this module returns or
takes is the tool0 origin in base_link, in metres, the frame /tf_static uses for the cameras. A
point p in the DH base maps to base_link as Rz(pi) @ p = (-x, -y, z).

The model is built once per process (`model()`); a caller or worker that needs pinocchio's own
algorithms makes its own workspace with `model().createData()`. `fk` does not use pinocchio at run
time: it evaluates the same joint placements and axes, read out of the pinocchio model, vectorised
over configurations with numpy (tests check it against pinocchio and against the DH parameters).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stages.core.errors import ReachcastError

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
BASE_FRAME = "base_link"
TOOL_FRAME = "tool0"
# A configuration with the tool pointing down in front of the robot: the default IK start (rad).
Q_HOME = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])


class KinematicsError(ReachcastError):
    """Joint states that do not fit the UR5 model."""


class UnreachableError(KinematicsError):
    """IK found no configuration that puts tool0 at the target."""


class _Chain(NamedTuple):
    """The serial chain as plain arrays: per joint a fixed placement and a unit axis."""

    rotations: np.ndarray  # (6, 3, 3) joint placement in its parent joint frame
    translations: np.ndarray  # (6, 3) metres
    axes: np.ndarray  # (6, 3) joint axis in the joint frame
    tool: np.ndarray  # (3,) tool0 origin in the wrist_3 joint frame, metres
    base_rotation: np.ndarray  # (3, 3) world -> base_link rotation (identity for this URDF)
    base_translation: np.ndarray  # (3,)


@cache
def model() -> pin.Model:
    """Return the pinocchio UR5 model (built once; make a workspace with createData())."""
    import example_robot_data

    robot = example_robot_data.load("ur5")
    m = robot.model
    names = tuple(m.names[1:])
    if names != JOINT_NAMES:
        raise KinematicsError(f"{robot.urdf}: unexpected joints {names}, expected {JOINT_NAMES}")
    for frame in (BASE_FRAME, TOOL_FRAME):
        if not m.existFrame(frame):
            raise KinematicsError(f"{robot.urdf}: no frame '{frame}'")
    return m


def _axis(joint: pin.JointModel) -> np.ndarray:
    short = joint.shortname()
    fixed = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0)}
    fixed["JointModelRZ"] = (0.0, 0.0, 1.0)
    if short in fixed:
        return np.array(fixed[short])
    if short == "JointModelRevoluteUnaligned":
        return np.asarray(joint.axis, dtype=np.float64)
    raise KinematicsError(f"UR5 joint '{joint}' is not revolute ({short})")


@cache
def chain() -> _Chain:
    """Return the URDF chain read out of the pinocchio model, for vectorised FK."""
    m = model()
    rot = np.stack([m.jointPlacements[i].rotation for i in range(1, m.njoints)])
    tr = np.stack([m.jointPlacements[i].translation for i in range(1, m.njoints)])
    axes = np.stack([_axis(m.joints[i]) for i in range(1, m.njoints)])
    tool = m.frames[m.getFrameId(TOOL_FRAME)]
    if tool.parentJoint != m.njoints - 1:
        raise KinematicsError("tool0 is not attached to wrist_3_joint")
    base = m.frames[m.getFrameId(BASE_FRAME)].placement.inverse()  # world -> base_link
    return _Chain(rot, tr, axes, tool.placement.translation.copy(),
                  base.rotation.copy(), base.translation.copy())


def _rotate(
    axis: np.ndarray, c: np.ndarray, s: np.ndarray, v: list[np.ndarray]
) -> list[np.ndarray]:
    """Rotate vectors v (3 arrays) about a unit axis by the angle with cosine c and sine s."""
    x, y, z = v
    if axis[0] == 1.0:
        return [x, c * y - s * z, s * y + c * z]
    if axis[1] == 1.0:
        return [c * x + s * z, y, c * z - s * x]
    if axis[2] == 1.0:
        return [c * x - s * y, s * x + c * y, z]
    k = axis
    kv = k[0] * x + k[1] * y + k[2] * z
    cross = [k[1] * z - k[2] * y, k[2] * x - k[0] * z, k[0] * y - k[1] * x]
    return [v[i] * c + cross[i] * s + k[i] * kv * (1 - c) for i in range(3)]


def fk(q: np.ndarray) -> np.ndarray:
    """Return the tool0 position in base_link, metres: (N, 6) rad -> (N, 3), or (6,) -> (3,)."""
    qa = np.asarray(q, dtype=np.float64)
    single = qa.ndim == 1
    qa = np.atleast_2d(qa)
    if qa.shape[-1] != 6 or qa.ndim != 2:
        raise KinematicsError(f"fk expects (N, 6) joint angles, got shape {np.shape(q)}")
    ch = chain()
    c, s = np.cos(qa), np.sin(qa)
    n = qa.shape[0]
    # Walk from the tool back to the base: v <- M_i (R_i(q_i) v), so only vectors are rotated.
    v = [np.full(n, ch.tool[k]) for k in range(3)]
    for i in range(5, -1, -1):
        v = _rotate(ch.axes[i], c[:, i], s[:, i], v)
        r, t = ch.rotations[i], ch.translations[i]
        v = [r[k, 0] * v[0] + r[k, 1] * v[1] + r[k, 2] * v[2] + t[k] for k in range(3)]
    r, t = ch.base_rotation, ch.base_translation
    out = np.stack([r[k, 0] * v[0] + r[k, 1] * v[1] + r[k, 2] * v[2] + t[k] for k in range(3)], 1)
    return out[0] if single else out


def fk_pinocchio(q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
    """Return the tool0 position (3,) in base_link, metres, of one (6,) rad config, by pinocchio."""
    m = model()
    d = data if data is not None else m.createData()
    pin.framesForwardKinematics(m, d, np.asarray(q, dtype=np.float64))
    world = d.oMf[m.getFrameId(TOOL_FRAME)].translation
    ch = chain()
    return np.asarray(ch.base_rotation @ world + ch.base_translation)


def joint_vector(names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
    """Return UR5 joint angles (6,) rad in JOINT_NAMES order, matched by name; extras ignored."""
    if len(names) != len(positions):
        raise KinematicsError(
            f"JointState has {len(names)} names but {len(positions)} positions"
        )
    index = {n: i for i, n in enumerate(names)}
    missing = [j for j in JOINT_NAMES if j not in index]
    if missing:
        shown = ", ".join(names) or "none"
        raise KinematicsError(f"JointState lacks UR5 joint(s) {', '.join(missing)} (has: {shown})")
    return np.array([positions[index[j]] for j in JOINT_NAMES], dtype=np.float64)


def _wrap(q: np.ndarray) -> np.ndarray:
    return np.asarray((q + np.pi) % (2 * np.pi) - np.pi)


def ik(
    target: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    tol: float = 1e-7,
    max_iter: int = 300,
    damping: float = 1e-3,
) -> np.ndarray:
    """Return joint angles (6,) rad putting tool0 at `target` (3,) in base_link, metres.

    Position-only damped least squares with pinocchio's frame Jacobian, started from `q0` (default
    Q_HOME), then from a fixed list of other starts; deterministic. Angles are wrapped to [-pi, pi).
    Raise UnreachableError when no start converges to within `tol` metres.
    """
    m = model()
    d = m.createData()
    fid = m.getFrameId(TOOL_FRAME)
    ch = chain()
    # Target in pinocchio's world frame (identical to base_link for this URDF, kept explicit).
    goal = ch.base_rotation.T @ (np.asarray(target, dtype=np.float64) - ch.base_translation)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise UnreachableError(f"IK target must be 3 finite numbers (metres), got {target!r}")
    starts = [Q_HOME if q0 is None else np.asarray(q0, dtype=np.float64)]
    starts += [Q_HOME + np.array(off) for off in _RESTARTS]
    best = np.inf
    for start in starts:
        q = start.copy()
        for _ in range(max_iter):
            pin.framesForwardKinematics(m, d, q)
            err = goal - d.oMf[fid].translation
            dist = float(np.linalg.norm(err))
            if dist < tol:
                return _wrap(q)
            jac = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(3), err)
            q = q + step
        best = min(best, dist)
    raise UnreachableError(
        f"tool0 cannot reach {np.round(np.asarray(target), 4).tolist()} m in base_link "
        f"(closest {best:.4f} m away)"
    )


# Deterministic IK restarts (rad offsets from Q_HOME), tried in order after q0.
_RESTARTS = (
    (np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0),
    (-np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0),
    (np.pi, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.0, 0.5, -1.0, 0.5, 0.0, 0.0),
    (0.0, -0.5, 1.0, -0.5, 0.0, 0.0),
)
