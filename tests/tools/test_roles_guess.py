"""`reachcast roles`: roles guessed from types and names, as a params block that loads."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from factories import jpeg_bytes, write_small_recording

from stages.cli import main
from stages.core.params import from_dict
from stages.io.records import CameraInfo, CompressedImage, Image, JointState, Text, TFMessage
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.tools import roles_guess as rg

T0 = 10_000_000_000
BAG = Path(__file__).parent.parent / "data" / "external" / "fiducials" / "aruco_images.bag"


def _info(frame: str) -> CameraInfo:
    k = (500.0, 0.0, 32.0, 0.0, 500.0, 24.0, 0.0, 0.0, 1.0)
    return CameraInfo(T0, T0, frame, 48, 64, "plumb_bob", (0.0,) * 5, k, k, (*k, 0, 0, 0))


def _jpeg(frame: str) -> CompressedImage:
    return CompressedImage(T0, T0, frame, "jpeg", jpeg_bytes())


def _raw(frame: str) -> Image:
    return Image(T0, T0, frame, 2, 2, "mono8", 0, 2, bytes(4))


def _load(block: str) -> Roles:
    return from_dict(Roles, yaml.safe_load(block)["roles"], "roles")


def _guess(path: Path) -> tuple[rg.Guess, str]:
    g = rg.guess_roles(rg.topics_of(path))
    rg.camera_frames(path, g)
    return g, rg.render(g, path.name)


def test_our_own_layout_gives_the_default_roles(tmp_path: Path) -> None:
    rec = tmp_path / "s.mcap"
    write_small_recording(rec)  # camera_b, joints, glove, trials, tf_static
    with RecordingWriter(tmp_path / "a.mcap") as w:  # and the same with camera_a added
        w.write("/camera_a/image/compressed", _jpeg("camera_a_optical"))
        w.write("/camera_a/camera_info", _info("camera_a_optical"))
        w.write("/camera_b/image/compressed", _jpeg("camera_b_optical"))
        w.write("/camera_b/camera_info", _info("camera_b_optical"))
        w.write("/joint_states", JointState(T0, T0, ("a",), (0.0,), (), ()))
        w.write("/glove/rokoko", Text(T0, T0, "{}"))
        w.write("/trial", Text(T0, T0, "{}"))
        w.write("/tf_static", TFMessage(T0, T0, ()))
        w.write("/tf", TFMessage(T0, T0, ()))
        w.write("/unrelated", Text(T0, T0, "x"))
    g, block = _guess(tmp_path / "a.mcap")
    assert _load(block) == Roles()
    assert g.why["face_image"] == "name hint 'a' in /camera_a"
    assert g.why["hand_image"] == "name hint 'b' in /camera_b"
    assert "# not filled: none\n# stages switched off: none\n" in block
    assert "# note: head_pose.camera_frame: camera_a_optical" in block
    g1, block1 = _guess(rec)  # one camera, named camera_b: the hand
    assert g1.why["hand_image"] == "the only camera; name hint 'b' in /camera_b"
    assert "# stages switched off: head-pose\n" in block1
    assert _load(block1) == Roles()  # the face roles keep their defaults (commented out)


def test_two_cameras_by_name_hint_whatever_their_order(tmp_path: Path) -> None:
    path = tmp_path / "lab.mcap"
    with RecordingWriter(path) as w:
        w.write("/a_wrist_cam/image_raw", _raw("wrist_optical"))  # sorts first, films the hand
        w.write("/a_wrist_cam/camera_info", _info("wrist_optical"))
        w.write("/z_head_cam/image/compressed", _jpeg("head_optical"))
        w.write("/z_head_cam/image_raw", _raw("head_optical"))  # a raw twin: compressed wins
        w.write("/robot/joint_states", JointState(T0, T0, ("a",), (0.0,), (), ()))
        w.write_json("/rokoko/frames", b"{}", log_time=T0, schema_name="rokoko")  # JSON glove
    g, block = _guess(path)
    roles = _load(block)
    assert roles.face_image == "/z_head_cam/image/compressed" and roles.hand_image == (
        "/a_wrist_cam/image_raw"
    )
    assert roles.hand_info == "/a_wrist_cam/camera_info" and roles.joints == "/robot/joint_states"
    assert g.why["face_image"] == "name hint 'head' in /z_head_cam"
    assert g.why["hand_image"] == "name hint 'wrist' in /a_wrist_cam"
    assert "# note: no CameraInfo for /z_head_cam/image/compressed: set head_pose." in block
    assert "# note: no /tf_static or /tf: give the hand camera's pose as hand_track.extrinsics" in (
        block
    )
    assert roles.glove == "/rokoko/frames" and "# stages switched off: none\n" in block


def test_two_cameras_without_hints_are_taken_in_sort_order() -> None:
    topics = [
        rg.Topic("/cam1/image/compressed", "sensor_msgs/msg/CompressedImage", 10),
        rg.Topic("/cam0/image/compressed", "sensor_msgs/msg/CompressedImage", 10),
        rg.Topic("/cam2/image/compressed", "sensor_msgs/msg/CompressedImage", 10),
    ]
    g = rg.guess_roles(topics)
    assert g.roles["face_image"] == "/cam0/image/compressed"
    assert g.roles["hand_image"] == "/cam1/image/compressed"
    assert g.why["face_image"] == "no face hint in /cam0: by elimination (the cameras sort /cam0, /cam1, /cam2)"  # noqa: E501
    assert g.notes[0] == "camera(s) not used: /cam2/image/compressed"


def test_the_other_labs_bag(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["roles", str(BAG)]) == 0
    out = capsys.readouterr().out
    roles = _load(out)
    assert roles == Roles(
        hand_image="/raspicam_node/image/compressed", hand_info="/raspicam_node/camera_info"
    )
    assert "taken for the hand camera (hand-track); move it to face_image for head pose" in out
    assert "# not filled: face_image, face_info, joints, glove, trials, tf_static, tf\n" in out
    assert "# stages switched off: ee-labels, glove, head-pose\n" in out
    assert "# note: hand_track.camera_frame: raspicam (the frame_id of /raspicam_node/" in out


def test_an_unreadable_file_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not a recording")
    assert main(["roles", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "x.mcap" in err[0]


HOSTILE = [
    "/cam #1/image/compressed", "/a: b/image/compressed", "*alias", "&anchor", "!tag",
    "{x: 1}", "/tab\there/image", "/nul\0/image", "/new\nhand_track: {}\n/image",
    "/ls\u2028/image", "'quote\"", "- dash", "[list]", "%percent", "@at", "`tick`",
]


@pytest.mark.parametrize("topic", HOSTILE)
def test_a_hostile_topic_name_comes_back_from_the_yaml_as_it_was(topic: str) -> None:
    g = rg.Guess(roles={"hand_image": topic, "joints": "/joint_states"},
                 why={"hand_image": f"name hint in {topic}"},
                 notes=[f"hand_track.camera_frame: {topic} (the frame_id of {topic})"])
    block = rg.render(g, f"rec {topic}.mcap")
    data = yaml.safe_load(block)
    assert set(data) == {"roles"}  # no key injected at the top level
    assert data["roles"]["hand_image"] == topic and data["roles"]["joints"] == "/joint_states"
    assert _load(block).hand_image == topic
    assert all(line == "roles:" or line.startswith(("#", "  ")) for line in block.splitlines())


def test_a_depth_stream_is_never_taken_for_a_camera(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "depth.mcap"
    depth = Image(T0, T0, "depth_optical", 2, 2, "16UC1", 0, 4, bytes(8))
    with RecordingWriter(rec) as w:
        w.write("/camera/depth/image_raw", depth)
        w.write("/camera/color/image_raw", _raw("color_optical"))
    assert main(["roles", str(rec)]) == 0
    out = capsys.readouterr().out
    assert _load(out).hand_image == "/camera/color/image_raw"
    assert ("# note: left out /camera/depth/image_raw: a depth stream (16UC1), not a camera "
            "image") in out
    only_depth = tmp_path / "only.mcap"
    with RecordingWriter(only_depth) as w:
        w.write("/camera/depth/image_raw", depth)
    assert main(["roles", str(only_depth)]) == 0
    out = capsys.readouterr().out
    assert "# hand_image: not found (hand-track is switched off)" in out and "left out" in out
