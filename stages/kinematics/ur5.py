"""UR5 forward and inverse kinematics from example-robot-data's URDF, in the base_link frame.

A thin layer over `stages.kinematics.arm` (the generic URDF arm) for the simulator and the
benchmarks. Frames: the URDF has world -> base_link (identity) -> base (turned by -pi about z: the
frame the UR controller and the DH parameters use) and wrist_3_link -> tool0. Every position this
module returns or takes is the tool0 origin in base_link, in metres, the frame /tf_static uses for
the cameras. A point p in the DH base maps to base_link as Rz(pi) @ p = (-x, -y, z).

The model is built once per process (`model()`); a caller or worker that needs pinocchio's own
algorithms makes its own workspace with `model().createData()`. `fk` is arm.Arm.fk: numpy,
vectorised over configurations (tests check it against pinocchio and against the DH parameters).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np
import pinocchio as pin

from stages.kinematics import arm
from stages.kinematics.arm import KinematicsError  # re-exported: ur5.KinematicsError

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


class UnreachableError(KinematicsError):
    """IK found no configuration that puts tool0 at the target."""


@cache
def ur5() -> arm.Arm:
    """Return the bundled UR5 arm (tool0 in base_link, built once), with the six UR joints."""
    a = arm.load("ur5", TOOL_FRAME, BASE_FRAME)
    if a.joint_names != JOINT_NAMES or a.model.nq != 6:
        raise KinematicsError(f"{a.urdf}: joints {a.joint_names}, expected {JOINT_NAMES}")
    return a


def model() -> pin.Model:
    """Return the pinocchio UR5 model (built once; make a workspace with createData())."""
    return ur5().model


def fk(q: np.ndarray) -> np.ndarray:
    """Return the tool0 position in base_link, metres: (N, 6) rad -> (N, 3), or (6,) -> (3,)."""
    return ur5().fk(q)


def fk_pinocchio(q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
    """Return the tool0 position (3,) in base_link, metres, of one (6,) rad config, by pinocchio."""
    return ur5().fk_pinocchio(q, data)


def joint_vector(names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
    """Return UR5 joint angles (6,) rad in JOINT_NAMES order, matched by name; extras ignored."""
    if len(names) != len(positions):
        raise KinematicsError(
            f"JointState has {len(names)} names but {len(positions)} positions"
        )
    try:
        index = ur5().joint_index(names)
    except arm.MissingJointError as err:
        shown = ", ".join(names) or "none"
        raise KinematicsError(
            f"JointState lacks UR5 joint(s) {', '.join(err.missing)} (has: {shown})"
        ) from err
    return np.array([positions[i] for i in index], dtype=np.float64)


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
    a = ur5()
    m = a.model
    d = m.createData()
    fid = m.getFrameId(TOOL_FRAME)
    ch = a.chain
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
