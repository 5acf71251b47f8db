"""Guess a recording's topic roles from message types and names; print a ready `roles:` block."""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import yaml

from stages.io.reader import open_recording
from stages.io.roles import Roles

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
JOINTS_TYPE = "sensor_msgs/msg/JointState"
TEXT_TYPES = ("std_msgs/msg/String",)  # and any JSON-encoded channel
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
# words in a camera's topic that say what it films (whole words of the topic, split at / _ -)
FACE_HINTS = ("face", "head", "gaze", "eye", "user", "person", "participant", "webcam", "a")
HAND_HINTS = ("hand", "glove", "wrist", "arm", "marker", "aruco", "fiducial", "table", "b")
# role -> the stages that skip a recording without it (stages/per_recording.py "without_role")
NEEDED_BY = {
    "face_image": "head-pose",
    "hand_image": "hand-track",
    "joints": "ee-labels",
    "glove": "glove",
}
ORDER = tuple(dict.fromkeys([*Roles().by_role(), "tf"]))  # every role, in params.yaml order
# raw Image encodings that hold distances, not a picture (REP 118 and what drivers publish)
DEPTH_ENCODINGS = frozenset({"16uc1", "16sc1", "32fc1", "32sc1", "64fc1"})


class Topic(NamedTuple):
    """One topic of a recording: name, ROS 2 style type, messages (None: unknown)."""

    name: str
    msgtype: str
    count: int | None  # type: ignore[assignment]  # (shadows tuple.count, as ChannelInfo)
    encoding: str = ""  # "cdr", "ros1", "json", ...


@dataclass
class Guess:
    """Roles filled, a reason per role, and the roles left empty."""

    roles: dict[str, str] = field(default_factory=dict)
    why: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _words(topic: str) -> set[str]:
    return {w for w in re.split(r"[/_\-.\s]+", topic.lower()) if w}


def _hint(topic: str, hints: tuple[str, ...]) -> list[str]:
    """Return the hint words in a topic name (camera_a -> ["a"], /hand_cam -> ["hand"])."""
    words = _words(topic)
    found = [h for h in hints if h in words]
    found += [h for h in hints if len(h) > 2 and h not in found and h in topic.lower()]
    return found


def _camera_of(topic: str) -> str:
    """Return a camera's namespace: the topic up to its image/camera_info part."""
    parts = [p for p in topic.split("/") if p]
    for i, p in enumerate(parts):
        if p.startswith(("image", "camera_info", "compressed")) and i > 0:
            return "/" + "/".join(parts[:i])
    return "/" + "/".join(parts[:-1]) if len(parts) > 1 else topic


def _pick_image(topics: list[Topic]) -> Topic:
    """Prefer a CompressedImage, then the topic with the most messages."""
    return min(topics, key=lambda t: (t.msgtype != IMAGE_TYPES[0], -(t.count or 0), t.name))


def _cameras(topics: list[Topic]) -> dict[str, Topic]:
    """Return {camera namespace: its image topic}."""
    by_ns: dict[str, list[Topic]] = {}
    for t in topics:
        if t.msgtype in IMAGE_TYPES:
            by_ns.setdefault(_camera_of(t.name), []).append(t)
    return {ns: _pick_image(ts) for ns, ts in sorted(by_ns.items())}


def _info_for(ns: str, topics: list[Topic]) -> Topic | None:
    infos = [t for t in topics if t.msgtype == INFO_TYPE]
    same = [t for t in infos if _camera_of(t.name) == ns]
    near = same or [t for t in infos if t.name.startswith(ns + "/")]
    return near[0] if near else None


