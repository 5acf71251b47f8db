"""Forward kinematics of a serial arm from a URDF: a bundled UR arm or any URDF file.

An `Arm` is the chain of joints from the URDF root to one end-effector frame (`ee_frame`), read
out of a pinocchio model. Joints off that chain (a gripper's fingers, a second arm) are not part
of it and are ignored. Positions are the ee_frame origin expressed in `base_frame` (a frame of the
same URDF, base_link by default: the frame /tf_static uses for the cameras), in metres.

The bundled arms are example-robot-data's ROS-Industrial URDFs of the UR3, UR5 and UR10 (it ships
no e-series). In them base_link is the URDF root and the frame `base` (the UR controller's and the
DH parameters' base) is base_link turned by pi about z, so a DH-base point p is (-x, -y, z) here.

`Arm.fk` does not call pinocchio at run time: it evaluates the same joint placements and axes,
vectorised over configurations with numpy; `Arm.fk_pinocchio` is the reference it is tested
against. Revolute, continuous and prismatic joints are supported.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stages.core.errors import ReachcastError

# robot name -> URDF file under example-robot-data's robots/ folder
BUNDLED: dict[str, str] = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
}


class KinematicsError(ReachcastError):
    """Joint states or a robot model that do not fit the kinematics."""


class UrdfError(KinematicsError):
    """A URDF cannot be read or parsed, or lacks a needed frame or joint type."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class MissingJointError(KinematicsError):
    """A JointState lacks a joint of the chain."""

    def __init__(self, missing: Sequence[str], names: Sequence[str]) -> None:
        self.missing = tuple(missing)
        shown = ", ".join(names) or "none"
        super().__init__(f"JointState lacks joint(s) {', '.join(missing)} (has: {shown})")


class Chain(NamedTuple):
    """The serial chain as plain arrays: per joint a fixed placement and a unit axis."""

    rotations: np.ndarray  # (k, 3, 3) joint placement in its parent joint frame
    translations: np.ndarray  # (k, 3) metres
    axes: np.ndarray  # (k, 3) joint axis in the joint frame
    prismatic: np.ndarray  # (k,) bool: the joint slides along its axis (else it turns)
    tip: np.ndarray  # (3,) ee_frame origin in the last joint's frame, metres
    base_rotation: np.ndarray  # (3, 3) URDF root -> base_frame rotation
    base_translation: np.ndarray  # (3,) metres


