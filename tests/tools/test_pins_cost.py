"""The pins' cost: a pinned and an unpinned from-scratch run, compared stage by stage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stages.tools.pins_cost import cost, main


def _rec(total: float, stages: dict[str, float], pins: bool, scratch: bool = True) -> dict:
    return {"total_s": total, "stage_s": stages, "from_scratch": scratch, "cpu_pins": pins,
            "load_average_1min_at_start": 0.5}


def test_cost_is_the_ratio_of_the_totals_and_per_long_stage() -> None:
    got = cost(_rec(660.0, {"sample": 220.0, "split": 2.0}, True),
               _rec(600.0, {"sample": 200.0, "split": 1.0}, False))
    assert got["cost"] == pytest.approx(0.1) and got["met"] is True
    assert got["stage_ratio"] == {"sample": 1.1}  # split is under 5 s: left out
    assert cost(_rec(800.0, {}, True), _rec(600.0, {}, False))["met"] is False


def test_records_that_cannot_be_compared_are_one_error(tmp_path: Path, capsys) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_rec(700.0, {}, True)))
    b.write_text(json.dumps(_rec(600.0, {}, False, scratch=False)))
    assert main([str(a), str(b)]) == 2
    assert "not a from-scratch run" in capsys.readouterr().err
    b.write_text(json.dumps(_rec(600.0, {}, True)))
    assert main([str(a), str(b)]) == 2  # both pinned
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"benchmarks": {"x": 1}}))
    b.write_text(json.dumps(_rec(600.0, {}, False)))
    assert main([str(a), str(b), "--bench", str(bench)]) == 0
    got = json.loads(bench.read_text())["benchmarks"]
    assert got["x"] == 1 and got["cpu_pins"]["cost"] == pytest.approx(700 / 600 - 1, abs=1e-4)
