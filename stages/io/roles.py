"""Topic roles: which topic of a recording plays which part (params.yaml `roles`)."""

from __future__ import annotations

from dataclasses import dataclass

from stages.core.params import choice


@dataclass(frozen=True)
class Roles:
    """Topic name per role; see DESIGN.md's table."""

    face_image: str = "/camera_a/image/compressed"
    face_info: str = "/camera_a/camera_info"
    hand_image: str = "/camera_b/image/compressed"
    hand_info: str = "/camera_b/camera_info"
    joints: str = "/joint_states"
    glove: str = "/glove/rokoko"
    trials: str = "/trial"
    tf_static: str = "/tf_static"
    tf: str = "/tf"  # tf2_msgs/TFMessage over time (camera poses, when not on /tf_static)
    time_source: str = choice("header", "log")  # header: header stamp where present; log: log time

    def by_role(self) -> dict[str, str]:
        """Return {role: topic}."""
        return {
            "face_image": self.face_image,
            "face_info": self.face_info,
            "hand_image": self.hand_image,
            "hand_info": self.hand_info,
            "joints": self.joints,
            "glove": self.glove,
            "trials": self.trials,
            "tf_static": self.tf_static,
            "tf": self.tf,
        }


def message_time(stamp: int, log_time: int, time_source: str) -> int:
    """A message's time (int ns): its header stamp when time_source is header and the stamp is
    set (> 0; 0 means the publisher left it empty), else its log time."""
    return int(stamp) if time_source == "header" and stamp > 0 else int(log_time)


def require(path: object, roles: Roles, role: str, available: list[str]) -> str:
    """Return the topic of `role`, or raise MissingRoleError naming what exists."""
    from stages.core.errors import MissingRoleError

    topic = roles.by_role()[role]
    if topic not in available:
        raise MissingRoleError(path, role, topic, available)
    return topic