def _assign_cameras(cams: dict[str, Topic], g: Guess) -> dict[str, str]:
    """Return {"face": ns, "hand": ns} for up to two cameras, recording why in g.why."""
    face = {ns: _hint(ns, FACE_HINTS) for ns in cams}
    hand = {ns: _hint(ns, HAND_HINTS) for ns in cams}
    out: dict[str, str] = {}
    if len(cams) == 1:
        (ns,) = cams
        if face[ns] and not hand[ns]:
            out["face"] = ns
            g.why["face_image"] = f"the only camera; name hint {face[ns][0]!r} in {ns}"
        else:
            out["hand"] = ns
            g.why["hand_image"] = (
                f"the only camera; name hint {hand[ns][0]!r} in {ns}" if hand[ns] else
                "the only camera, no face/hand word in its name: taken for the hand camera "
                "(hand-track); move it to face_image for head pose"
            )  # fmt: skip
        return out
    if not cams:
        return out
    # score = face words - hand words; the most face-like camera films the face
    order = sorted(cams, key=lambda ns: (-(len(face[ns]) - len(hand[ns])), ns))
    f_ns = order[0]
    h_ns = max((ns for ns in order if ns != f_ns), key=lambda ns: len(hand[ns]) - len(face[ns]))
    out["face"], out["hand"] = f_ns, h_ns
    for role, ns, words in (("face_image", f_ns, face[f_ns]), ("hand_image", h_ns, hand[h_ns])):
        g.why[role] = (
            f"name hint {words[0]!r} in {ns}" if words else
            f"no {role[:4]} hint in {ns}: by elimination (the cameras sort {', '.join(cams)})"
        )  # fmt: skip
    left = [ns for ns in cams if ns not in (f_ns, h_ns)]
    if left:
        g.notes.append(f"camera(s) not used: {', '.join(cams[ns].name for ns in left)}")
    return out


def _one(topics: list[Topic], types: tuple[str, ...], words: tuple[str, ...]) -> Topic | None:
    """Return the topic of one of `types` whose name holds a word, else None."""
    cands = [
        t for t in topics if t.msgtype in types or (types == TEXT_TYPES and t.encoding == "json")
    ]
    for w in words:
        hit = [t for t in cands if w in t.name.lower()]
        if hit:
            return min(hit, key=lambda t: (len(t.name), t.name))
    return None


def guess_roles(topics: list[Topic], encodings: dict[str, str] | None = None) -> Guess:
    """Guess every role of Roles from the topics' types and names.

    `encodings`: the first message's encoding of each raw Image topic (image_encodings()); a
    depth stream or an encoding the image stages cannot decode is never taken for a camera, and
    a note says why it was left out.
    """
    g = Guess()
    unusable = {name: enc for name, enc in (encodings or {}).items() if not usable_encoding(enc)}
    for name, enc in sorted(unusable.items()):
        what = ("a depth stream" if enc.lower() in DEPTH_ENCODINGS
                else "an encoding reachcast cannot decode")
        g.notes.append(f"left out {name}: {what} ({enc}), not a camera image")
    topics = [t for t in topics if t.name not in unusable]
    cams = _cameras(topics)
    for cam, ns in _assign_cameras(cams, g).items():
        g.roles[f"{cam}_image"] = cams[ns].name
        info = _info_for(ns, topics)
        if info is not None:
            g.roles[f"{cam}_info"] = info.name
            g.why[f"{cam}_info"] = f"CameraInfo beside {cams[ns].name}"
        else:
            stage = "head_pose" if cam == "face" else "hand_track"
            g.notes.append(f"no CameraInfo for {cams[ns].name}: set {stage}.intrinsics")
    joints = [t for t in topics if t.msgtype == JOINTS_TYPE]
    if joints:
        j = _one(joints, (JOINTS_TYPE,), ("joint_states", "joint")) or joints[0]
        g.roles["joints"], g.why["joints"] = j.name, "sensor_msgs/JointState"
    for role, words in (("glove", ("glove", "rokoko")), ("trials", ("trial",))):
        t = _one(topics, TEXT_TYPES, words)
        if t is not None:
            g.roles[role], g.why[role] = t.name, f"{t.msgtype}, name holds {words[0]!r}"
    for role, name in (("tf_static", "/tf_static"), ("tf", "/tf")):
        t = next((t for t in topics if t.msgtype in TF_TYPES and t.name == name), None)
        if t is not None:
            g.roles[role], g.why[role] = t.name, "tf2_msgs/TFMessage"
    if "hand_image" in g.roles and not ({"tf_static", "tf"} & set(g.roles)):
        g.notes.append(
            "no /tf_static or /tf: give the hand camera's pose as hand_track.extrinsics "
            "{translation: [x, y, z], rotation_xyzw: [x, y, z, w]} (camera_frame in base_frame)"
        )
    return g


