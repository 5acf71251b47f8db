"""The lab preset: every effect is in the small lab sample, measured, and recorded in truth/."""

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
from stages.pipeline.sample import SampleParams, config
from stages.sim.session import SessionSpec, plan_of, simulate_session

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "params.yaml"
P = load_section(SampleParams, "sample", PARAMS)
LAB = P.lab
R = Roles()


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Simulate the --small sample with the project's params (preset lab)."""
    assert P.preset == "lab"  # the default
    out = tmp_path_factory.mktemp("lab")
    assert main(["simulate", str(out), "--small", "--workers", "2", "--params", str(PARAMS)]) == 0
    return out


def _read(path: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out[channel.topic].append((message, decoded))
    return out


def _stamp(decoded: Any) -> int:
    return int(decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec)


def _truth(sample: Path, session: str, stream: str) -> pl.DataFrame:
    t = pl.read_parquet(sample / "truth" / f"{session}.parquet")
    return t.filter(pl.col("stream") == stream).sort("time_ns")


REACH = ("p01-reach", "p02-reach")


def test_frames_dropped_1_to_3_percent_and_stamps_jitter(sample: Path) -> None:
    for session in REACH:
        msgs = _read(sample / f"{session}.mcap")
        for stream, topic in (("face", R.face_image), ("hand", R.hand_image)):
            truth = _truth(sample, session, stream)
            dropped = truth["dropped"].to_numpy()
            assert 0.01 <= dropped.mean() <= 0.03, (session, stream, dropped.mean())
            stamps = np.sort([_stamp(d) for _, d in msgs[topic]])
            kept = truth.filter(~pl.col("dropped"))
            assert np.array_equal(stamps, kept["time_ns"].to_numpy())  # never written, in truth
            err = truth["stamp_error_ns"].to_numpy() / 1e6
            assert 0.75 * LAB.stamp_jitter_ms <= err.std() <= 1.25 * LAB.stamp_jitter_ms
            assert np.abs(err).max() <= 3 * LAB.stamp_jitter_ms + 1e-6
            exposure = truth["time_ns"].to_numpy() - truth["stamp_error_ns"].to_numpy()
            assert np.abs(np.diff(exposure) - 1e9 / P.fps).max() <= 1  # the true grid stays
            assert np.diff(stamps).min() > 0
            logs = np.array([m.log_time for m, _ in msgs[topic]])
            assert np.all(logs > np.array([_stamp(d) for _, d in msgs[topic]]))


def test_joint_states_at_a_jittery_125_hz_inside_the_urdf_limits(sample: Path) -> None:
    arm = ur5.ur5()
    for session in REACH:
        states = [d for _, d in _read(sample / f"{session}.mcap")[R.joints]]
        stamps = np.array([_stamp(d) for d in states])
        period = np.diff(stamps) / 1e6
        assert abs(np.median(period) - 8.0) < 0.1 and period.min() > 0
        expect = np.sqrt(2) * LAB.joint_jitter_ms  # two independent stamps per period
        assert 0.8 * expect <= period.std() <= 1.2 * expect, period.std()
        q = np.array([ur5.joint_vector(d.name, d.position) for d in states])
        assert np.all((q >= arm.lower) & (q <= arm.upper))
        tool = _truth(sample, session, "joints").select("tool0_x_m", "tool0_y_m", "tool0_z_m")
        np.testing.assert_allclose(tool.to_numpy(), ur5.fk(q), atol=1e-9)


@pytest.mark.parametrize("preset", ["clean", "lab"])
def test_the_full_sample_plans_keep_the_elbow_inside_its_limits(preset: str) -> None:
    """All 5 x 66 planned reaches (the full sample; 5,166 states were past the elbow's pi)."""
    arm = ur5.ur5()
    cfg = config(replace(P, preset=preset), R)
    for i in range(1, P.participants + 1):
        plan = plan_of(SessionSpec(f"p{i:02d}-reach", "reach", i, trials=66), cfg)
        assert plan.robot is not None
        q, _ = plan.robot.joints(np.arange(0.0, plan.t_end, 1 / P.joint_rate_hz))
        assert np.all((q >= arm.lower) & (q <= arm.upper)), i
        for tr in plan.trials:  # the robot still reaches each label
            at = np.array([tr["reach_end_s"]])
            np.testing.assert_allclose(plan.robot.tool0(at)[0], tr["label"], atol=1e-6)


def test_glove_stream_has_gaps(sample: Path) -> None:
    for session in ("p01-reach", "p01-poses"):
        truth = _truth(sample, session, "glove")
        msgs = _read(sample / f"{session}.mcap")[R.glove]
        logs = np.sort([m.log_time for m, _ in msgs])
        kept = truth.filter(~pl.col("dropped"))["time_ns"].to_numpy()
        assert np.array_equal(logs, kept)
        gaps = np.diff(logs) / 1e9
        assert gaps.max() >= LAB.glove_gap_s[0]  # at least one gap, as long as the param says
        assert gaps.max() <= LAB.glove_gap_s[1] + 0.05
        assert truth["dropped"].sum() > 0
        assert json.loads(msgs[0][1].data)["version"] == 3


def test_head_turns_past_45_deg_toward_far_targets_in_some_trials(sample: Path) -> None:
    peaks, planned = [], []
    for session in REACH:
        face = _truth(sample, session, "face").drop_nulls("trial")
        peak = face.group_by("trial").agg(pl.col("head_yaw_deg").abs().max()).sort("trial")
        peaks += peak["head_yaw_deg"].to_list()
        trials = _truth(sample, session, "trial").sort("trial")
        planned += trials["head_turn_yaw_deg"].abs().to_list()
        far = face.filter(pl.col("head_yaw_deg").abs() > LAB.face_max_yaw_deg)
        assert not far["face_visible"].any()  # beyond the visibility yaw in truth
    assert sum(p > 45.0 for p in peaks) >= 2 and sum(p < 30.0 for p in peaks) >= 2, peaks
    assert max(planned) >= LAB.far_yaw_deg[0]


def test_marker_occluded_or_turned_away_in_some_frames(sample: Path) -> None:
    hand = pl.concat([_truth(sample, s, "hand") for s in REACH])
    occ = hand["marker_occluded"].to_numpy()
    assert (occ > 0).sum() >= 5 and (occ >= 0.999).sum() >= 1  # partly and wholly hidden
    assert np.all((occ >= 0) & (occ <= 1))
    turned = hand.filter(pl.col("view_angle_deg") > LAB.marker_max_view_deg)
    assert turned.height >= 10
    assert not hand.filter(pl.col("marker_occluded") > 0)["marker_visible"].any()
    assert not turned["marker_visible"].any()
    assert 0.8 < hand["marker_visible"].mean() < 0.97
    # a wholly hidden frame has no marker to find
    for session in REACH:
        hidden = _truth(sample, session, "hand").filter(
            (pl.col("marker_occluded") >= 0.999) & ~pl.col("dropped")
        )["time_ns"]
        if hidden.len():
            break
    imgs = {_stamp(d): d for _, d in _read(sample / f"{session}.mcap")[R.hand_image]}
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    for t in hidden.to_list():
        gray = cv2.imdecode(np.frombuffer(imgs[t].data, np.uint8), cv2.IMREAD_GRAYSCALE)
        _, ids, _ = det.detectMarkers(gray)
        assert ids is None or P.marker_id not in ids.ravel()


def test_flicker_and_light_changes_show_in_frame_brightness(sample: Path) -> None:
    truth = _truth(sample, "p01-reach", "face").filter(~pl.col("dropped"))
    imgs = sorted(_read(sample / "p01-reach.mcap")[R.face_image], key=lambda m: _stamp(m[1]))
    grey = [cv2.imdecode(np.frombuffer(d.data, np.uint8), cv2.IMREAD_GRAYSCALE) for _, d in imgs]
    means = np.array([g.mean() for g in grey])
    gain = truth["light_gain"].to_numpy()
    assert np.corrcoef(means, gain)[0, 1] > 0.95
    step = np.abs(np.diff(means)) / means[:-1]
    assert np.median(step) > 0.01  # frame to frame: the 100 Hz flicker aliased to 10 Hz
    assert gain.max() - gain.min() > 0.15
    spec = np.abs(np.fft.rfft(means - means.mean()))
    freq = np.fft.rfftfreq(means.size, 1 / P.fps)
    alias = abs(2 * LAB.mains_hz - round(2 * LAB.mains_hz / P.fps) * P.fps)  # 10 Hz
    fast = freq > 2.0  # above the drift, the steps and the head's motion
    assert abs(freq[fast][spec[fast].argmax()] - alias) < 0.5


def test_motion_blur_is_visible_at_peak_hand_speed(sample: Path) -> None:
    lab = pl.concat([_truth(sample, s, "hand") for s in REACH]).drop_nulls("trial")
    peak = lab.group_by("trial").agg(pl.col("blur_px").max())["blur_px"]
    assert peak.min() >= 5.0, peak.to_list()  # every reach streaks the marker by 5 px or more
    ratio = LAB.exposure_s / P.exposure_s
    assert ratio >= 1.9  # the lab shutter is at least twice the clean one


def test_participants_differ_in_speed_curvature_and_corrections() -> None:
    cfg = config(P, R)
    speed, bow, corrective = [], [], []
    for i in range(1, P.participants + 1):
        plan = plan_of(SessionSpec(f"p{i:02d}-reach", "reach", i, trials=30), cfg)
        devs = []
        for tr in plan.trials:
            t = np.linspace(tr["onset_s"], tr["onset_s"] + tr["reach_s"], 60)
            path = plan.hand_position(t)
            a, b = path[0], path[-1]
            u = (b - a) / np.linalg.norm(b - a)
            off = (path - a) - np.outer((path - a) @ u, u)
            devs.append(np.linalg.norm(off, axis=1).max() / np.linalg.norm(b - a))
            if not tr["robot_moved"]:  # the end point is the plan's: 1 to 2 cm from tool0
                at = np.array([tr["reach_end_s"]])
                d = np.linalg.norm(plan.hand_position(at)[0] - tr["label"])
                assert 0.009 < d < 0.021
        speed.append(np.mean([tr["reach_s"] for tr in plan.trials]))
        bow.append(np.median(devs))
        corrective.append(np.mean([tr["corrective"] for tr in plan.trials]))
    assert max(speed) / min(speed) > 1.25, speed
    assert max(bow) - min(bow) > 0.03 and max(bow) > 0.05, bow
    assert max(corrective) - min(corrective) > 0.15, corrective


def test_lab_preset_same_seed_same_bytes(tmp_path: Path) -> None:
    cfg = config(P, R)
    spec = SessionSpec("p02-reach", "reach", 2, trials=1)
    a = simulate_session(spec, cfg, tmp_path / "a")
    assert a == simulate_session(spec, cfg, tmp_path / "b")
    for rel in ("p02-reach.mcap", "truth/p02-reach.parquet"):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()
    simulate_session(spec, config(replace(P, preset="clean"), R), tmp_path / "c")
    assert (tmp_path / "c" / "p02-reach.mcap").read_bytes() != (
        tmp_path / "a" / "p02-reach.mcap"
    ).read_bytes()


def _track(sample: Path, session: str, cli: str) -> pl.DataFrame:
    out = sample / f"{session}.{cli}.parquet"
    if not out.exists():
        argv = [cli, str(sample / f"{session}.mcap"), "-o", str(out), "--params", str(PARAMS)]
        assert main(argv) == 0
    return pl.read_parquet(out)


def test_marker_bars_hold_on_visible_frames(sample: Path) -> None:
    """hand-track against truth: the bars of tests/vision/test_marker_accuracy.py."""
    for session in REACH:
        truth = _truth(sample, session, "hand").filter(~pl.col("dropped"))
        got = truth.join(_track(sample, session, "hand-track"), on="time_ns", how="left")
        assert got["detected"].null_count() == 0  # one row per written frame
        vis = got.filter(pl.col("marker_visible"))
        sharp = vis.filter(pl.col("blur_px") <= 5.0)  # that test's blur range
        rate = sharp["detected"].mean()
        found = vis.filter(pl.col("detected") & ~pl.col("rejected"))
        err = np.linalg.norm(
            found.select("x", "y", "z").to_numpy()
            - found.select("marker_x_m", "marker_y_m", "marker_z_m").to_numpy(),
            axis=1,
        ) * 1000
        print(
            f"\n{session}: marker found in {got['detected'].mean():.1%} of written frames, "
            f"{vis['detected'].mean():.1%} of visible, {rate:.1%} of visible with blur <= 5 px; "
            f"error median {np.median(err):.2f} mm, p95 {np.percentile(err, 95):.2f} mm"
        )
        assert rate >= 0.98
        assert np.median(err) <= 5.0 and np.percentile(err, 95) <= 15.0
        hidden = got.filter(pl.col("marker_occluded") >= 0.999)
        assert not hidden["detected"].any()


def test_face_bars_hold_on_visible_frames(sample: Path) -> None:
    """head-pose against truth: the bars of tests/vision/test_face_accuracy.py."""
    session = "p02-reach"  # its head turns past 45 deg in two trials
    truth = _truth(sample, session, "face").filter(~pl.col("dropped"))
    got = truth.join(_track(sample, session, "head-pose"), on="time_ns", how="left")
    assert got["face_found"].null_count() == 0
    vis = got.filter(pl.col("face_visible"))
    found = vis.filter(pl.col("face_found"))
    err = np.abs(
        np.stack(
            [
                found["roll_raw"] - found["head_roll_deg"],
                found["pitch_raw"] - found["head_pitch_deg"],
                found["yaw_raw"] - found["head_yaw_deg"],
            ],
            axis=1,
        )
    )
    far = got.filter(pl.col("head_yaw_deg").abs() > LAB.face_max_yaw_deg)
    print(
        f"\n{session}: face found in {got['face_found'].mean():.1%} of written frames, "
        f"{vis['face_found'].mean():.1%} of visible, {far['face_found'].mean():.1%} past "
        f"{LAB.face_max_yaw_deg:g} deg yaw; median |error| {np.round(np.median(err, 0), 2)} deg"
    )
    assert far.height >= 30  # the hard frames are there
    assert vis["face_found"].mean() >= 0.99
    assert np.all(np.median(err, axis=0) <= 2.0)
