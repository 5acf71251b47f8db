"""The simulate command: every topic at its rate as real ROS 2 messages, truth, same bytes."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from stages.cli import main
from stages.core.params import load_section
from stages.io.roles import Roles
from stages.kinematics import ur5
from stages.pipeline.sample import SampleParams, config, simulate
from stages.sim.config import SimConfig
from stages.sim.session import SessionSpec, simulate_session

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "params.yaml"


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sample")
    rc = main(
        [
            "simulate",
            str(out),
            "--small",
            "--participants",
            "1",
            "--trials",
            "2",
            "--workers",
            "1",
            "--preset",
            "clean",
            "--params",
            str(PARAMS),
        ]
    )
    assert rc == 0
    return out


def _read(path: Path) -> dict[str, list[tuple[object, object, object]]]:
    out: dict[str, list[tuple[object, object, object]]] = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out[channel.topic].append((schema.name, message, decoded))
    return out


def _stamps(msgs: list[tuple[object, object, object]]) -> np.ndarray:
    h = [m[2].header.stamp for m in msgs]  # type: ignore[attr-defined]
    return np.array([s.sec * 1_000_000_000 + s.nanosec for s in h], dtype=np.int64)


def test_reach_session_has_every_topic_at_its_rate(sample: Path) -> None:
    msgs = _read(sample / "p01-reach.mcap")
    r = Roles()
    types = {t: {m[0] for m in v} for t, v in msgs.items()}
    assert types == {
        r.face_image: {"sensor_msgs/msg/CompressedImage"},
        r.face_info: {"sensor_msgs/msg/CameraInfo"},
        r.hand_image: {"sensor_msgs/msg/CompressedImage"},
        r.hand_info: {"sensor_msgs/msg/CameraInfo"},
        r.joints: {"sensor_msgs/msg/JointState"},
        r.glove: {"std_msgs/msg/String"},
        r.trials: {"std_msgs/msg/String"},
        r.tf_static: {"tf2_msgs/msg/TFMessage"},
    }
    for topic, hz in ((r.face_image, 30), (r.hand_image, 30), (r.face_info, 30), (r.joints, 125)):
        d = np.diff(_stamps(msgs[topic]))
        assert abs(np.median(d) - 1e9 / hz) < 1.0 and d.min() > 0, topic
    glove_logs = np.array([m[1].log_time for m in msgs[r.glove]])  # type: ignore[attr-defined]
    assert abs(np.median(np.diff(glove_logs)) - 1e7) < 2.1e6
    img = msgs[r.hand_image][0][2]
    frame = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)  # type: ignore[attr-defined]
    assert img.format == "jpeg" and frame.shape == (480, 640, 3)  # type: ignore[attr-defined]
    info = msgs[r.hand_info][0][2]
    assert info.width == 640 and info.k[2] == pytest.approx(319.5)  # type: ignore[attr-defined]
    (tf,) = msgs[r.tf_static]
    assert [t.child_frame_id for t in tf[2].transforms] == ["camera_a_optical", "camera_b_optical"]  # type: ignore[attr-defined]
    js = msgs[r.joints][0][2]
    assert list(js.name) != list(ur5.JOINT_NAMES) and sorted(js.name) == sorted(ur5.JOINT_NAMES)  # type: ignore[attr-defined]
    events = [json.loads(m[2].data) for m in msgs[r.trials]]  # type: ignore[attr-defined]
    assert events == [
        {"trial": 1, "event": "start"},
        {"trial": 1, "event": "end"},
        {"trial": 2, "event": "start"},
        {"trial": 2, "event": "end"},
    ]
    frame0 = json.loads(msgs[r.glove][0][2].data)  # type: ignore[attr-defined]
    assert frame0["version"] == 3 and frame0["scene"]["actors"][0]["meta"]["hasGloves"] is True


def test_poses_session_has_glove_and_pose_events(sample: Path) -> None:
    msgs = _read(sample / "p01-poses.mcap")
    r = Roles()
    assert set(msgs) == {r.glove, r.trials, r.tf_static}
    events = [json.loads(m[2].data) for m in msgs[r.trials]]  # type: ignore[attr-defined]
    starts = [(e["pose"], e["repetition"]) for e in events if e["event"] == "start"]
    assert starts == [(1, 1), (1, 2), (2, 1), (2, 2)]


def test_truth_matches_the_recording(sample: Path) -> None:
    truth = pl.read_parquet(sample / "truth" / "p01-reach.parquet")
    msgs = _read(sample / "p01-reach.mcap")
    counts = dict(truth.group_by("stream").len().iter_rows())
    r = Roles()
    assert counts == {
        "face": len(msgs[r.face_image]),
        "hand": len(msgs[r.hand_image]),
        "joints": len(msgs[r.joints]),
        "glove": len(msgs[r.glove]),
        "trial": 2,
    }
    joints = truth.filter(pl.col("stream") == "joints")
    # truth tool0 = FK of the joints in the messages, matched by name
    js = msgs[r.joints][100][2]
    q = ur5.joint_vector(js.name, js.position)  # type: ignore[attr-defined]
    np.testing.assert_allclose(joints.row(100, named=True)["tool0_x_m"], ur5.fk(q)[0], atol=1e-9)
    trials = truth.filter(pl.col("stream") == "trial")
    for tr in trials.iter_rows(named=True):
        d = np.linalg.norm(
            [
                tr["end_x_m"] - tr["label_x_m"],
                tr["end_y_m"] - tr["label_y_m"],
                tr["end_z_m"] - tr["label_z_m"],
            ]
        )
        assert 0.01 <= d <= 0.02
        assert 100e6 <= tr["reach_onset_ns"] - tr["head_onset_ns"] <= 300e6
    glove = truth.filter(pl.col("stream") == "glove")["shadow_deg"]
    assert glove.list.len().unique().to_list() == [24]


def test_marker_is_detected_in_rendered_hand_frames(sample: Path) -> None:
    truth = pl.read_parquet(sample / "truth" / "p01-reach.parquet").filter(
        pl.col("stream") == "hand"
    )
    msgs = _read(sample / "p01-reach.mcap")[Roles().hand_image]
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    marker_id = load_section(SampleParams, "sample", PARAMS).marker_id
    found, errs, tried = 0, [], 0
    for i in range(0, len(msgs), 4):
        row = truth.row(i, named=True)
        if not row["marker_in_view"] or row["blur_px"] > 3:
            continue
        tried += 1
        gray = cv2.imdecode(np.frombuffer(msgs[i][2].data, np.uint8), cv2.IMREAD_GRAYSCALE)  # type: ignore[attr-defined]
        corners, ids, _ = det.detectMarkers(gray)
        if ids is not None and marker_id in ids.ravel():
            found += 1
            c = corners[list(ids.ravel()).index(marker_id)].reshape(4, 2).mean(0)
            errs.append(np.hypot(c[0] - row["marker_u_px"], c[1] - row["marker_v_px"]))
    assert tried >= 20 and found / tried > 0.9
    assert np.median(errs) < 1.0 and max(errs) < 3.0


def test_same_seed_same_bytes_any_workers(tmp_path: Path) -> None:
    p = replace(load_section(SampleParams, "sample", PARAMS), preset="clean")
    cfg = config(p, Roles())
    spec = SessionSpec("p01-reach", "reach", 1, trials=1)
    a = simulate_session(spec, cfg, tmp_path / "a")
    b = simulate_session(spec, cfg, tmp_path / "b")
    assert a == b
    for rel in ("p01-reach.mcap", "truth/p01-reach.parquet"):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()
    poses = SessionSpec("p01-poses", "poses", 1, poses=1, repetitions=1)
    simulate_session(poses, cfg, tmp_path / "a")
    other = config(p.__class__(**{**p.__dict__, "seed": p.seed + 1}), Roles())
    simulate_session(poses, other, tmp_path / "c")
    assert (tmp_path / "c" / "p01-poses.mcap").read_bytes() != (
        tmp_path / "a" / "p01-poses.mcap"
    ).read_bytes()
    # poses sessions through the pool: the same bytes with 1 or 2 workers
    small = p.__class__(
        **{**p.__dict__, "participants": 2, "trials": 0, "poses": 1, "repetitions": 1}
    )
    simulate(small.__class__(**{**small.__dict__, "workers": 1}), Roles(), tmp_path / "w1")
    simulate(small.__class__(**{**small.__dict__, "workers": 2}), Roles(), tmp_path / "w2")
    for name in ("p01-poses.mcap", "p02-poses.mcap", "truth/p02-poses.parquet"):
        assert (tmp_path / "w1" / name).read_bytes() == (tmp_path / "w2" / name).read_bytes()


def test_bad_params_give_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(tmp_path), "--participants", "0", "--params", str(PARAMS)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: sample: need participants >= 1")


# sha256 of p03-reach.mcap (2 trials), clean preset: the bytes of the simulator before the lab
# preset (commit 6be7f1f) until issue 13's faster rendering (one light-and-noise pass, the face
# mesh re-rendered only when a warp of the last render is off by 0.5 px) changed them; then
# OpenCV's baseline code on one thread (stages.sim.portable) made them the same on every CPU:
# the pin before that (cafd08b3...) held on the machine that wrote it, not on an AVX2-only EPYC
CLEAN_P03_SHA256 = "258f08bfcfa9b2c7e0076201f2f6edf4a61268e23b9a2933f3a67d537ad31bf4"


def clean_p03_sha256(clean: SimConfig, out: Path, threads: bool = True) -> str:
    """Simulate p03-reach (2 trials) with `clean` into out; return the sha256 of its MCAP."""
    import hashlib

    simulate_session(SessionSpec("p03-reach", "reach", 3, trials=2), clean, out, threads=threads)
    return hashlib.sha256((out / "p03-reach.mcap").read_bytes()).hexdigest()


def test_clean_preset_gives_the_bytes_of_before_the_lab_preset(tmp_path: Path) -> None:
    p = load_section(SampleParams, "sample", PARAMS)
    assert p.preset == "lab" and config(p, Roles()).lab == p.lab  # lab is the default
    assert config(p, Roles()).exposure_s == p.lab.exposure_s
    clean = config(replace(p, preset="clean"), Roles())
    assert clean.lab is None and clean.exposure_s == p.exposure_s
    assert clean_p03_sha256(clean, tmp_path) == CLEAN_P03_SHA256
    truth = pl.read_parquet(tmp_path / "truth" / "p03-reach.parquet")
    cams = truth.filter(pl.col("stream").is_in(["face", "hand"]))
    assert not cams["dropped"].any() and (cams["stamp_error_ns"] == 0).all()
    assert (cams["light_gain"] == 1.0).all()
    hand = truth.filter(pl.col("stream") == "hand")
    assert (hand["marker_occluded"] == 0).all() and hand["marker_visible"].all()


def test_preset_from_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "params.yaml"
    bad.write_text(PARAMS.read_text().replace("  preset: lab ", "  preset: dusty ", 1))
    assert main(["simulate", str(tmp_path / "x"), "--small", "--params", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sample.preset: must be one of" in err[0]
    argv = ["simulate", str(tmp_path / "y"), "--small", "--trials", "0", "--participants", "1"]
    assert main([*argv, "--preset", "clean", "--params", str(bad)]) == 1  # the file is checked
    assert main([*argv, "--preset", "clean", "--params", str(PARAMS)]) == 0
    truth = pl.read_parquet(tmp_path / "y" / "truth" / "p01-poses.parquet")
    assert not truth.filter(pl.col("stream") == "glove")["dropped"].any()  # clean: no gaps


def test_the_bytes_do_not_depend_on_the_callers_opencv(tmp_path: Path) -> None:
    """OpenCV's SIMD paths and its stripes per thread round differently: the simulator draws with
    its baseline code on one thread, whatever the caller set, and gives the caller's back."""
    p = load_section(SampleParams, "sample", PARAMS)
    clean = config(replace(p, preset="clean"), Roles())
    before = cv2.useOptimized(), cv2.getNumThreads()
    digests = []
    try:
        for optimized, threads in ((True, 4), (False, 1)):
            cv2.setUseOptimized(optimized)
            cv2.setNumThreads(threads)
            digests.append(clean_p03_sha256(clean, tmp_path / f"{optimized}-{threads}"))
            assert (cv2.useOptimized(), cv2.getNumThreads()) == (optimized, threads)
    finally:
        cv2.setUseOptimized(before[0])
        cv2.setNumThreads(before[1])
    assert digests == [CLEAN_P03_SHA256, CLEAN_P03_SHA256]