class Arm(NamedTuple):
    """A URDF's chain from its root to ee_frame, with positions expressed in base_frame."""

    urdf: Path
    model: pin.Model  # the whole URDF; make a workspace with model.createData()
    ee_frame: str
    base_frame: str
    joint_names: tuple[str, ...]  # the chain's joints, root to ee_frame (URDF names)
    joint_ids: tuple[int, ...]  # their pinocchio joint indices
    lower: np.ndarray  # (k,) position limits, rad or m (-inf for a continuous joint)
    upper: np.ndarray  # (k,)
    chain: Chain

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Return the ee_frame origin in base_frame, metres: (N, k) -> (N, 3), or (k,) -> (3,)."""
        qa = np.asarray(q, dtype=np.float64)
        single = qa.ndim == 1
        qa = np.atleast_2d(qa)
        k = len(self.joint_names)
        if qa.ndim != 2 or qa.shape[-1] != k:
            raise KinematicsError(f"fk expects (N, {k}) joint values, got shape {np.shape(q)}")
        ch = self.chain
        c, s = np.cos(qa), np.sin(qa)
        n = qa.shape[0]
        # Walk from the tip back to the root: v <- M_i (J_i(q_i) v), so only vectors move.
        v = [np.full(n, ch.tip[j]) for j in range(3)]
        for i in range(k - 1, -1, -1):
            if ch.prismatic[i]:
                v = [v[j] + qa[:, i] * ch.axes[i, j] for j in range(3)]
            else:
                v = _rotate(ch.axes[i], c[:, i], s[:, i], v)
            r, t = ch.rotations[i], ch.translations[i]
            v = [r[j, 0] * v[0] + r[j, 1] * v[1] + r[j, 2] * v[2] + t[j] for j in range(3)]
        r, t = ch.base_rotation, ch.base_translation
        out = np.stack([r[j, 0] * v[0] + r[j, 1] * v[1] + r[j, 2] * v[2] + t[j] for j in range(3)],
                       1)
        return out[0] if single else out

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """Return pinocchio's configuration vector for chain values q (k,); other joints neutral."""
        full = pin.neutral(self.model)
        for value, jid in zip(np.asarray(q, dtype=np.float64), self.joint_ids, strict=True):
            joint = self.model.joints[jid]
            if joint.nq == 2:  # continuous: (cos, sin)
                full[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
            else:
                full[joint.idx_q] = value
        return full

    def fk_pinocchio(self, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """Return the ee_frame origin (3,) in base_frame, metres, of q (k,), by pinocchio."""
        m = self.model
        d = data if data is not None else m.createData()
        pin.framesForwardKinematics(m, d, self.configuration(q))
        world = d.oMf[m.getFrameId(self.ee_frame)].translation
        return np.asarray(self.chain.base_rotation @ world + self.chain.base_translation)

    def joint_index(self, names: Sequence[str], prefix: str = "") -> np.ndarray:
        """Return, per chain joint, its index in a JointState's `names` (prefix + URDF name)."""
        index = {n: i for i, n in enumerate(names)}
        wanted = [prefix + j for j in self.joint_names]
        missing = [j for j in wanted if j not in index]
        if missing:
            raise MissingJointError(missing, names)
        return np.array([index[j] for j in wanted], dtype=np.intp)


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


@cache
def bundled_urdf(name: str) -> Path:
    """Return the path of a bundled arm's URDF (ur3, ur5, ur10) in example-robot-data."""
    import example_robot_data

    sub = BUNDLED[name]
    return (Path(example_robot_data.getModelPath(sub)) / sub).resolve()


def resolve(robot: str) -> Path:
    """Return the URDF of `robot`: a bundled arm's name or a path to a .urdf file."""
    if robot in BUNDLED:
        return bundled_urdf(robot)
    if robot.endswith((".urdf", ".URDF")) or os.sep in robot:
        return Path(robot)
    names = ", ".join(BUNDLED)
    raise KinematicsError(
        f"unknown robot {robot!r}: expected one of {names} or a path to a .urdf file"
    )


def load(robot: str, ee_frame: str = "tool0", base_frame: str = "base_link") -> Arm:
    """Return the arm of `robot` (bundled name or URDF path), built once per file version."""
    path = resolve(robot)
    try:
        st = path.stat()
    except OSError as err:
        raise UrdfError(path, f"cannot read URDF ({err.strerror})") from err
    if not path.is_file():
        raise UrdfError(path, "not a regular file (expected a URDF)")
    return _load(str(path), st.st_mtime_ns, st.st_size, ee_frame, base_frame)


@cache
def _load(path: str, _mtime_ns: int, _size: int, ee_frame: str, base_frame: str) -> Arm:
    model = _parse(Path(path))
    for frame, key in ((ee_frame, "ee_frame"), (base_frame, "base_frame")):
        if not model.existFrame(frame):
            links = ", ".join(f.name for f in model.frames if f.type == pin.FrameType.BODY)
            raise UrdfError(path, f"no frame {frame!r} ({key}); its links: {links}")
    ee = model.frames[model.getFrameId(ee_frame)]
    ids = tuple(int(j) for j in model.supports[ee.parentJoint][1:])
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    axes, prismatic, lower, upper = [], [], [], []
    for jid in ids:
        axis, slides = _axis(path, model, data, jid)
        axes.append(axis)
        prismatic.append(slides)
        joint = model.joints[jid]
        if joint.nq == 2:  # continuous joint: no position limit
            lower.append(-np.inf)
            upper.append(np.inf)
        else:
            lower.append(float(model.lowerPositionLimit[joint.idx_q]))
            upper.append(float(model.upperPositionLimit[joint.idx_q]))
    base = model.frames[model.getFrameId(base_frame)]
    if base.parentJoint != 0:
        raise UrdfError(path, f"base_frame {base_frame!r} moves with joint "
                        f"{model.names[base.parentJoint]!r}; it must be fixed to the root")
    to_base = base.placement.inverse()  # URDF root -> base_frame
    chain = Chain(
        rotations=np.stack([model.jointPlacements[j].rotation for j in ids]).reshape(-1, 3, 3),
        translations=np.stack([model.jointPlacements[j].translation for j in ids]).reshape(-1, 3),
        axes=np.array(axes, dtype=np.float64).reshape(-1, 3),
        prismatic=np.array(prismatic, dtype=bool),
        tip=ee.placement.translation.copy(),
        base_rotation=to_base.rotation.copy(),
        base_translation=to_base.translation.copy(),
    )
    return Arm(
        urdf=Path(path),
        model=model,
        ee_frame=ee_frame,
        base_frame=base_frame,
        joint_names=tuple(model.names[j] for j in ids),
        joint_ids=ids,
        lower=np.array(lower, dtype=np.float64),
        upper=np.array(upper, dtype=np.float64),
        chain=chain,
    )


def _axis(path: str, model: pin.Model, data: pin.Data, jid: int) -> tuple[np.ndarray, bool]:
    """Return (unit axis in the joint frame, prismatic?) of a one-degree-of-freedom joint."""
    joint = model.joints[jid]
    motion = np.asarray(data.joints[jid].S, dtype=np.float64).reshape(-1)
    if joint.nv != 1 or motion.shape != (6,):
        raise UrdfError(path, f"joint {model.names[jid]!r} is a {joint.shortname()}; only "
                        "revolute, continuous and prismatic joints are supported")
    linear, angular = motion[:3], motion[3:]
    if not np.any(linear):
        return _exact_unit(angular), False
    if not np.any(angular):
        return _exact_unit(linear), True
    raise UrdfError(path, f"joint {model.names[jid]!r} is a {joint.shortname()}; only "
                    "revolute, continuous and prismatic joints are supported")


def _exact_unit(axis: np.ndarray) -> np.ndarray:
    """Return the axis, snapped to exactly +x, +y or +z when it is one (the fast FK path)."""
    unit = axis / np.linalg.norm(axis)
    for k in range(3):
        if np.allclose(unit, np.eye(3)[k], atol=1e-15):
            return np.eye(3)[k]
    return unit


_URDFDOM_ERROR = re.compile(r"Error:\s*(.+)")


def _parse(path: Path) -> pin.Model:
    """Build the pinocchio model of a URDF; raise UrdfError with urdfdom's reason when it fails."""
    try:
        path.read_bytes()
    except OSError as err:
        raise UrdfError(path, f"cannot read URDF ({err.strerror})") from err
    # urdfdom prints its reason on the C stderr; keep it for the error line instead of leaking it
    with tempfile.TemporaryFile() as log:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(log.fileno(), 2)
        try:
            model: pin.Model | None = pin.buildModelFromUrdf(str(path))
            failure = ""
        except (ValueError, RuntimeError) as err:
            model, failure = None, str(err)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        log.seek(0)
        printed = log.read().decode(errors="replace")
    if model is None:
        reasons = _URDFDOM_ERROR.findall(printed)
        reason = reasons[0].strip() if reasons else failure
        raise UrdfError(path, f"does not parse as a URDF ({reason})")
    return model
