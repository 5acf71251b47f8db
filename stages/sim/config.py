"""What the simulator needs from params.yaml `sample`; frames and session both use it."""

from __future__ import annotations

from dataclasses import dataclass

from stages.io.roles import Roles
from stages.sim.lab import LabParams


@dataclass(frozen=True)
class SimConfig:
    """What the simulator needs from params.yaml `sample`."""

    seed: int
    start_unix_s: int
    fps: float
    joint_rate_hz: float
    glove_rate_hz: float
    jpeg_quality: int
    marker_id: int
    marker_size_m: float
    noise_sigma: float
    exposure_s: float
    robot_moved_fraction: float
    corrective_fraction: float
    roles: Roles
    lab: LabParams | None = None  # the lab preset's effects; None: the clean preset
    face_max_yaw_deg: float = 45.0  # truth: the face is "visible" up to this |yaw|
    marker_max_view_deg: float = 60.0  # truth: the marker is "visible" up to this view angle
