"""The one rule for a message's time, shared by ingest, glove, ee_labels, the vision stream."""

from __future__ import annotations

from stages.io.roles import message_time


def test_header_stamp_when_set_else_log_time() -> None:
    assert message_time(1_000, 2_000, "header") == 1_000
    assert message_time(0, 2_000, "header") == 2_000  # an unset stamp is not a time
    assert message_time(-5, 2_000, "header") == 2_000  # nor is a negative one
    assert message_time(1_000, 2_000, "log") == 2_000
    assert isinstance(message_time(1_000, 2_000, "header"), int)
