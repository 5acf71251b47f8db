"""`make compare`: each metric against the committed one, within tolerance or not."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from stages.tools.compare import compare_trees, main


def _git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@localhost", *args], cwd=repo,
                   check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    metrics = tmp_path / "reports" / "metrics"
    metrics.mkdir(parents=True)
    (metrics / "traj_mlp.json").write_text(json.dumps(
        {"test": {"mean_cm": 14.215, "n": 131, "per_participant": {"p02": 14.43}}}))
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", "-A")
    _git(tmp_path, "commit", "-qm", "metrics")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _write(repo: Path, tree: dict) -> None:
    (repo / "reports" / "metrics" / "traj_mlp.json").write_text(json.dumps(tree))


def test_moves_within_tolerance_pass_and_name_each_metric(repo: Path, capsys) -> None:
    _write(repo, {"test": {"mean_cm": 14.295, "n": 131, "per_participant": {"p02": 14.82}}})
    assert main(["--all"]) == 0
    out = capsys.readouterr().out
    assert "within  traj_mlp:test.mean_cm: 14.215 -> 14.295 (+0.56%" in out
    assert "within  traj_mlp:test.per_participant.p02: 14.43 -> 14.82 (+2.70%" in out
    assert "1 numbers equal, 2 moved within tolerance (rel 0.05), 0 beyond it; 0 of 1" in out
    assert "ok      traj_mlp: 2 of 3 numbers differ, median move 0.56%, largest 2.70%" in out


def test_a_count_must_match_and_a_large_move_is_outside(repo: Path, capsys) -> None:
    _write(repo, {"test": {"mean_cm": 16.0, "n": 130, "per_participant": {"p02": 14.43}}})
    assert main([]) == 1
    out = capsys.readouterr().out
    assert "beyond  traj_mlp:test.mean_cm: 14.215 -> 16" in out
    assert "beyond  traj_mlp:test.n: 131 -> 130" in out
    assert "OUTSIDE traj_mlp: 1 counts differ" in out
    assert main(["--rel-tol", "0.2"]) == 1  # a count stays exact at any tolerance


def test_one_scattered_number_passes_a_large_median_move_fails(repo: Path, capsys) -> None:
    _write(repo, {"test": {"mean_cm": 14.3, "n": 131, "per_participant": {"p02": 18.0}}})
    assert main([]) == 0  # median 0 (n) .. 0.6 %: a small group's number scattered
    assert "beyond  traj_mlp:test.per_participant.p02" in capsys.readouterr().out
    _write(repo, {"test": {"mean_cm": 16.0, "n": 131, "per_participant": {"p02": 18.0}}})
    assert main([]) == 1
    assert "OUTSIDE traj_mlp: 2 of 3 numbers differ, median move 12.56%" in (
        capsys.readouterr().out)


def test_a_missing_metric_is_outside_and_bad_input_is_one_error(repo: Path, capsys) -> None:
    _write(repo, {"test": {"mean_cm": 14.215, "n": 131}})
    assert main([]) == 1
    assert "OUTSIDE traj_mlp:test.per_participant.p02: only in one of the two runs" in (
        capsys.readouterr().out)
    assert main(["no-such-rev"]) == 2
    assert capsys.readouterr().err.strip() == "error: no-such-rev: not a git revision here"
    (repo / "reports" / "metrics" / "traj_mlp.json").write_text("{")
    assert main([]) == 2
    assert capsys.readouterr().err.startswith("error: reports/metrics/traj_mlp.json: not readable")


def test_nan_equals_nan_and_relative_tolerance_scales() -> None:
    deltas, one_side, equal = compare_trees("m", {"a": float("nan"), "b": 100.0, "c": 1.0},
                                            {"a": float("nan"), "b": 104.0, "c": 1.06},
                                            rel_tol=0.05, abs_tol=1e-6)
    assert equal == 1 and one_side == []
    assert [(d.path, d.within) for d in deltas] == [("m:b", True), ("m:c", False)]
