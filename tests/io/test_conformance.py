"""The MCAP conformance suite: every file's messages equal its expected JSON records."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stages.core.errors import RecordingError
from stages.io.reader import open_recording

DATA = Path(__file__).resolve().parents[1] / "data" / "external" / "mcap-conformance" / "data"
FILES = sorted(DATA.glob("*/*.mcap"))

Msg = tuple[str, int, int, int, bytes]  # topic, log_time, publish_time, sequence, data


def _expected(mcap: Path) -> tuple[list[Msg], set[str], dict[str, int]]:
    """Return (messages in file order, topics, message count per topic) from the .json."""
    doc = json.loads(mcap.with_suffix(".json").read_text())
    topics: dict[str, str] = {}
    msgs: list[Msg] = []
    counts: dict[str, int] = {}
    for rec in doc["records"]:
        f = dict(rec["fields"])
        if rec["type"] == "Channel":
            topics[f["id"]] = f["topic"]
            counts.setdefault(f["topic"], 0)
        elif rec["type"] == "Message":
            t = topics[f["channel_id"]]
            data = bytes(int(b) for b in f["data"])
            msgs.append((t, int(f["log_time"]), int(f["publish_time"]), int(f["sequence"]), data))
            counts[t] += 1
    return msgs, set(topics.values()), counts


def test_suite_is_complete() -> None:
    assert len(FILES) == 416


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_messages_equal_expected(path: Path) -> None:
    want, topics, counts = _expected(path)
    with open_recording(path) as rec:
        got = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in rec.messages()]
        if rec.log_time_ordered:  # indexed files come in log-time order (ties: file order)
            want = sorted(want, key=lambda m: m[1])
        assert got == want
        assert not rec.salvage.damaged, rec.salvage
        assert rec.salvage.messages_read == len(want)
        chans = rec.channels()
    assert {c.topic for c in chans} == topics
    assert {c.topic: c.count for c in chans} == counts


def test_chunked_indexed_variants_are_log_time_ordered() -> None:
    path = DATA / "TenMessages" / "TenMessages-ch-chx-mx-st.mcap"
    with open_recording(path) as rec:
        assert rec.log_time_ordered
        assert [m.log_time for m in rec.messages()] == [0, 1, 2, 3, 3, 4, 5, 7, 8, 9]
    with open_recording(DATA / "TenMessages" / "TenMessages.mcap") as rec:
        assert not rec.log_time_ordered
        assert [m.log_time for m in rec.messages()] == [0, 2, 1, 3, 3, 5, 4, 7, 8, 9]


def test_unknown_encoding_cannot_be_decoded() -> None:
    """The suite's channels use message encoding "a": raw reading works, decoding refuses."""
    path = DATA / "OneMessage" / "OneMessage-ch-chx-mx.mcap"
    with open_recording(path) as rec:
        assert len(list(rec.messages())) == 1
        with pytest.raises(RecordingError, match="encoding 'a'") as err:
            list(rec.decoded())
    assert str(path) in str(err.value)
