"""hand_track stage on tiny written recordings: base_link positions, drops, outliers, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages.core import geometry
from stages.core import tf as tfm
from stages.core.errors import MissingRoleError, RecordingError
from stages.io.records import CameraInfo, CompressedImage, TFMessage, Transform
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.pipeline import hand_track as ht
from stages.sim import render

FPS_NS = 33_333_333
T0 = 1_700_000_000_000_000_000
R_BASE_CAM = geometry.rz(90.0) @ geometry.rx(-120.0)  # a camera looking down at the table
T_BASE_CAM = np.array([0.4, -0.6, 0.8])
R_CAM_MARKER = geometry.rx(180.0 + 15.0)  # printed face toward the camera, tilted


def _info(k: np.ndarray, t: int) -> CameraInfo:
    p = (*k[0], 0.0, *k[1], 0.0, *k[2], 0.0)
    return CameraInfo(
        t,
        t,
        "camera_b_optical",
        480,
        640,
        "plumb_bob",
        (0.0,) * 5,
        tuple(k.ravel()),
        (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),
        p,
    )


def _tf(t: int) -> TFMessage:
    q = tuple(geometry.matrix_to_quat(R_BASE_CAM))
    mid = Transform(t, "base_link", "camera_b_link", (0.4, -0.6, 0.0), (0.0, 0.0, 0.0, 1.0))
    opt = Transform(t, "camera_b_link", "camera_b_optical", (0.0, 0.0, 0.8), q)  # type: ignore[arg-type]
    return TFMessage(t, t, (mid, opt))


def _cam_points(n: int) -> np.ndarray:
    """Marker centres in the camera frame: a slow sweep 0.4 -> 0.9 m away (metres)."""
    s = np.linspace(0.0, 1.0, n)
    return np.column_stack([-0.08 + 0.16 * s, 0.05 - 0.1 * s, 0.4 + 0.5 * s])


def _write(
    path: Path,
    pts: np.ndarray,
    *,
    info: bool = True,
    tf: bool | str = True,
    extra: list[bytes] | None = None,
) -> Path:
    """Write the marker at camera-frame points; tf: True | "/tf_static" | "/tf" (1 s period)."""
    rng = np.random.default_rng(4)
    k = render.camera_matrix()
    with RecordingWriter(path) as w:
        if info:
            w.write("/camera_b/camera_info", _info(k, T0))
        if tf:
            topic = tf if isinstance(tf, str) else "/tf_static"
            for j in range(1 + (topic == "/tf") * (len(pts) * FPS_NS // 1_000_000_000)):
                w.write(topic, _tf(T0 + j * 1_000_000_000))
        t = T0
        for p in pts:
            img = render.marker_image(R_CAM_MARKER, p, k=k, rng=rng)
            w.write(
                "/camera_b/image/compressed",
                CompressedImage(t, t, "camera_b_optical", "jpeg", render.encode_jpeg(img, 92)),
            )
            t += FPS_NS
        for data in extra or []:
            w.write("/camera_b/image/compressed", CompressedImage(t, t, "cam", "jpeg", data))
            t += FPS_NS
    return path


def _params(**kw: object) -> ht.HandTrackParams:
    base: dict[str, object] = {"workers": 1, "chunk_frames": 4}
    base.update(kw)
    return ht.HandTrackParams(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    empty = render.encode_jpeg(render.plain_background(), 90)
    corrupt = b"\xff\xd8\xff\xe0" + bytes(100) + b"\xff\xd9"
    return _write(tmp_path_factory.mktemp("ht") / "s.mcap", _cam_points(10), extra=[empty, corrupt])


def test_positions_in_base_link(recording: Path) -> None:
    df, m = ht.hand_track(recording, _params(), Roles())
    assert m["rows_in"] == 12 and m["rows_kept"] == 11
    assert m["dropped"] == {"corrupt_compressed_image": 1}
    assert df["detected"].to_list() == [True] * 10 + [False]
    assert df["marker_id"].drop_nulls().unique().to_list() == [7]
    truth = _cam_points(10) @ R_BASE_CAM.T + T_BASE_CAM
    got = df.select("x", "y", "z").to_numpy()[:10]
    err_mm = np.linalg.norm(got - truth, axis=1) * 1000
    assert np.median(err_mm) < 5.0 and err_mm.max() < 15.0, err_mm
    assert m["rejected_by_speed_limit"] == 0


def test_two_workers_give_the_same_table(recording: Path) -> None:
    a, _ = ht.hand_track(recording, _params(workers=1), Roles())
    b, _ = ht.hand_track(recording, _params(workers=2), Roles())
    assert a.equals(b)


def test_cli_writes_table_and_metrics(recording: Path, tmp_path: Path) -> None:
    from stages.cli import main

    params = tmp_path / "params.yaml"
    params.write_text("roles: {}\nhand_track: {workers: 1}\n")
    out = tmp_path / "s.parquet"
    assert main(["hand-track", str(recording), "-o", str(out), "--params", str(params)]) == 0
    assert pl.read_parquet(out).height == 11
    assert json.loads((tmp_path / "s.metrics.json").read_text())["detected"] == 10


def test_missing_camera_info_and_tf(tmp_path: Path) -> None:
    rec = _write(tmp_path / "noinfo.mcap", _cam_points(2), info=False)
    with pytest.raises(MissingRoleError, match="hand_info"):
        ht.hand_track(rec, _params(), Roles())
    k = render.camera_matrix()
    df, m = ht.hand_track(rec, _params(intrinsics=(k[0, 0], k[1, 1], k[0, 2], k[1, 2])), Roles())
    assert m["intrinsics_source"] == "params" and df["detected"].all()
    rec = _write(tmp_path / "notf.mcap", _cam_points(1), tf=False)
    three_ways = (
        r"no pose of camera_b_optical in base_link: give it on /tf_static \(roles.tf_static\) "
        r"or /tf \(roles.tf\), or as hand_track.extrinsics \{translation: \[x, y, z\], "
        r"rotation_xyzw: \[x, y, z, w\]\} in params.yaml \(frames present: none\)"
    )
    with pytest.raises(RecordingError, match=three_ways):
        ht.hand_track(rec, _params(), Roles())
    frames = r"no pose of cam_x in base_link: .*frames present: base_link, camera_b_link, camera_b_"
    with pytest.raises(RecordingError, match=frames):
        ht.hand_track(
            recording_path := _write(tmp_path / "x.mcap", _cam_points(1)),
            _params(camera_frame="cam_x"),
            Roles(),
        )
    assert recording_path.exists()


def test_speed_filter_rejects_single_jump_and_reanchors() -> None:
    t = np.arange(12) * FPS_NS
    xyz = np.zeros((12, 3))
    xyz[:, 0] = np.arange(12) * 0.01  # 0.3 m/s
    xyz[4] += [0.5, 0.0, 0.0]  # one impossible frame
    det = np.ones(12, dtype=bool)
    rej = ht.speed_filter(t, xyz, det, _params())
    assert rej.tolist() == [i == 4 for i in range(12)]
    # the first point is the outlier: 5 consistent points later the filter re-anchors
    xyz2 = np.zeros((12, 3))
    xyz2[0] = [1.0, 1.0, 1.0]
    rej2 = ht.speed_filter(t, xyz2, det, _params(reanchor_frames=5))
    assert rej2.tolist() == [False, True, True, True, True] + [False] * 7


def test_frame_pose_chains_and_inverts() -> None:
    tfs = _tf(0).transforms
    t = tfm.frame_pose(tfs, "base_link", "camera_b_optical")
    assert t is not None
    np.testing.assert_allclose(t[:3, :3], R_BASE_CAM, atol=1e-9)
    np.testing.assert_allclose(t[:3, 3], T_BASE_CAM, atol=1e-9)
    back = tfm.frame_pose(tfs, "camera_b_optical", "base_link")
    assert back is not None
    np.testing.assert_allclose(back @ t, np.eye(4), atol=1e-9)
    assert tfm.frame_pose(tfs, "base_link", "nowhere") is None


def _base_err_mm(df: pl.DataFrame, truth: np.ndarray) -> np.ndarray:
    got = df.select("x", "y", "z").to_numpy()[: len(truth)]
    return np.linalg.norm(got - truth, axis=1) * 1000


def test_camera_pose_from_tf_alone_equals_tf_static(recording: Path, tmp_path: Path) -> None:
    """The same chain on /tf (re-published each second) instead of /tf_static: same table."""
    static, ms = ht.hand_track(recording, _params(), Roles())
    rec = _write(tmp_path / "tf.mcap", _cam_points(40), tf="/tf")
    dyn, md = ht.hand_track(rec, _params(), Roles())
    assert ms["extrinsics_source"] == "tf_static" and md["extrinsics_source"] == "tf"
    assert md["camera_pose"] == ms["camera_pose"] | {"source": "tf"}
    assert md["no_camera_pose"] == 0 and md["detected"] == 40
    truth = _cam_points(40) @ R_BASE_CAM.T + T_BASE_CAM
    err = _base_err_mm(dyn, truth)
    assert np.median(err) < 5.0 and err.max() < 15.0, err
    # frame 0 is the same image as the static recording's first: the same base_link point
    np.testing.assert_allclose(
        dyn.select("x", "y", "z").to_numpy()[:1], static.select("x", "y", "z").to_numpy()[:1]
    )


def test_camera_pose_from_params_alone(tmp_path: Path) -> None:
    rec = _write(tmp_path / "p.mcap", _cam_points(10), tf=False)
    q = geometry.matrix_to_quat(R_BASE_CAM)
    ext = tfm.Extrinsics(tuple(T_BASE_CAM), tuple(q))
    df, m = ht.hand_track(rec, _params(extrinsics=ext), Roles())
    assert m["extrinsics_source"] == "params" and df["detected"].all()
    assert m["camera_pose"]["translation"] == pytest.approx(list(T_BASE_CAM), abs=1e-6)
    err = _base_err_mm(df, _cam_points(10) @ R_BASE_CAM.T + T_BASE_CAM)
    assert err.max() < 15.0, err
    # tf_static, when present, wins over params (a wrong extrinsic is then not used)
    wrong = tfm.Extrinsics((9.0, 9.0, 9.0), (0.0, 0.0, 0.0, 1.0))
    rec2 = _write(tmp_path / "both.mcap", _cam_points(1))
    _df, m2 = ht.hand_track(rec2, _params(extrinsics=wrong), Roles())
    assert m2["extrinsics_source"] == "tf_static"
    with pytest.raises(RecordingError, match=r"params hand_track.extrinsics: .*zero norm"):
        ht.hand_track(rec, _params(extrinsics=tfm.Extrinsics((0.0,) * 3, (0.0,) * 4)), Roles())


def test_params_extrinsics_load_from_yaml(tmp_path: Path) -> None:
    from stages.core.params import load_section

    f = tmp_path / "params.yaml"
    f.write_text(
        "hand_track:\n  extrinsics: {translation: [0.4, -0.6, 0.8], rotation_xyzw: [0, 0, 0, 1]}\n"
    )
    p = load_section(ht.HandTrackParams, "hand_track", f)
    assert p.extrinsics == tfm.Extrinsics((0.4, -0.6, 0.8), (0.0, 0.0, 0.0, 1.0))


def test_moving_camera_on_tf_is_looked_up_per_frame(tmp_path: Path) -> None:
    """A camera sliding 2 cm per frame along base x, published on /tf through a 3-hop chain.

    The marker stays put in base_link, so every frame must land on the same point; the first
    frame comes before the first /tf transform and has no base_link point.
    """
    rng = np.random.default_rng(5)
    k = render.camera_matrix()
    marker_base = R_BASE_CAM @ np.array([-0.05, 0.0, 0.6]) + T_BASE_CAM
    q = tuple(geometry.matrix_to_quat(R_BASE_CAM))
    n = 8
    with RecordingWriter(tmp_path / "moving.mcap") as w:
        w.write("/camera_b/camera_info", _info(k, T0))
        w.write(
            "/tf_static",  # base_link -> table static; the mount moves on /tf
            TFMessage(T0, T0, (Transform(T0, "base_link", "table", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),)),  # noqa: E501
        )
        for i in range(n):
            t = T0 + i * FPS_NS
            cam_t = T_BASE_CAM + np.array([0.02 * i, 0.0, 0.0])
            if i > 0:  # camera_b_mount in table, published the other way round (table in mount)
                inv = (-cam_t[0], -cam_t[1], -cam_t[2])
                w.write(
                    "/tf",
                    TFMessage(t, t, (
                        Transform(t, "camera_b_mount", "table", inv, (0.0, 0.0, 0.0, 1.0)),
                        Transform(t, "camera_b_mount", "camera_b_optical", (0.0, 0.0, 0.0), q),  # type: ignore[arg-type]
                    )),
                )  # fmt: skip
            p_cam = R_BASE_CAM.T @ (marker_base - cam_t)
            img = render.marker_image(R_CAM_MARKER, p_cam, k=k, rng=rng)
            w.write(
                "/camera_b/image/compressed",
                CompressedImage(t, t, "camera_b_optical", "jpeg", render.encode_jpeg(img, 92)),
            )
    df, m = ht.hand_track(tmp_path / "moving.mcap", _params(), Roles())
    assert m["extrinsics_source"] == "tf" and m["detected"] == n
    assert m["no_camera_pose"] == 1 and df["x"].to_list()[0] is None
    assert m["camera_pose"] == {"source": "tf", "translation": None, "rotation_xyzw": None}
    got = df.select("x", "y", "z").to_numpy()[1:]
    err = np.linalg.norm(got - marker_base, axis=1) * 1000
    assert err.max() < 10.0, err
    # had the first /tf pose been used throughout, the points would spread 2 cm per frame
    cam = df.select("cam_x", "cam_y", "cam_z").to_numpy()
    assert np.linalg.norm(cam[-1] - cam[1]) == pytest.approx(0.12, abs=0.01)


# Another lab's files (UbiquityRobotics/fiducials, BSD-3-Clause): their topic and frame names,
# DICT_5X5_1000, their lens distortion; tests/data/external/fiducials/SOURCES.md.
FID = Path(__file__).parent.parent / "data" / "external" / "fiducials"
FID_ROLES = Roles(
    hand_image="/raspicam_node/image/compressed", hand_info="/raspicam_node/camera_info"
)
FID_T0 = 1_491_682_361_073_137_962  # the bag's first message, ns
# truth: base_link -> table -> camera_mount -> raspicam, the middle hop published reversed
FID_HOPS = (
    geometry.transform(geometry.rz(90.0), np.array([0.8, 0.2, 0.0])),  # table in base_link
    geometry.transform(geometry.rx(-120.0), np.array([0.1, -0.3, 0.9])),  # mount in table
    geometry.transform(geometry.rz(-90.0), np.array([0.0, 0.03, 0.01])),  # optical in mount
)
FID_TRUTH = FID_HOPS[0] @ FID_HOPS[1] @ FID_HOPS[2]  # T_base_raspicam


def _transform(parent: str, child: str, m: np.ndarray, t: int) -> Transform:
    q = geometry.matrix_to_quat(m[:3, :3])
    return Transform(t, parent, child, tuple(m[:3, 3]), tuple(q))  # type: ignore[arg-type]


def _fid_chain(t: int) -> TFMessage:
    return TFMessage(t, t, (
        _transform("base_link", "table", FID_HOPS[0], t),
        _transform("camera_mount", "table", np.linalg.inv(FID_HOPS[1]), t),
        _transform("camera_mount", "raspicam", FID_HOPS[2], t),
    ))  # fmt: skip


def _fid_params(**kw: object) -> ht.HandTrackParams:
    base: dict[str, object] = {
        "workers": 1, "dictionary": "DICT_5X5_1000", "marker_size_m": 0.145,
        "camera_frame": "raspicam", "marker_id": 1,
    }  # fmt: skip
    base.update(kw)
    return ht.HandTrackParams(**base)  # type: ignore[arg-type]


def _fid_variant(path: Path, images: list[CompressedImage], info: CameraInfo, way: str) -> Path:
    """Write the lab's frames and CameraInfo, with the chain on /tf_static, on /tf, or nowhere."""
    with RecordingWriter(path) as w:
        w.write(FID_ROLES.hand_info, info)
        if way == "tf_static":
            w.write("/tf_static", _fid_chain(FID_T0))
        for i, img in enumerate(images):
            if way == "tf":  # re-published at 10 Hz from before the first frame
                w.write("/tf", _fid_chain(img.stamp - 50_000_000 - i))
            w.write(FID_ROLES.hand_image, img)
    return path


