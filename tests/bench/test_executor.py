"""The executor bench's choices: which reach sessions, and what counts as Ray's overhead."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.bench.executor import _task_overheads, main, most_even, reach_sessions
from stages.core.code_deps import ROOT
from stages.core.errors import ReachcastError


def test_most_even_picks_the_closest_lengths_and_refuses_too_many() -> None:
    lengths = {"p01": 244.2, "p02": 268.9, "p03": 278.9, "p04": 285.0, "p05": 273.7}
    assert most_even(lengths, 2) == ["p02", "p05"]  # 273.7 / 268.9: the smallest spread
    assert most_even(lengths, 3) == ["p02", "p03", "p05"]  # 278.9 / 268.9
    assert most_even(lengths, 5) == sorted(lengths)
    with pytest.raises(ReachcastError, match="--recordings 6: the sample has 5 reach sessions"):
        most_even(lengths, 6)


def test_the_overhead_is_what_the_driver_waited_beyond_the_task() -> None:
    perf = {"recordings": {
        "a": {"seconds": 60.0, "to_start_s": 0.8, "in_task_s": 0.01, "back_s": 0.004},
        "b": {"seconds": 61.0, "to_start_s": 1.2, "in_task_s": 0.0, "back_s": 0.002},
    }}  # fmt: skip
    assert _task_overheads(perf) == pytest.approx([0.814, 1.202])


def test_the_sessions_are_the_sample_s_reach_sessions(tmp_path: Path) -> None:
    params = ROOT / "params.yaml"
    sample = ROOT / "data" / "raw" / "sample"
    if not (sample / "p02-reach.mcap").is_file():
        pytest.skip("the default sample is not here (dvc repro sample)")
    raw, lengths, total = reach_sessions(tmp_path, params, 2)
    assert sorted(lengths) == ["p02-reach", "p05-reach"]
    assert sum(lengths.values()) < total < 3600  # ten sessions: five reach, five poses
    assert all(240 < v < 300 for v in lengths.values())  # minutes-long sessions, as the sample's
    for name in lengths:
        link = raw / f"{name}.mcap"
        assert link.is_symlink() and link.resolve() == (sample / f"{name}.mcap").resolve()


def test_too_many_recordings_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--recordings", "9"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == ["error: --recordings 9: the sample has 5 reach sessions"]
