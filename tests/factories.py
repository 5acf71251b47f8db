"""Factories for tiny recordings written with the project's own writer."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from stages.io.records import CameraInfo, CompressedImage, JointState, Text, TFMessage, Transform
from stages.io.writer import RecordingWriter

S = 1_000_000_000
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")


def jpeg_bytes() -> bytes:
    return cv2.imencode(".jpg", np.full((48, 64, 3), 128, np.uint8))[1].tobytes()


def write_small_recording(path: Path, *, cameras: bool = True) -> None:
    with RecordingWriter(path) as w:
        t0 = 10 * S
        w.write(
            "/tf_static",
            TFMessage(
                t0,
                t0,
                (
                    Transform(
                        t0, "base_link", "camera_b_optical", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0)
                    ),
                    Transform(
                        t0, "base_link", "camera_a_optical", (1.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)
                    ),
                ),
            ),
        )
        for i in range(100):  # 125 Hz joints, one duplicated, one out of order
            t = t0 + i * 8_000_000
            js = JointState(t, t, JOINTS, (0.1 * i, -1.0, float("nan") if i == 7 else 0.5), (), ())
            w.write("/joint_states", js)
            if i == 3:
                w.write("/joint_states", js)  # exact duplicate
        late = t0 + 50 * 8_000_000 + 1
        w.write(
            "/joint_states", JointState(late, t0 + 101 * 8_000_000, JOINTS, (9.0, 9.0, 9.0), (), ())
        )
        w.write("/trial", Text(t0 + S, t0 + S, json.dumps({"trial": 1, "event": "start"})))
        w.write("/trial", Text(t0 + 2 * S, t0 + 2 * S, "{not json"))
        w.write("/trial", Text(t0 + 3 * S, t0 + 3 * S, json.dumps({"trial": 1, "event": "end"})))
        for i in range(10):
            t = t0 + i * 10_000_000
            w.write("/glove/rokoko", Text(t, t, json.dumps({"frame": i})))
        if cameras:
            info = CameraInfo(
                t0,
                t0,
                "camera_b_optical",
                480,
                640,
                "plumb_bob",
                (0.0,) * 5,
                (500.0, 0, 320, 0, 500.0, 240, 0, 0, 1),
                (1, 0, 0, 0, 1, 0, 0, 0, 1),
                (500.0, 0, 320, 0, 0, 500.0, 240, 0, 0, 0, 1, 0),
            )
            w.write("/camera_b/camera_info", info)
            jpeg = jpeg_bytes()
            for i in range(30):
                t = t0 + i * 33_333_333
                w.write(
                    "/camera_b/image/compressed",
                    CompressedImage(t, t, "camera_b_optical", "jpeg", jpeg),
                )
            w.write(
                "/camera_b/image/compressed",
                CompressedImage(t0 + S, t0 + S, "camera_b_optical", "jpeg", b"not a jpeg"),
            )
        w.write("/unrelated", Text(t0, t0, "x"))