def _fid_extrinsics() -> tfm.Extrinsics:
    q = geometry.matrix_to_quat(FID_TRUTH[:3, :3])
    return tfm.Extrinsics(tuple(FID_TRUTH[:3, 3]), tuple(q))


@pytest.mark.parametrize("way", ["tf_static", "tf", "params"])
def test_real_photo_lands_on_the_lab_reference(way: str, tmp_path: Path) -> None:
    """tag_01_d7_14cm.png (1280x960, marker 1 of 0.145 m) in base_link within 1 mm of the lab's.

    The reference: the vertices the lab's aruco_detect test asserts, solved with the same
    IPPE_SQUARE and their intrinsics and distortion, then moved by the known chain.
    """
    import cv2

    from stages.vision import marker

    exp = json.loads((FID / "expected.json").read_text())
    ci = exp["camera_info"]
    k, d = np.array(ci["K"]).reshape(3, 3), np.array(ci["D"])
    vertices = np.array(exp["expected_vertices_px"]["tag_01_d7_14cm.png"]["1"])
    ok, _r, t_ref = cv2.solvePnP(
        marker.object_points(0.145), vertices.reshape(4, 1, 2), k, d, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    assert ok
    ref = FID_TRUTH[:3, :3] @ t_ref.ravel() + FID_TRUTH[:3, 3]
    info = CameraInfo(
        FID_T0, FID_T0, "raspicam", ci["height"], ci["width"], ci["distortion_model"],
        tuple(ci["D"]), tuple(ci["K"]), (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), tuple(ci["P"]),
    )  # fmt: skip
    png = (FID / "tag_01_d7_14cm.png").read_bytes()
    images = [
        CompressedImage(FID_T0 + (i + 1) * 100_000_000, FID_T0, "raspicam", "png", png)
        for i in range(3)
    ]
    rec = _fid_variant(tmp_path / f"{way}.mcap", images, info, way)
    p = _fid_params(extrinsics=_fid_extrinsics() if way == "params" else None)
    df, m = ht.hand_track(rec, p, FID_ROLES)
    assert m["extrinsics_source"] == way and m["intrinsics_source"] == "camera_info"
    assert df["detected"].to_list() == [True] * 3
    err_mm = np.linalg.norm(df.select("x", "y", "z").to_numpy() - ref, axis=1) * 1000
    assert err_mm.max() < 1.0, err_mm  # measured: 0.54 mm each way
    assert np.linalg.norm(ref - FID_TRUTH[:3, 3]) == pytest.approx(0.728, abs=0.001)


def test_real_ros1_bag_marker_map_matches_the_lab(tmp_path: Path) -> None:
    """aruco_images.bag read as the lab recorded it, and rewritten with /tf_static and /tf.

    The lab's map (fiducial_slam/test/create_map_aruco.xml) puts each marker relative to 111,
    tolerance 0.1 m (EPSILON in their map_test.py); distances from 111 do not depend on the
    camera's pose, and the three ways of giving it must agree to the micrometre.
    """
    from stages.io.reader import open_recording

    lab = {100: (-0.27, 0.82, -1.77), 103: (-1.86, -0.59, -1.04), 106: (0.22, 0.0, 0.0),
           107: (0.2, -0.28, 0.0), 110: (0.7, 0.05, 0.0), 112: (0.0, -0.3, 0.0)}  # fmt: skip
    bag = FID / "aruco_images.bag"
    with open_recording(bag) as rec:
        records = [r for _raw, r, _e in rec.decoded([FID_ROLES.hand_image, FID_ROLES.hand_info])]
    images = [r for r in records if isinstance(r, CompressedImage)]
    info = next(r for r in records if isinstance(r, CameraInfo))
    assert len(images) == 1 and images[0].frame_id == "raspicam"
    variants = {
        "params": bag,
        "tf_static": _fid_variant(tmp_path / "s.mcap", images, info, "tf_static"),
        "tf": _fid_variant(tmp_path / "d.mcap", images, info, "tf"),
    }
    got: dict[str, dict[int, np.ndarray]] = {}
    for way, path in variants.items():
        got[way] = {}
        for mid in (111, *lab):  # aruco_detect's default fiducial_len: 0.14 m
            p = _fid_params(marker_id=mid, marker_size_m=0.14, extrinsics=_fid_extrinsics())
            df, m = ht.hand_track(path, p, FID_ROLES)
            assert m["extrinsics_source"] == way and df["detected"].to_list() == [True]
            got[way][mid] = df.select("x", "y", "z").to_numpy()[0]
    for way in ("tf_static", "tf"):
        for mid, xyz in got[way].items():
            np.testing.assert_allclose(xyz, got["params"][mid], atol=1e-6)
    for mid, rel in lab.items():
        dist = np.linalg.norm(got["params"][mid] - got["params"][111])
        assert abs(dist - np.linalg.norm(rel)) < 0.1, (mid, dist)  # measured: 2-29 mm off


def test_zero_quaternion_in_the_middle_of_tf_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "badtf.mcap"
    k = render.camera_matrix()
    img = render.marker_image(R_CAM_MARKER, _cam_points(1)[0], k=k, rng=np.random.default_rng(1))
    jpeg = render.encode_jpeg(img, 92)
    with RecordingWriter(path) as w:
        w.write("/camera_b/camera_info", _info(k, T0))
        for i in range(3):
            t = T0 + i * FPS_NS
            msg = _tf(t)
            if i == 1:  # the hop to the optical frame loses its rotation for one message
                bad = msg.transforms[1]._replace(rotation=(0.0, 0.0, 0.0, 0.0))
                msg = msg._replace(transforms=(msg.transforms[0], bad))
            w.write("/tf", msg)
            w.write("/camera_b/image/compressed", CompressedImage(t, t, "c", "jpeg", jpeg))
    with pytest.raises(RecordingError, match=(
        r"badtf.mcap: the transform chain base_link -> camera_b_optical is not finite: transform "
        r"camera_b_link -> camera_b_optical has a quaternion of zero norm"
    )):  # fmt: skip
        ht.hand_track(path, _params(), Roles())
