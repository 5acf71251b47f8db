"""Fuzz the glove JSON parser: any text or JSON gives a drop reason or (17, 4) unit quaternions."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stages.core.errors import ReachcastError
from stages.kinematics import rokoko

FRAME = rokoko.encode_frame(np.zeros(len(rokoko.SHADOW_JOINTS)), timestamp_s=1.0)
DOC = json.loads(FRAME)
BODY_KEYS = sorted(DOC["scene"]["actors"][0]["body"])
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                               max_size=4),
    max_leaves=12,
)


def _check(text: str | bytes, **kw: object) -> None:
    """parse_frame returns a known reason or finite unit quaternions; raises nothing else."""
    try:
        got = rokoko.parse_frame(text, **kw)  # type: ignore[arg-type]
    except ReachcastError:
        return
    if isinstance(got, str):
        assert got in rokoko.REASONS, got
        return
    assert got.shape == (len(rokoko.BONES), 4)
    assert np.all(np.isfinite(got))
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-3)


def test_the_real_frame_parses() -> None:
    got = rokoko.parse_frame(FRAME)
    assert not isinstance(got, str) and got.shape == (17, 4)
    assert np.allclose(rokoko.to_shadow(got), 0.0, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=200) | st.binary(max_size=200))
def test_arbitrary_text_and_bytes(text: str | bytes) -> None:
    _check(text)


@settings(max_examples=150, deadline=None)
@given(JSON_VALUES, st.sampled_from([None, "glove", "x"]))
def test_arbitrary_json_documents(doc: object, actor: str | None) -> None:
    _check(json.dumps(doc), actor=actor)
    _check(json.dumps({"scene": {"actors": doc}}), actor=actor)
    _check(json.dumps({"scene": {"actors": [doc]}}), actor=actor)


@settings(max_examples=150, deadline=None)
@given(
    path=st.sampled_from(["actor", "meta", "body", "joint", "rotation", "component"]),
    key=st.sampled_from(BODY_KEYS),
    value=JSON_VALUES,
    actor=st.sampled_from([None, "glove", "x"]),
)
def test_one_field_of_a_real_frame_replaced(path: str, key: str, value: object,
                                           actor: str | None) -> None:
    """Any one field of a real frame swapped for any JSON value: a reason, never a crash."""
    doc = json.loads(FRAME)
    a = doc["scene"]["actors"][0]
    if path == "actor":
        doc["scene"]["actors"][0] = value
    elif path == "meta":
        a["meta"] = value
    elif path == "body":
        a["body"] = value
    elif path == "joint":
        a["body"][key] = value
    elif path == "rotation":
        a["body"][key]["rotation"] = value
    else:
        a["body"][key]["rotation"]["w"] = value
    _check(json.dumps(doc), actor=actor)


def test_hostile_edge_cases() -> None:
    """Deep nesting, huge numbers, non-dict actors and meta: reasons, not exceptions."""
    deep = "[" * 100_000 + "]" * 100_000
    assert rokoko.parse_frame(deep) == rokoko.MALFORMED
    assert rokoko.parse_frame('{"scene": {"actors": ' + deep + "}}") == rokoko.MALFORMED
    assert rokoko.parse_frame('{"scene": {"actors": [1, 2]}}', actor="glove") == rokoko.NO_ACTOR
    assert rokoko.parse_frame(b"\xff\xfe{") == rokoko.MALFORMED
    doc = json.loads(FRAME)
    doc["scene"]["actors"][0]["meta"] = ["hasGloves"]
    assert rokoko.parse_frame(json.dumps(doc)) == rokoko.NO_GLOVE
    doc = json.loads(FRAME)
    doc["scene"]["actors"][0]["body"]["rightHand"]["rotation"]["x"] = 10**400
    assert rokoko.parse_frame(json.dumps(doc)) == rokoko.NON_UNIT
    doc["scene"]["actors"][0]["body"]["rightHand"]["rotation"]["x"] = "abc"
    assert rokoko.parse_frame(json.dumps(doc)) == rokoko.NON_UNIT
    doc["scene"]["actors"][0]["body"]["rightHand"]["rotation"]["x"] = float("nan")
    assert rokoko.parse_frame(json.dumps(doc)) == rokoko.NON_UNIT  # json writes and reads NaN