def test_camera_threads_give_the_same_bytes(tmp_path: Path) -> None:
    clean = config(replace(load_section(SampleParams, "sample", PARAMS), preset="clean"), Roles())
    assert clean_p03_sha256(clean, tmp_path / "plain", threads=False) == CLEAN_P03_SHA256



def test_progress_counts_every_camera_image_and_each_session(
    tmp_path: Path, progress_lines: list[Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """2 workers: the shared count reaches every image written; one line as each session ends."""
    bars = progress_lines
    p = load_section(SampleParams, "sample", PARAMS)
    p = replace(p, participants=2, trials=1, poses=1, repetitions=1, workers=2)
    summaries = simulate(p, Roles(), tmp_path)
    roles = Roles()
    images = sum(n for s in summaries for t, n in s["messages"].items()
                 if t in (roles.face_image, roles.hand_image))  # fmt: skip
    assert len(bars) == 1 and bars[0].n == images > 100
    err = capsys.readouterr().err.splitlines()
    ended = sorted(line for line in err if " written (" in line)
    names = sorted(s["session"] for s in summaries)
    n = len(names)
    assert len(ended) == n >= 3 and any("reach" in name for name in names)
    assert sorted(line.split("] ")[1].split(" ")[0] for line in ended) == names
    counts = {line.split("]")[0] for line in ended}
    assert counts == {f"simulate: [{k}/{n}" for k in range(1, n + 1)}
    assert any(line.startswith("simulate: ") and "images/s" in line for line in err)
