"""head_pose stage on a tiny written recording: rows, drops, neutral offset, determinism, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages.core import tf as tfm
from stages.core.errors import MissingRoleError, ParamsError
from stages.io.records import CameraInfo, CompressedImage, Image, Text, TFMessage, Transform
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.pipeline import head_pose as hp
from stages.sim import render

FPS_NS = 33_333_333
T0 = 1_700_000_000_000_000_000
# (roll, pitch, yaw) degrees: 4 neutral frames, then a turn
POSES = [(2.0, 3.0, -1.0)] * 4 + [
    (2.0, 3.0, 9.0),
    (2.0, 8.0, 19.0),
    (2.0, 13.0, 24.0),
    (2.0, 3.0, -21.0),
]


def _info(k: np.ndarray, t: int) -> CameraInfo:
    p = (*k[0], 0.0, *k[1], 0.0, *k[2], 0.0)
    return CameraInfo(
        t,
        t,
        "camera_a_optical",
        480,
        640,
        "plumb_bob",
        (0.0,) * 5,
        tuple(k.ravel()),
        (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),
        p,
    )


def _write(
    path: Path,
    *,
    with_info: bool = True,
    trial_at: int | None = None,
    tf: tuple[str, TFMessage] | None = None,
) -> Path:
    rng = np.random.default_rng(3)
    k = render.camera_matrix()
    with RecordingWriter(path) as w:
        if tf is not None:
            w.write(*tf)
        if with_info:
            w.write("/camera_a/camera_info", _info(k, T0))
        if trial_at is not None:
            ev = json.dumps({"trial": 1, "event": "start"})
            w.write("/trial", Text(trial_at, trial_at, ev), log_time=trial_at)
        t = T0
        for roll, pitch, yaw in POSES:
            img = render.face_image(roll, pitch, yaw, distance_m=0.7, k=k, rng=rng)
            w.write(
                "/camera_a/image/compressed",
                CompressedImage(t, t, "camera_a_optical", "jpeg", render.encode_jpeg(img, 90)),
            )
            t += FPS_NS
        # a frame with no face, a corrupt JPEG, a raw Image whose data is too short
        empty = render.encode_jpeg(render.plain_background(), 90)
        w.write("/camera_a/image/compressed", CompressedImage(t, t, "cam", "jpeg", empty))
        t += FPS_NS
        bad = b"\xff\xd8\xff\xe0" + bytes(200) + b"\xff\xd9"
        w.write("/camera_a/image/compressed", CompressedImage(t, t, "cam", "jpeg", bad))
    return path


def _params(**kw: object) -> hp.HeadPoseParams:
    base = {"workers": 1, "chunk_frames": 4, "neutral_window_s": 0.12}
    base.update(kw)
    return hp.HeadPoseParams(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("hp") / "s.mcap")


def test_rows_drops_and_neutral(recording: Path) -> None:
    df, m = hp.head_pose(recording, _params(), Roles())
    assert df.height == len(POSES) + 1  # the corrupt JPEG is dropped, the empty frame is a row
    assert m["rows_in"] == len(POSES) + 2
    assert m["dropped"] == {"corrupt_compressed_image": 1}
    assert df["time_ns"].is_sorted()
    assert df["face_found"].to_list() == [True] * len(POSES) + [False]
    truth = np.array(POSES)
    raw = df.select("roll_raw", "pitch_raw", "yaw_raw").to_numpy()[: len(POSES)]
    assert np.median(np.abs(raw - truth)) < 2.0
    # neutral = the first 4 frames' pose: the relative angles start near zero and follow the turn
    rel = df.select("roll", "pitch", "yaw").to_numpy()[: len(POSES)]
    assert np.all(np.abs(rel[:4]) < 1.5)
    assert abs(rel[5, 2] - 20.0) < 3.0 and abs(rel[5, 1] - 5.0) < 3.0
    assert m["neutral"]["frames"] == 4 and m["neutral"]["method"] == "first_seconds"
    assert abs(m["neutral"]["yaw_deg"] - (-1.0)) < 2.0
    assert df["reproj_err_px"].drop_nulls().max() < 5.0


def test_two_workers_give_the_same_table(recording: Path) -> None:
    a, _ = hp.head_pose(recording, _params(workers=1), Roles())
    b, _ = hp.head_pose(recording, _params(workers=2), Roles())
    assert a.equals(b)


@pytest.mark.parametrize("batch", [2, 3])
def test_chunks_tracked_side_by_side_give_the_same_table(recording: Path, batch: int) -> None:
    """landmark_batch chunks per task, crops batched: the table of one chunk at a time."""
    a, ma = hp.head_pose(recording, _params(chunk_frames=2, landmark_batch=1), Roles())
    b, mb = hp.head_pose(recording, _params(chunk_frames=2, landmark_batch=batch), Roles())
    assert a.equals(b) and ma == mb
    assert ma["redetections"] == 5  # every 2-frame chunk starts on the detector; the empty frame
    assert ma["face_found"] == len(POSES)


def test_cli_writes_table_and_metrics(recording: Path, tmp_path: Path) -> None:
    from stages.cli import main

    params = tmp_path / "params.yaml"
    params.write_text("roles: {}\nhead_pose: {workers: 1, chunk_frames: 8, neutral: none}\n")
    out = tmp_path / "out" / "s.parquet"
    assert main(["head-pose", str(recording), "-o", str(out), "--params", str(params)]) == 0
    df = pl.read_parquet(out)
    assert df.columns[:2] == ["time_ns", "face_found"]
    m = json.loads((tmp_path / "out" / "s.metrics.json").read_text())
    assert m["rows_kept"] == df.height and m["neutral"]["method"] == "none"
    np.testing.assert_allclose(df["yaw"].drop_nulls(), df["yaw_raw"].drop_nulls())


def test_missing_camera_info_is_an_error_unless_params_give_intrinsics(tmp_path: Path) -> None:
    rec = _write(tmp_path / "noinfo.mcap", with_info=False)
    with pytest.raises(MissingRoleError, match="face_info"):
        hp.head_pose(rec, _params(), Roles())
    k = render.camera_matrix()
    df, m = hp.head_pose(rec, _params(intrinsics=(k[0, 0], k[1, 1], k[0, 2], k[1, 2])), Roles())
    assert m["intrinsics_source"] == "params" and df["face_found"].sum() == len(POSES)


def test_malformed_raw_image_is_counted(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    k = render.camera_matrix()
    with RecordingWriter(path) as w:
        w.write("/camera_a/camera_info", _info(k, T0))
        w.write(
            "/camera_a/image/compressed", Image(T0, T0, "cam", 480, 640, "rgb8", 0, 1920, bytes(30))
        )
    df, m = hp.head_pose(path, _params(), Roles())
    assert df.height == 0 and m["dropped"] == {"image_size_mismatch": 1}


def test_jump_flags_single_frame_outlier() -> None:
    ang = np.zeros((7, 3))
    ang[3] = [0.0, 0.0, 40.0]
    flags = hp.jump_flags(ang, np.ones(7, dtype=bool), 15.0, 2)
    assert flags.tolist() == [False, False, False, True, False, False, False]


BAGS = Path(__file__).resolve().parent.parent / "data" / "external" / "ros-bags"


@pytest.mark.parametrize(
    ("topic", "reason"),
    [
        ("/test/sensor_msgs/image", "image_size_mismatch"),
        ("/test/sensor_msgs/compressed_image", "corrupt_compressed_image"),
    ],
)
def test_real_malformed_images_are_counted_not_fatal(
    topic: str, reason: str, tmp_path: Path
) -> None:
    """rosbags-rs test bag: a 640x480 rgb8 Image with 30 bytes, a 10-byte 'jpeg'."""
    bag = BAGS / "rosbags-rs" / "test_bag_mcap"
    roles = Roles(face_image=topic, face_info="/test/sensor_msgs/camera_info")
    df, m = hp.head_pose(bag, _params(), roles)
    assert df.height == 0 and m["rows_in"] == 2 and m["dropped"] == {reason: 2}
    from stages.core.schema import write_table

    write_table(df, "head_pose", tmp_path / "empty.parquet")  # an empty table is still valid


def test_real_webcam_face_in_a_bag() -> None:
    """rosbag2.js sample.db3: a real webcam photo of a face, as raw bgr8 Image and as JPEG."""
    bag = BAGS / "rosbag2.js" / "sample.db3"
    for topic in ("/image", "/image/compressed"):
        df, m = hp.head_pose(
            bag, _params(intrinsics=(600.0, 600.0, 320.0, 240.0)), Roles(face_image=topic)
        )
        assert m["dropped"] == {} and df["face_found"].to_list() == [True]
        assert df["reproj_err_px"][0] < 5.0
        assert abs(df["yaw_raw"][0]) < 30.0 and abs(df["pitch_raw"][0]) < 30.0


def test_neutral_before_first_trial(tmp_path: Path) -> None:
    rec = _write(tmp_path / "trial.mcap", trial_at=T0 + 2 * FPS_NS + FPS_NS // 2)
    df, m = hp.head_pose(rec, _params(neutral_window_s=10.0), Roles())
    assert m["neutral"]["method"] == "before_first_trial" and m["neutral"]["frames"] == 3
    assert np.all(np.abs(df.select("roll", "pitch", "yaw").to_numpy()[:3]) < 1.5)
    with pytest.raises(ParamsError, match="neutral"):
        hp.head_pose(rec, _params(neutral="mean"), Roles())


def test_face_camera_pose_is_recorded_from_tf_static_tf_or_params(
    recording: Path, tmp_path: Path
) -> None:
    """Head pose stays in the camera frame; the camera's pose in base_link goes to metrics."""
    _df, m = hp.head_pose(recording, _params(), Roles())
    assert m["extrinsics_source"] is None and m["camera_pose"]["translation"] is None
    assert "head_pose.extrinsics" in m["camera_pose"]["why"]
    ext = tfm.Extrinsics((1.0, 0.0, 0.5), (0.0, 0.0, 0.7071068, 0.7071068))
    _df, m = hp.head_pose(recording, _params(extrinsics=ext), Roles())
    assert m["extrinsics_source"] == "params"
    assert m["camera_pose"]["rotation_xyzw"] == pytest.approx([0, 0, 0.7071068, 0.7071068])
    hops = (  # base_link -> table -> camera_a_optical, the second hop published reversed
        Transform(T0, "base_link", "table", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        Transform(T0, "camera_a_optical", "table", (0.0, 0.0, -0.5), (0.0, 0.0, 0.0, 1.0)),
    )
    for topic, source in (("/tf_static", "tf_static"), ("/tf", "tf")):
        rec = _write(tmp_path / f"{source}.mcap", tf=(topic, TFMessage(T0, T0, hops)))
        df, m = hp.head_pose(rec, _params(extrinsics=ext), Roles())
        assert m["extrinsics_source"] == source and df["face_found"].sum() == len(POSES)
        assert m["camera_pose"]["translation"] == pytest.approx([1.0, 0.0, 0.5])
        assert m["camera_pose"]["rotation_xyzw"] == pytest.approx([0.0, 0.0, 0.0, 1.0])
