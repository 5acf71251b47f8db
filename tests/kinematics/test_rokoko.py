"""Rokoko v3 frames: the real T-pose file, round trips, axis conventions, dropped frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stages.kinematics import rokoko
from stages.kinematics.rokoko import SHADOW_JOINTS, SHADOW_RANGES_DEG

TPOSE_FILE = Path(__file__).resolve().parents[1] / "data/external/rokoko/tposeStudio.json"
COL = {j: i for i, j in enumerate(SHADOW_JOINTS)}
LO = np.array([SHADOW_RANGES_DEG[j][0] for j in SHADOW_JOINTS], dtype=float)
HI = np.array([SHADOW_RANGES_DEG[j][1] for j in SHADOW_JOINTS], dtype=float)


def wrap(deg: np.ndarray) -> np.ndarray:
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


def real_with_gloves() -> dict:
    doc = json.loads(TPOSE_FILE.read_text())
    doc["scene"]["actors"][0]["meta"].update(hasGloves=True, hasLeftGlove=True, hasRightGlove=True)
    return doc


def body(text: str) -> dict:
    return json.loads(text)["scene"]["actors"][0]["body"]


def test_table_2_order_and_ranges() -> None:
    assert len(SHADOW_JOINTS) == 24 and SHADOW_JOINTS[0] == "FF1" and SHADOW_JOINTS[-1] == "WR2"
    assert SHADOW_JOINTS[16] == "LF5" and SHADOW_RANGES_DEG["LF5"] == (0, 0)
    assert SHADOW_RANGES_DEG["TH4"] == (-34, 337) and set(SHADOW_RANGES_DEG) == set(SHADOW_JOINTS)


def test_embedded_tpose_is_the_real_file() -> None:
    real = json.loads(TPOSE_FILE.read_text())["scene"]["actors"][0]["body"]
    assert list(real) == list(rokoko.TPOSE)
    for name, joint in real.items():
        pos, quat = rokoko.TPOSE[name]
        assert pos == tuple(joint["position"][c] for c in "xyz")
        assert quat == tuple(joint["rotation"][c] for c in "xyzw")


@pytest.mark.parametrize("hand", ["right", "left"])
def test_real_tpose_maps_to_neutral(hand: str) -> None:
    quats = rokoko.parse_frame(json.dumps(real_with_gloves()), hand=hand)
    assert isinstance(quats, np.ndarray)
    assert np.abs(rokoko.to_shadow(quats, hand=hand)).max() < 1e-6  # degrees


def test_real_file_says_no_gloves_and_is_dropped() -> None:
    assert rokoko.parse_frame(TPOSE_FILE.read_text()) == rokoko.NO_GLOVE


def test_zeros_encode_the_real_tpose() -> None:
    real = real_with_gloves()["scene"]["actors"][0]["body"]
    enc = body(rokoko.encode_frame(np.zeros(24), timestamp_s=0.0))
    assert list(enc) == list(real)
    for name in real:
        q0 = np.array([real[name]["rotation"][c] for c in "xyzw"])
        q1 = np.array([enc[name]["rotation"][c] for c in "xyzw"])
        assert min(np.abs(q0 - q1).max(), np.abs(q0 + q1).max()) < 1e-5  # file rounds to 5 decimals
        p0 = np.array([real[name]["position"][c] for c in "xyz"])
        np.testing.assert_allclose([enc[name]["position"][c] for c in "xyz"], p0, atol=1e-12)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_round_trip_within_table_2_ranges(hand: str) -> None:
    angles = np.random.default_rng(7).uniform(LO, HI, (300, 24))
    frames = rokoko.encode_frames(angles, timestamps_s=np.arange(300) * 0.01)
    quats = np.stack([rokoko.parse_frame(f, hand=hand) for f in frames])
    back = rokoko.to_shadow(quats, hand=hand)
    assert np.abs(wrap(back - angles)).max() < 1e-9
    assert np.all(back > -180.0) and np.all(back <= 180.0)
    assert rokoko.encode_frame(angles[0], timestamp_s=0.0) == frames[0]
    # the text keeps every float exactly: the bones' rotations read back bit for bit
    want = rokoko._matrix_to_quat(rokoko.bone_rotations(angles, hand=hand))
    np.testing.assert_array_equal(quats[:, 1:], want[:, 1:])
    lower_arm = rokoko.TPOSE[hand + "LowerArm"][1]  # not moved: the T-pose's own text
    np.testing.assert_array_equal(quats[:, 0], np.broadcast_to(lower_arm, (300, 4)))
    stamps = [json.loads(f)["scene"]["timestamp"] for f in frames]
    assert stamps == (np.arange(300) * 0.01).tolist()
    for f in frames:  # the text is exactly what json.dumps would write for its document
        assert json.dumps(json.loads(f), separators=(",", ":")) == f


def test_float_text_is_repr_for_every_magnitude() -> None:
    """The frame's floats are written as json.dumps writes them (repr), exponents included."""
    rng = np.random.default_rng(9)
    v = rng.uniform(-10, 10, (400, 50)) * 10.0 ** rng.integers(-25, 25, (400, 50))
    v[0, :6] = [0.0, -0.0, 1e-4, 9.999999999999999e-05, 1e16, 9999999999999998.0]
    v[1] = rng.uniform(-2e-4, 2e-4, 50)
    got = rokoko._floats(v)
    assert got == [tuple(repr(x) for x in row) for row in v.tolist()]
    assert sum("e" in t for row in got for t in row) > 10_000  # both notations were exercised


