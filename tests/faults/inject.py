"""Fault injectors: a small all-roles recording as a message list, message faults, file faults.

`session_messages()` gives every role DESIGN.md names (both cameras with real rendered frames,
UR5 joints, Rokoko glove JSON, trial events, /tf_static) as a list of `Message`; the message
faults return a new list; `write()` puts a list into an MCAP file with the project's writer; the
file faults (truncate, corrupt_chunk) edit the bytes of a written file. All seeded, all integer ns.
"""

from __future__ import annotations

import json
import random
import struct
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from stages.core import geometry
from stages.io.records import (
    CameraInfo,
    CompressedImage,
    JointState,
    Record,
    Text,
    TFMessage,
    Transform,
)
from stages.io.writer import RecordingWriter
from stages.kinematics import rokoko, ur5
from stages.sim import render

S = 1_000_000_000
T0 = 1_700_000_000 * S  # session start, integer ns since the epoch
CAMERA_NS = 33_333_333  # 30 fps
JOINT_NS = 8_000_000  # 125 Hz
GLOVE_NS = 10_000_000  # 100 Hz
FACE_TOPIC, HAND_TOPIC = "/camera_a/image/compressed", "/camera_b/image/compressed"
FACE_INFO, HAND_INFO = "/camera_a/camera_info", "/camera_b/camera_info"
JOINTS, GLOVE, TRIALS, TF = "/joint_states", "/glove/rokoko", "/trial", "/tf_static"


@dataclass(frozen=True)
class Message:
    """One message to write: topic, record (times inside are int ns), log time in int ns."""

    topic: str
    record: Record
    log_time: int


@cache
def face_jpegs(n: int = 4) -> tuple[bytes, ...]:
    """Return n rendered face frames (JPEG, 640x480), yaw 0..15 degrees (rendered once)."""
    rng = np.random.default_rng(3)
    k = render.camera_matrix()
    return tuple(
        render.encode_jpeg(render.face_image(0.0, 0.0, 5.0 * i, k=k, rng=rng), 90) for i in range(n)
    )


@cache
def marker_jpegs(n: int = 4) -> tuple[bytes, ...]:
    """Return n rendered glove-marker frames (JPEG, 640x480), 0.5 m away, moving 5 mm a frame."""
    rng = np.random.default_rng(4)
    k = render.camera_matrix()
    r = geometry.rx(195.0)
    return tuple(
        render.encode_jpeg(
            render.marker_image(r, np.array([0.005 * i, 0.0, 0.5]), k=k, rng=rng), 92
        )
        for i in range(n)
    )


def _info(frame: str, t: int) -> CameraInfo:
    k = render.camera_matrix()
    p = (*k[0], 0.0, *k[1], 0.0, *k[2], 0.0)
    return CameraInfo(
        t, t, frame, 480, 640, "plumb_bob", (0.0,) * 5, tuple(k.ravel()),
        (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), p,
    )  # fmt: skip


def _tf(t: int) -> TFMessage:
    q_b = tuple(geometry.matrix_to_quat(geometry.rz(90.0) @ geometry.rx(-120.0)))
    q_a = tuple(geometry.matrix_to_quat(geometry.rx(-90.0)))
    return TFMessage(t, t, (
        Transform(t, "base_link", "camera_b_optical", (0.4, -0.6, 0.8), q_b),  # type: ignore[arg-type]
        Transform(t, "base_link", "camera_a_optical", (1.2, 0.0, 0.5), q_a),  # type: ignore[arg-type]
    ))  # fmt: skip


