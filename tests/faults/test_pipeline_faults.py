"""Faults injected into small all-role recordings: every stage finishes or stops with one error
line (DESIGN.md, "Bad input"), and per stage rows in = rows kept + rows dropped by reason."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import inject as inj
import pytest
from pipeline import ROOT, Outcome, assert_clean_exit, books, params_file, run_pipeline

from stages.camera.frames import CORRUPT_COMPRESSED
from stages.camera.stream import DUPLICATE_STAMP
from stages.io.records import Text

Msgs = list[inj.Message]


@pytest.fixture(scope="module")
def base() -> Msgs:
    """Return the messages of the clean session (frames rendered once)."""
    return inj.session_messages()


@pytest.fixture(scope="module")
def params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return params_file(tmp_path_factory.mktemp("params") / "params.yaml")


def _run(msgs: Msgs, tmp: Path, params: Path, **write_kw: object) -> dict[str, Outcome]:
    rec = inj.write(tmp / "s01-reach.mcap", msgs, **write_kw)  # type: ignore[arg-type]
    got = run_pipeline(rec, tmp / "out", params)
    for o in got.values():
        assert_clean_exit(o)
    return got


def _ok(got: dict[str, Outcome], *stages: str) -> None:
    for s in stages:
        assert got[s].rc == 0, (s, got[s].stderr)


def _hostile_trials(m: Msgs) -> Msgs:
    t = inj.T0 + 1
    bad = ["[" * 100_000, "{not json", '{"trial": "x", "event": "start"}', '{"event": "end"}',
           '{"trial": 1e400, "event": "end"}', json.dumps({"trial": 10**30, "event": "start"}),
           json.dumps({"trial": 7, "event": "start", "pose": -(10**25)})]  # beyond int64
    return m + [inj.Message(inj.TRIALS, Text(t + i, t + i, b), t + i) for i, b in enumerate(bad)]


# fault -> (message transform, check of the books {stage: {in, kept, dropped}})
FAULTS: dict[str, tuple[Callable[[Msgs], Msgs], Callable[[dict, Msgs], None]]] = {}


def fault(name: str, transform: Callable[[Msgs], Msgs]) -> Callable:
    def deco(check: Callable[[dict, Msgs], None]) -> Callable:
        FAULTS[name] = (transform, check)
        return check

    return deco


@fault("clean", lambda m: m)
def _clean(b: dict, m: Msgs) -> None:
    assert b["ingest:joints"] == {"in": 100, "kept": 100, "dropped": {}}
    assert b["ee-labels"] == {"in": 100, "kept": 100, "dropped": {}}
    assert b["glove"] == {"in": 60, "kept": 60, "dropped": {}}
    assert b["hand-track"] == b["head-pose"] == {"in": 8, "kept": 8, "dropped": {}}
    assert b["reach_dataset"]["in"] == 2  # two /trial windows


@fault("flipped_jpeg_bytes", lambda m: inj.flip_jpeg_bytes(
    inj.flip_jpeg_bytes(m, inj.FACE_TOPIC, {2, 5}, seed=1), inj.HAND_TOPIC, {1, 6}, seed=2))
def _flipped(b: dict, m: Msgs) -> None:
    for stage in ("hand-track", "head-pose"):
        assert b[stage] == {"in": 8, "kept": 6, "dropped": {CORRUPT_COMPRESSED: 2}}
    for role in ("face_image", "hand_image"):  # the decoder checks the JPEG start marker
        r = b[f"ingest:{role}"]
        assert r["kept"] == 6 and list(r["dropped"].values()) == [2], r
        # a fixed reason key (no per-message detail in keys); the details are sampled apart
        assert r["dropped"] == {"undecodable:sensor_msgs/msg/CompressedImage": 2}, r


@fault("clock_jumps_back", lambda m: inj.clock_jump_back(inj.clock_jump_back(inj.clock_jump_back(
    m, inj.JOINTS, 50, 25 * inj.JOINT_NS), inj.GLOVE, 30, 20 * inj.GLOVE_NS),
    inj.FACE_TOPIC, 5, 2 * inj.CAMERA_NS))
def _clock(b: dict, m: Msgs) -> None:
    # joints 50..99 land on 25..74: 25 stamps collide; glove 30..59 on 10..39: 20 collide
    assert b["ee-labels"] == {"in": 100, "kept": 75, "dropped": {"duplicate_time": 25}}
    assert b["glove"]["in"] == 60 and b["glove"]["dropped"] == {"duplicate_time": 20}
    assert b["head-pose"] == {"in": 8, "kept": 6, "dropped": {DUPLICATE_STAMP: 2}}
    assert b["ingest:joints"]["kept"] == 100  # different payloads: kept, sorted


@fault("duplicated_messages", lambda m: inj.duplicate(inj.duplicate(inj.duplicate(
    m, inj.JOINTS, 4), inj.GLOVE, 4), inj.FACE_TOPIC, 4))
def _dupes(b: dict, m: Msgs) -> None:
    assert b["ingest:joints"] == {"in": 125, "kept": 100, "dropped": {"duplicate": 25}}
    assert b["ingest:glove"] == {"in": 75, "kept": 60, "dropped": {"duplicate": 15}}
    assert b["ingest:face_image"] == {"in": 10, "kept": 8, "dropped": {"duplicate": 2}}
    assert b["ee-labels"] == {"in": 125, "kept": 100, "dropped": {"duplicate_time": 25}}
    assert b["glove"] == {"in": 75, "kept": 60, "dropped": {"duplicate_time": 15}}
    assert b["head-pose"] == {"in": 10, "kept": 8, "dropped": {DUPLICATE_STAMP: 2}}


@fault("nan_joint_values", lambda m: inj.nan_joints(m, {3, 10, 11}))
def _nan(b: dict, m: Msgs) -> None:
    assert b["ingest:joints"]["kept"] == 97  # ingest drops them too, and says why
    assert b["ingest:joints"]["dropped"] == {"non_finite_position": 3}
    assert b["ee-labels"] == {"in": 100, "kept": 97, "dropped": {"nonfinite_joint": 3}}


@fault("glove_missing_joints", lambda m: inj.glove_missing_joint(m, {0, 7, 8, 30}))
def _glove(b: dict, m: Msgs) -> None:
    assert b["ingest:glove"]["kept"] == 60
    assert b["glove"] == {"in": 60, "kept": 56, "dropped": {"missing_joint": 4}}


@fault("no_trial_events", lambda m: inj.drop_topic(m, inj.TRIALS))
def _no_trials(b: dict, m: Msgs) -> None:
    assert "ingest:trials" not in b
    assert b["head-pose"]["kept"] == 8  # neutral pose falls back to the first seconds
    assert b["reach_dataset"]["in"] == 0  # cut from hand speed: the marker hardly moves


@fault("hostile_trial_json", _hostile_trials)
def _hostile(b: dict, m: Msgs) -> None:
    assert b["ingest:trials"]["in"] == 11 and b["ingest:trials"]["kept"] == 4
    assert b["ingest:trials"]["dropped"] == {
        "malformed trial JSON": 2, "trial event with non-integer trial": 2,
        "trial event with pose outside the int64 range": 1,
        "trial event with trial outside the int64 range": 1,
        "trial event without trial number": 1}  # fmt: skip
    assert b["reach_dataset"]["in"] == 2


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_message_fault(name: str, base: Msgs, tmp_path: Path, params: Path) -> None:
    transform, check = FAULTS[name]
    msgs = transform(base)
    got = _run(msgs, tmp_path, params)
    _ok(got, *got)
    b = books(got)
    roles = {"joints": inj.JOINTS, "glove": inj.GLOVE, "face_image": inj.FACE_TOPIC,
             "hand_image": inj.HAND_TOPIC}  # fmt: skip
    for role, topic in roles.items():
        assert b[f"ingest:{role}"]["in"] == inj.count(msgs, topic)  # nothing lost unseen
    assert b["ee-labels"]["in"] == b["ingest:joints"]["in"]
    assert b["glove"]["in"] == b["ingest:glove"]["in"]
    check(b, msgs)
    neutral = got["head-pose"].metrics["neutral"]["method"]  # no trial: the first seconds' pose
    assert neutral == ("first_seconds" if name == "no_trial_events" else "before_first_trial")


def test_missing_camera_info(base: Msgs, tmp_path: Path, params: Path) -> None:
    """Ingest notes the missing roles; the vision stages stop with one error naming the role."""
    msgs = inj.drop_topic(inj.drop_topic(base, inj.FACE_INFO), inj.HAND_INFO)
    got = _run(msgs, tmp_path, params)
    _ok(got, "ingest", "ee-labels", "glove")
    assert got["ingest"].metrics["roles_missing"] == ["face_info", "hand_info"]
    for stage, role, topic in (("head-pose", "face_info", inj.FACE_INFO),
                               ("hand-track", "hand_info", inj.HAND_INFO)):  # fmt: skip
        assert got[stage].rc == 1
        assert f"role '{role}' needs topic '{topic}'" in got[stage].stderr[0]
    books(got)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_truncated_at_random_point(seed: int, base: Msgs, tmp_path: Path, params: Path) -> None:
    """Cut anywhere: the complete chunks are salvaged, the loss is stated, the books balance."""
    full = inj.write(tmp_path / "full.mcap", base, chunk_size=20_000)
    fraction = random.Random(seed).uniform(0.02, 0.98)
    rec = tmp_path / "s01-reach.mcap"
    inj.truncate(full, rec, fraction)
    got = run_pipeline(rec, tmp_path / "out", params)
    for o in got.values():
        assert_clean_exit(o)
    ing = got["ingest"]
    _ok(got, "ingest")
    s = ing.metrics["salvage"]
    assert s["truncated"] and s["bytes_unread"] > 0, s
    assert any(line.startswith("warning: ") and "salvaged" in line for line in ing.stderr)
    b = books(got)
    read = sum(v["in"] for k, v in b.items() if k.startswith("ingest:"))
    assert read == s["messages_read"] < len(base)
    for stage, role in (("ee-labels", "joints"), ("glove", "glove")):
        if got[stage].rc == 0:
            assert b[stage]["in"] == b[f"ingest:{role}"]["in"]
        else:  # cut before the role's first message
            assert role not in ing.metrics["roles"], got[stage].stderr


def test_corrupted_chunk_crc(base: Msgs, tmp_path: Path, params: Path) -> None:
    """One chunk with a CRC mismatch is skipped and named; every other message is read."""
    full = inj.write(tmp_path / "full.mcap", base, chunk_size=20_000, compression="none")
    rec = tmp_path / "s01-reach.mcap"
    n_chunks = len(inj.chunk_offsets(full))
    t0, t1 = inj.corrupt_chunk(full, rec, n_chunks // 2)
    got = run_pipeline(rec, tmp_path / "out", params)
    for o in got.values():
        assert_clean_exit(o)
    _ok(got, *got)
    s = got["ingest"].metrics["salvage"]
    assert s["skipped_chunks"] == 1 and not s["truncated"]
    assert len(s["problems"]) == 1 and "CRC mismatch" in s["problems"][0]
    assert s["lost_time_ranges"] == [[t0, t1]]
    b = books(got)
    read = sum(v["in"] for k, v in b.items() if k.startswith("ingest:"))
    outside = sum(not t0 <= m.log_time <= t1 for m in base)
    assert outside <= read < len(base)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stages.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=120)  # fmt: skip


def test_error_cases_through_the_real_cli(base: Msgs, tmp_path: Path, params: Path) -> None:
    """As a user runs it: exit status 1, exactly one `error:` line, no traceback."""
    no_info = inj.write(tmp_path / "noinfo.mcap", inj.drop_topic(base, inj.HAND_INFO))
    full = inj.write(tmp_path / "full.mcap", base)
    cut = tmp_path / "cut.mcap"
    inj.truncate(full, cut, 0.0005)  # magic and header only: no joints left
    cases = [
        (["hand-track", str(no_info)], "role 'hand_info' needs topic '/camera_b/camera_info'"),
        (["ee-labels", str(cut)], "role 'joints' needs topic '/joint_states'"),
    ]
    for args, expected in cases:
        r = _cli(*args, "-o", str(tmp_path / "o.parquet"), "--params", str(params))
        assert r.returncode == 1, r
        lines = [x for x in r.stderr.splitlines() if not x.startswith("warning: ")]
        assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
        assert expected in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "o.parquet").exists()


def _window(trial: int, a_s: float, b_s: float, **ids: int) -> Msgs:
    """Trial start/end events a_s..b_s seconds after the session start."""
    out = []
    for ev, t_s in (("start", a_s), ("end", b_s)):
        t = inj.T0 + int(t_s * inj.S)
        out.append(inj.Message(inj.TRIALS, Text(t, t, json.dumps(
            {"trial": trial, "event": ev, **ids})), t))  # fmt: skip
    return out


def test_glove_faults_through_the_motion_dataset(tmp_path: Path, params: Path) -> None:
    """Poses session: a glove hole, frames missing joints, windows without ids, repeated, short."""
    msgs = inj.poses_session()  # 10 windows: poses 1-5 x repetitions 1-2, 0.45 s each
    lo, hi = inj.T0 + int(1.1 * inj.S), inj.T0 + int(1.56 * inj.S)
    msgs = [m for m in msgs if not (m.topic == inj.GLOVE and lo <= m.log_time <= hi)]  # window 3
    glove_t = [m.log_time for m in msgs if m.topic == inj.GLOVE]
    bad = {i for i, t in enumerate(glove_t) if 3.3 <= (t - inj.T0) / inj.S <= 3.4}  # in window 7
    msgs = inj.glove_missing_joint(msgs, bad)
    msgs += _window(100, 0.02, 0.08) + _window(101, 4.7, 4.95, pose=2, repetition=1)
    msgs += _window(102, 5.0, 5.05, pose=5, repetition=3)
    msgs += _window(1, 5.1, 5.15, pose=1, repetition=1)  # trial 1 started twice: both dropped
    got = _run(sorted(msgs, key=lambda m: m.log_time), tmp_path, params)
    _ok(got, "ingest", "glove", "motion_dataset")
    for stage in ("ee-labels", "hand-track", "head-pose"):  # no joints, no cameras
        assert got[stage].rc == 1 and "which is missing" in got[stage].stderr[0]
    b = books(got)
    assert b["glove"] == {"in": 473, "kept": 462, "dropped": {"missing_joint": len(bad)}}
    assert b["motion_dataset"] == {"in": 12, "kept": 8, "dropped": {
        "duplicate_key": 1, "no_glove_rows": 1, "no_pose_ids": 1,
        "too_short": 1}}, b["motion_dataset"]  # fmt: skip  # the glove hole: kept, masked
    events = got["motion_dataset"].metrics["sessions"]["s01-reach"]["event_problems"]
    assert events["duplicate_trial_events"] == 4  # the two pairs of trial 1


def test_unknown_message_encoding(base: Msgs, tmp_path: Path, params: Path) -> None:
    """Joints in an encoding reachcast cannot decode: ingest skips that role with a warning and
    records it; the stages that need the role stop, naming it."""
    from mcap.writer import Writer

    rec = tmp_path / "s01-reach.mcap"
    with rec.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("sensor_msgs/msg/JointState", "protobuf", b"\x00")
        cid = w.register_channel(inj.JOINTS, "protobuf", sid)
        for i in range(5):
            w.add_message(cid, log_time=inj.T0 + i, data=b"\x08\x01", publish_time=inj.T0 + i)
        w.finish()
    got = run_pipeline(rec, tmp_path / "out", params)
    for o in got.values():
        assert_clean_exit(o)
    assert got["ingest"].rc == 0
    warning = [ln for ln in got["ingest"].stderr if ln.startswith("warning:")]
    assert len(warning) == 1 and "'protobuf'" in warning[0] and "role 'joints'" in warning[0]
    assert got["ingest"].metrics["roles_undecodable"]["joints"]["encoding"] == "protobuf"
    assert "joints" not in got["ingest"].metrics["roles"]
    assert got["ee-labels"].rc == 1
    assert "message encoding 'protobuf'" in got["ee-labels"].stderr[-1] and str(rec) in \
        got["ee-labels"].stderr[-1]  # fmt: skip


def _bad_tf(m: inj.Message) -> inj.Message:
    if m.topic != inj.TF:
        return m
    zero = (0.0, 0.0, 0.0, 0.0)
    trs = tuple(t._replace(rotation=zero) for t in m.record.transforms)  # type: ignore[union-attr]
    return replace(m, record=m.record._replace(transforms=trs))


def _nan_k(m: inj.Message) -> inj.Message:
    if m.topic not in (inj.FACE_INFO, inj.HAND_INFO):
        return m
    return replace(m, record=m.record._replace(k=(float("nan"),) * 9))


@pytest.mark.parametrize("fault,stages,expected", [
    (_bad_tf, ("hand-track",), "transform chain base_link -> camera_b_optical is not finite"),
    (_nan_k, ("hand-track", "head-pose"), "no usable CameraInfo"),
])  # fmt: skip
def test_unusable_calibration_is_one_error(fault: Callable, stages: tuple[str, ...],
                                           expected: str, base: Msgs, tmp_path: Path,
                                           params: Path) -> None:  # fmt: skip
    """A zero quaternion in /tf_static or NaN intrinsics: an error, never rows of NaN positions."""
    got = _run([fault(m) for m in base], tmp_path, params)
    _ok(got, "ingest", "ee-labels", "glove")
    for stage in ("hand-track", "head-pose"):
        if stage in stages:
            assert got[stage].rc == 1 and expected in got[stage].stderr[-1], got[stage].stderr
            assert len(got[stage].stderr) == 1  # no numpy warning lines either
        else:
            assert got[stage].rc == 0


def test_log_times_beyond_int64(base: Msgs, tmp_path: Path, params: Path) -> None:
    """MCAP log times are uint64: one message per role past 2**63 ns is skipped and noted."""
    big = 2**63 + 5
    extra = []
    for topic in (inj.GLOVE, inj.TRIALS, inj.FACE_TOPIC, inj.HAND_TOPIC, inj.JOINTS):
        m = next(x for x in base if x.topic == topic)
        extra.append(replace(m, record=m.record._replace(stamp=0, log_time=big), log_time=big))
    got = _run(base + extra, tmp_path, params)
    _ok(got, *got)
    s = got["ingest"].metrics["salvage"]
    assert s["problems"] == ["5 message(s) with a log or publish time beyond int64 ns: skipped"]
    b = books(got)
    assert b["ingest:joints"]["in"] == b["ee-labels"]["in"] == 100
    assert b["glove"]["in"] == 60 and b["head-pose"]["in"] == b["hand-track"]["in"] == 8