def _direction(b: dict, start: str, end: str) -> np.ndarray:
    v = np.array([b[end]["position"][c] - b[start]["position"][c] for c in "xyz"])
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_axis_conventions(hand: str) -> None:
    a = np.zeros(24)
    a[COL["FF3"]] = 90.0  # MCP flexion: the index proximal phalanx points to the palm (-y)
    a[COL["MF4"]] = 30.0  # middle finger toward the thumb (+z)
    a[COL["LF4"]] = 30.0  # little finger away from the thumb (-z)
    b = body(rokoko.encode_frame(a, timestamp_s=0.0))
    np.testing.assert_allclose(_direction(b, hand + "IndexProximal", hand + "IndexMedial"),
                               [0, -1, 0], atol=1e-3)  # fmt: skip
    mid = _direction(b, hand + "MiddleProximal", hand + "MiddleMedial")
    lit = _direction(b, hand + "LittleProximal", hand + "LittleMedial")
    assert mid[2] == pytest.approx(0.5, abs=1e-3) and lit[2] == pytest.approx(-0.5, abs=1e-3)
    np.testing.assert_allclose(_direction(b, hand + "RingProximal", hand + "RingMedial"),
                               [1 if hand == "right" else -1, 0, 0], atol=1e-3)  # fmt: skip


def test_dropped_frames_name_their_reason() -> None:
    good = real_with_gloves()
    assert rokoko.parse_frame("{not json") == rokoko.MALFORMED
    assert rokoko.parse_frame(json.dumps({"scene": {}})) == rokoko.MALFORMED
    assert rokoko.parse_frame(json.dumps(good), actor="nobody") == rokoko.NO_ACTOR
    no_right = json.loads(json.dumps(good))
    no_right["scene"]["actors"][0]["meta"]["hasRightGlove"] = False
    assert rokoko.parse_frame(json.dumps(no_right)) == rokoko.NO_GLOVE
    assert isinstance(rokoko.parse_frame(json.dumps(no_right), hand="left"), np.ndarray)
    missing = json.loads(json.dumps(good))
    del missing["scene"]["actors"][0]["body"]["rightRingMedial"]
    assert rokoko.parse_frame(json.dumps(missing)) == rokoko.MISSING_JOINT
    for bad in (0.9, float("nan")):
        scaled = json.loads(json.dumps(good))
        scaled["scene"]["actors"][0]["body"]["rightIndexDistal"]["rotation"]["w"] = bad
        assert rokoko.parse_frame(json.dumps(scaled)) == rokoko.NON_UNIT
    text = json.loads(json.dumps(good))
    text["scene"]["actors"][0]["body"]["rightHand"]["rotation"]["x"] = "a"
    assert rokoko.parse_frame(json.dumps(text)) == rokoko.NON_UNIT


def test_bad_arguments_raise() -> None:
    with pytest.raises(rokoko.GloveError):
        rokoko.encode_frame(np.zeros(23), timestamp_s=0.0)
    with pytest.raises(rokoko.GloveError):
        rokoko.to_shadow(np.zeros((3, 4)))


@pytest.mark.parametrize("text", [
    '{"a": 0.1, "b": -0.0, "c": 1e-320, "d": 2.2250738585072014e-308, "e": 123456789.123456789}',
    '{"w": 0.9999999999999999, "x": 1.0000000000000002, "y": 5e-324, "z": 1.7976931348623157e308}',
    '{"big": 123456789012345678901234567890, "inf": 1e400}',  # orjson refuses: json.loads reads
    '{"n": NaN, "i": -Infinity}',
    '{"k": 1, "k": 2, "u": "\\u00e9\\ud83d\\ude00"}',  # duplicate key: the last wins in both
])
def test_frames_are_read_as_json_loads_reads_them(text: str) -> None:
    import math

    want, got = json.loads(text), rokoko._loads(text)
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert type(got[k]) is type(v)
        assert got[k] == v or (math.isnan(v) and math.isnan(got[k]))
        if isinstance(v, float):
            assert math.copysign(1.0, got[k]) == math.copysign(1.0, v)