def scalar(value: str) -> str:
    """Return `value` as a double-quoted YAML scalar on one line (PyYAML's emitter escapes every
    character YAML would read otherwise: '#', ': ', '*', '&', '!', braces, tabs, NUL, newlines)."""
    text = yaml.safe_dump(value, default_style='"', allow_unicode=False, width=2**31 - 1)
    return text.rstrip("\n")


def comment(text: str) -> str:
    """Return text safe inside a one-line YAML comment: every unprintable character escaped (a
    newline in a topic, frame_id or file name would end the comment and start a key)."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def render(g: Guess, source: str) -> str:
    """Return the guess as a `roles:` YAML block with comments (what was taken and why)."""
    lines = [f"# reachcast roles guessed from {comment(source)}", "roles:"]
    values = {k: scalar(v) for k, v in g.roles.items()}
    width = max((len(k) + len(v) for k, v in values.items()), default=0) + 4
    for role in ORDER:
        if role in g.roles:
            entry = f"  {role}: {values[role]}"
            lines.append(f"{entry.ljust(width)}  # {comment(g.why.get(role, ''))}".rstrip())
        else:
            cam_off = role.endswith("_info") and role.replace("_info", "_image") not in g.roles
            off = NEEDED_BY.get(role.replace("_info", "_image") if cam_off else role)
            effect = f"{off} is switched off" if off else _soft_effect(role)
            lines.append(f"  # {role}: not found ({effect})")
    lines.append("  time_source: header        # header stamps where present; log: log time")
    missing = [r for r in ORDER if r not in g.roles]
    stages_off = sorted({NEEDED_BY[r] for r in missing if r in NEEDED_BY})
    lines.append(f"# not filled: {', '.join(missing) or 'none'}")
    lines.append(f"# stages switched off: {', '.join(stages_off) or 'none'}")
    lines += [f"# note: {comment(n)}" for n in g.notes]
    return "\n".join(lines) + "\n"


def _soft_effect(role: str) -> str:
    return {
        "face_info": "head_pose.intrinsics needed",
        "hand_info": "hand_track.intrinsics needed",
        "trials": "reaches are cut from hand speed",
        "tf_static": "camera poses from /tf or params",
        "tf": "camera poses from /tf_static or params",
    }.get(role, "unused")


def usable_encoding(encoding: str) -> bool:
    """Return whether a raw Image encoding is a camera picture the image stages can use."""
    from stages.camera import frames

    enc = encoding.lower()
    return enc not in DEPTH_ENCODINGS and enc in frames._RAW  # the encodings decode_raw reads


def image_encodings(path: Path, topics: list[Topic]) -> dict[str, str]:
    """Return {topic: encoding of its first message} for the recording's raw Image topics."""
    raw = [t.name for t in topics if t.msgtype == IMAGE_TYPES[1]]
    out: dict[str, str] = {}
    if not raw:
        return out
    with open_recording(path) as rec:
        for topic in raw:
            for _raw, r, _err in rec.decoded([topic]):
                out[topic] = str(getattr(r, "encoding", ""))
                break
    return out


def topics_of(path: Path) -> list[Topic]:
    """Return the recording's topics (name, ROS 2 style type, message count)."""
    with open_recording(path) as rec:
        return [Topic(c.topic, c.msgtype, c.count, c.encoding) for c in rec.channels()]


def camera_frames(path: Path, g: Guess) -> None:
    """Note each chosen camera's frame_id (its first image's header): the stage's camera_frame."""
    with open_recording(path) as rec:
        for cam, stage in (("face", "head_pose"), ("hand", "hand_track")):
            topic = g.roles.get(f"{cam}_image")
            if topic is None:
                continue
            for _raw, r, _err in rec.decoded([topic]):
                frame = getattr(r, "frame_id", "")
                if frame:
                    g.notes.append(f"{stage}.camera_frame: {frame} (the frame_id of {topic})")
                    break


def run(args: argparse.Namespace) -> int:
    """`reachcast roles RECORDING`: print a roles: block for params.yaml."""
    topics = topics_of(args.recording)
    g = guess_roles(topics, image_encodings(args.recording, topics))
    camera_frames(args.recording, g)
    print(render(g, args.recording.name), end="")
    return 0
