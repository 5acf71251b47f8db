"""Small path rules of stages/core/outputs.py (the safety cases are in tests/faults)."""

from __future__ import annotations

from pathlib import Path

from stages.core.outputs import metrics_path


def test_metrics_beside_the_table() -> None:
    assert metrics_path("out/s1.parquet") == Path("out/s1.metrics.json")
    assert metrics_path(Path("/a/b.c.parquet")) == Path("/a/b.c.metrics.json")
