"""`make repro`'s stage clock: DVC's own lines, a real two-stage DVC project."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stages.tools import repro_timed
from stages.tools.repro_timed import StageClock

DVC_YAML = """\
stages:
  slow:
    cmd: python -c "import time; time.sleep(1.5); open('a.txt', 'w').write('a')"
    outs: [a.txt]
  quick:
    cmd: python -c "open('b.txt', 'w').write(open('a.txt').read() * 2)"
    deps: [a.txt]
    outs: [b.txt]
"""


def test_clock_attributes_time_between_stage_lines() -> None:
    clock = StageClock(0.0)
    clock.line("Running stage 'sample':", 1.0)
    clock.line("> python -m stages.pipeline.sample", 1.1)
    clock.line("Running stage 'train@gru':", 5.5)
    clock.line("Stage 'report' didn't change, skipping", 7.0)
    clock.line("Updating lock file 'dvc.lock'", 7.2)
    clock.line("Stage 'evaluate@gru' is cached - skipping run, checking out outputs", 8.0)
    clock.close(9.0)
    assert clock.ran == {"sample": 4.5, "train@gru": 1.5}
    assert clock.skipped == ["report"]
    assert clock.restored == ["evaluate@gru"]


def _dvc(repo: Path, *args: str) -> None:
    dvc = Path(sys.executable).parent / "dvc"
    subprocess.run([str(dvc), *args], cwd=repo, check=True, capture_output=True)


@pytest.fixture
def project(tmp_path: Path) -> Path:
    repo = tmp_path / "p"
    repo.mkdir()
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    _dvc(repo, "init", "-q")
    _dvc(repo, "config", "core.analytics", "false")
    (repo / "dvc.yaml").write_text(DVC_YAML)
    return repo


def test_real_dvc_repro_is_timed_per_stage(project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(project)
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    out = project / "perf" / "repro.json"
    assert repro_timed.main(["-o", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["from_scratch"] and rec["stages_run"] == 2 and rec["stages_skipped"] == 0
    assert set(rec["stage_s"]) == {"slow", "quick"}
    assert rec["stage_s"]["slow"] >= 1.5 > rec["stage_s"]["quick"] - 1.0
    assert rec["total_s"] >= sum(rec["stage_s"].values()) - 0.2
    assert (project / "b.txt").read_text() == "aa"
    # nothing to do: both stages skipped, not a from-scratch record
    assert repro_timed.main(["-o", str(out)]) == 0
    again = json.loads(out.read_text())
    assert again["stages_run"] == 0 and again["stages_skipped"] == 2
    assert not again["from_scratch"]


def test_dvc_failure_is_passed_on(project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(project)
    (project / "dvc.yaml").write_text(DVC_YAML.replace("time.sleep(1.5)", "1/0"))
    out = project / "repro.json"
    assert repro_timed.main(["-o", str(out)]) != 0
    assert json.loads(out.read_text())["returncode"] != 0


def test_output_is_echoed() -> None:
    buf = io.StringIO()
    rc, clock, _ = repro_timed.run_timed(
        [sys.executable, "-c", "print(\"Running stage 'x':\"); print('hello')"], buf)
    assert rc == 0 and buf.getvalue() == "Running stage 'x':\nhello\n"
    assert list(clock.ran) == ["x"]
