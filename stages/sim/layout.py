"""The simulated work cell (the thesis's Fig. 4.1): robot, table, cameras, where people sit.

Everything is in the UR5 base_link frame, metres: x from the robot toward the participant,
y to the robot's left (the participant's right), z up; the table top is z = 0. The participant
sits at x ~ 0.95 facing -x. camera-a (face) stands beside the robot looking at the head;
camera-b (hand) looks down on the reaching workspace from above the participant's right hand
(the marker 0.55 to 1.0 m away, in view through every reach).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.sim.render import FACE_HFOV_DEG, HAND_HFOV_DEG, HEIGHT, WIDTH, camera_matrix, look_at

FACE_FRAME = "camera_a_optical"
HAND_FRAME = "camera_b_optical"
BASE_FRAME = "base_link"

# tool0 targets are drawn in this box (base_link, metres) and kept within the participant's reach
TARGET_LOW = np.array([0.38, -0.25, 0.10])
TARGET_HIGH = np.array([0.66, 0.42, 0.40])
HEAD_NOMINAL = np.array([0.97, 0.0, 0.56])  # centre of the head of a mid-sized seated person


@dataclass(frozen=True)
class Camera:
    """One camera: optical frame name, pose in base_link, intrinsics."""

    frame_id: str
    rotation: np.ndarray  # (3, 3) R_base_cam, columns = optical axes in base_link
    position: np.ndarray  # (3,) camera centre in base_link, metres
    k: np.ndarray  # (3, 3) pixels
    width: int = WIDTH
    height: int = HEIGHT

    def to_camera(self, p_base: np.ndarray) -> np.ndarray:
        """Map base_link points (..., 3) into the optical frame (metres)."""
        return (np.asarray(p_base) - self.position) @ self.rotation

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project optical-frame points (N, 3) to pixels (N, 2)."""
        z = np.maximum(p_cam[:, 2], 1e-6)
        return np.stack(
            [
                self.k[0, 0] * p_cam[:, 0] / z + self.k[0, 2],
                self.k[1, 1] * p_cam[:, 1] / z + self.k[1, 2],
            ],
            axis=-1,
        )


def face_camera() -> Camera:
    """Return camera-a, beside the robot base, looking at the participant's head."""
    pos = np.array([0.28, 0.12, 0.47])
    return Camera(
        FACE_FRAME, look_at(pos, HEAD_NOMINAL), pos, camera_matrix(hfov_deg=FACE_HFOV_DEG)
    )


def hand_camera() -> Camera:
    """Return camera-b, above the workspace, looking down at the reaching hand."""
    pos = np.array([0.74, 0.26, 0.95])
    aim = np.array([0.58, 0.03, 0.12])
    return Camera(HAND_FRAME, look_at(pos, aim), pos, camera_matrix(hfov_deg=HAND_HFOV_DEG))