def session_messages(
    *, frames: int = 8, joints: int = 100, glove: int = 60, trials: int = 2
) -> list[Message]:
    """Return the messages of one small session, every role present, in log-time order."""
    out = [Message(TF, _tf(T0), T0), Message(FACE_INFO, _info("camera_a_optical", T0), T0),
           Message(HAND_INFO, _info("camera_b_optical", T0), T0)]  # fmt: skip
    faces, markers = face_jpegs(), marker_jpegs()
    for i in range(frames):
        t = T0 + i * CAMERA_NS
        out.append(Message(FACE_TOPIC, CompressedImage(
            t, t, "camera_a_optical", "jpeg", faces[i % len(faces)]), t))  # fmt: skip
        out.append(Message(HAND_TOPIC, CompressedImage(
            t, t, "camera_b_optical", "jpeg", markers[i % len(markers)]), t))  # fmt: skip
    for i in range(joints):
        t = T0 + i * JOINT_NS
        q = (0.01 * i, -1.2, 1.0, -1.4, -1.57, 0.0)
        out.append(Message(JOINTS, JointState(t, t, ur5.JOINT_NAMES, q, (0.0,) * 6, ()), t))
    stamps = (T0 + np.arange(glove) * GLOVE_NS) / S
    angles = np.zeros((glove, len(rokoko.SHADOW_JOINTS)))
    angles[:, rokoko.SHADOW_JOINTS.index("FF3")] = np.linspace(0.0, 40.0, glove)
    texts = rokoko.encode_frames(angles, timestamps_s=stamps)
    for i, text in enumerate(texts):
        t = T0 + i * GLOVE_NS
        out.append(Message(GLOVE, Text(t, t, text), t))
    span = max(joints * JOINT_NS, glove * GLOVE_NS, frames * CAMERA_NS)
    for n in range(trials):
        a = T0 + (2 * n + 1) * span // (2 * trials + 1)
        for ev, t in (("start", a), ("end", a + span // (2 * trials + 1))):
            out.append(Message(TRIALS, Text(t, t, json.dumps({"trial": n + 1, "event": ev})), t))
    return sorted(out, key=lambda m: m.log_time)


def poses_session(poses: int = 5, reps: int = 2, window_s: float = 0.5) -> list[Message]:
    """Glove frames through pose windows (trial events with pose and repetition ids)."""
    n = int(poses * reps * window_s * 100) + 20
    t = T0 + np.arange(n) * GLOVE_NS
    angles = np.zeros((n, len(rokoko.SHADOW_JOINTS)))
    angles[:, :12] = 30.0 * (1 - np.cos(np.linspace(0, 6 * np.pi, n)))[:, None]
    out = [Message(GLOVE, Text(int(ti), int(ti), f), int(ti))
           for ti, f in zip(t, rokoko.encode_frames(angles, timestamps_s=t / 1e9), strict=True)]
    k = 0
    for pose in range(1, poses + 1):
        for rep in range(1, reps + 1):
            a = T0 + 100_000_000 + int(k * window_s * 1e9)
            for ev, ts in (("start", a), ("end", a + int(0.9 * window_s * 1e9))):
                text = json.dumps({"trial": k + 1, "event": ev, "pose": pose, "repetition": rep})
                out.append(Message(TRIALS, Text(ts, ts, text), ts))
            k += 1
    return sorted(out, key=lambda m: m.log_time)


def write(path: Path, msgs: list[Message], *, chunk_size: int = 1 << 20,
          compression: str = "zstd") -> Path:  # fmt: skip
    """Write the messages in list order into an MCAP file with the project's writer."""
    with RecordingWriter(path, chunk_size=chunk_size, compression=compression) as w:
        for m in msgs:
            w.write(m.topic, m.record, log_time=m.log_time)
    return path


def count(msgs: list[Message], topic: str) -> int:
    """Return how many messages a topic holds."""
    return sum(m.topic == topic for m in msgs)


# --- message faults --------------------------------------------------------------------------


def drop_topic(msgs: list[Message], topic: str) -> list[Message]:
    """Remove every message of a topic (a missing CameraInfo, no trial events)."""
    return [m for m in msgs if m.topic != topic]


def duplicate(msgs: list[Message], topic: str, every: int) -> list[Message]:
    """Write every `every`-th message of a topic twice, back to back (exact duplicates)."""
    out, k = [], 0
    for m in msgs:
        out.append(m)
        if m.topic == topic:
            if k % every == 0:
                out.append(m)
            k += 1
    return out


def clock_jump_back(msgs: list[Message], topic: str, at: int, back_ns: int) -> list[Message]:
    """From the topic's `at`-th message on, move stamps and log times back by back_ns."""
    out, k = [], 0
    for m in msgs:
        if m.topic == topic:
            if k >= at:
                rec = m.record._replace(stamp=m.record.stamp - back_ns,  # type: ignore[union-attr]
                                        log_time=m.record.log_time - back_ns)
                m = replace(m, record=rec, log_time=m.log_time - back_ns)
            k += 1
        out.append(m)
    return out


def nan_joints(msgs: list[Message], indices: set[int]) -> list[Message]:
    """Make one joint position NaN in the joint states at these indices."""
    out, k = [], 0
    for m in msgs:
        if m.topic == JOINTS:
            if k in indices:
                q = list(m.record.position)  # type: ignore[union-attr]
                q[2] = float("nan")
                m = replace(m, record=m.record._replace(position=tuple(q)))
            k += 1
        out.append(m)
    return out


def glove_missing_joint(msgs: list[Message], indices: set[int],
                        joint: str = "rightIndexMedial") -> list[Message]:  # fmt: skip
    """Remove one finger joint from the glove frames at these indices."""
    out, k = [], 0
    for m in msgs:
        if m.topic == GLOVE:
            if k in indices:
                doc = json.loads(m.record.data)  # type: ignore[union-attr]
                del doc["scene"]["actors"][0]["body"][joint]
                m = replace(m, record=m.record._replace(data=json.dumps(doc)))
            k += 1
        out.append(m)
    return out


def flip_jpeg_bytes(msgs: list[Message], topic: str, indices: set[int], *, seed: int = 0,
                    flips: int = 8) -> list[Message]:  # fmt: skip
    """Flip bytes of the JPEG frames at these indices; the SOI marker is always among them."""
    rng = random.Random(seed)
    out, k = [], 0
    for m in msgs:
        if m.topic == topic:
            if k in indices:
                data = bytearray(m.record.data)  # type: ignore[union-attr]
                data[0] ^= 0xFF  # no start-of-image marker: the decoder must refuse it
                for _ in range(flips):
                    data[rng.randrange(2, len(data))] ^= 1 << rng.randrange(8)
                m = replace(m, record=m.record._replace(data=bytes(data)))
            k += 1
        out.append(m)
    return out


# --- file faults -----------------------------------------------------------------------------


def truncate(src: Path, dst: Path, fraction: float) -> int:
    """Copy the first `fraction` of src's bytes to dst; return the number of bytes kept."""
    data = src.read_bytes()
    keep = int(len(data) * fraction)
    dst.write_bytes(data[:keep])
    return keep


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """Return (offset, record length) of every Chunk record of an MCAP file, walking its records."""
    data = path.read_bytes()
    pos, found = 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 6:
            found.append((pos, 9 + length))
        if op == 2:  # footer
            break
        pos += 9 + length
    return found


def corrupt_chunk(src: Path, dst: Path, index: int) -> tuple[int, int]:
    """Copy src to dst with one byte flipped near the end of chunk `index`'s records.

    Written uncompressed, the flip leaves the framing intact and breaks only the CRC. Returns the
    chunk's (message_start_time, message_end_time) in ns.
    """
    data = bytearray(src.read_bytes())
    offset, length = chunk_offsets(src)[index]
    data[offset + length - 2] ^= 0x55  # inside the last message's payload
    dst.write_bytes(bytes(data))
    t0, t1 = struct.unpack_from("<QQ", data, offset + 9)
    return int(t0), int(t1)
