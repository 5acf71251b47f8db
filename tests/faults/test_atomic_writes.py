"""A per-recording stage killed (SIGKILL) mid-write leaves nothing a later run takes as valid,
and the next run completes with the bytes of an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import inject as inj
import pyarrow.parquet as pq
import pytest
from pipeline import ROOT, params_file

from stages.core.incremental import STAMP_SUFFIX
from stages.per_recording import main as per_recording

SESSION = "s01-reach"
# per_recording arguments of the two stages exercised (as dvc.yaml runs them)
COMMANDS = {
    "ingest": ["ingest", "--suffix", "", "--sections", "roles", "ingest",
               "--code", "stages/ingest.py", "stages/io"],
    "ee-labels": ["ee-labels", "--sections", "roles", "ee_labels",
                  "--code", "stages/ee_labels.py", "stages/kinematics"],
}  # fmt: skip


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Return (params file, raw folder) with one recording that takes a second or two to ingest."""
    tmp = tmp_path_factory.mktemp("atomic")
    raw = tmp / "raw"
    raw.mkdir()
    inj.write(raw / f"{SESSION}.mcap", inj.session_messages(joints=20_000, glove=3_000))
    return params_file(tmp / "params.yaml", raw_dir=raw), raw


def _start(stage: str, out: Path, params: Path) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "stages.per_recording", *COMMANDS[stage], "--out", str(out),
            "--params", str(params)]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip


def _finish(stage: str, out: Path, params: Path) -> None:
    p = _start(stage, out, params)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err.decode()


def _reference(stage: str, out: Path, params: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Run the stage uninterrupted in this process (cwd as the subprocesses); return its files."""
    monkeypatch.chdir(ROOT)  # the code version names the code paths relative to the root
    assert per_recording([*COMMANDS[stage], "--out", str(out), "--params", str(params)]) == 0
    return _files(out)


def _kill_when(p: subprocess.Popen[bytes], seen: Callable[[], bool], timeout: float = 60) -> bool:
    """SIGKILL p once seen() holds (polled every 2 ms); return whether it was still running."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and p.poll() is None and not seen():
        time.sleep(0.002)
    alive = p.poll() is None
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    return alive


def _files(out: Path) -> dict[str, bytes]:
    """Return {relative path: bytes} of every file under out except the run summary."""
    return {
        str(f.relative_to(out)): f.read_bytes()
        for f in sorted(out.rglob("*"))
        if f.is_file() and f.name != "_summary.json"
    }


def _no_valid_looking_partials(out: Path, reference: dict[str, bytes]) -> None:
    """Every visible Parquet reads in full; a stamp exists only beside complete, final outputs."""
    for f in out.rglob("*.parquet"):
        if not f.name.startswith("."):
            pq.read_table(f)  # raises on a partial file
    for stamp in out.glob(f"*{STAMP_SUFFIX}"):
        target = stamp.name[: -len(STAMP_SUFFIX)]
        want = {k: v for k, v in reference.items() if k.startswith(target) and "stamp" not in k}
        got = {k: v for k, v in _files(out).items() if k in want}
        assert got == want, f"{stamp.name} stands beside incomplete outputs"


def _tmp_files(out: Path) -> list[Path]:
    return [f for f in out.rglob(".*") if f.name.endswith(".tmp")]


def test_ingest_killed_mid_write(setup: tuple[Path, Path], tmp_path: Path,
                                 monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    params, _ = setup
    reference = _reference("ingest", tmp_path / "ref", params, monkeypatch)
    assert f"{SESSION}{STAMP_SUFFIX}" in reference and f"{SESSION}/manifest.json" in reference
    out = tmp_path / "out"
    folder = out / SESSION
    moments: list[tuple[str, Callable[[], bool]]] = [
        ("first table being written", lambda: bool(_tmp_files(out))),
        ("glove table written", lambda: (folder / "glove.parquet").exists()),
        ("manifest written", lambda: (folder / "manifest.json").exists()),
    ]
    killed = 0
    for _name, seen in moments:
        killed += _kill_when(_start("ingest", out, params), seen)
        _no_valid_looking_partials(out, reference)
    assert killed >= 2  # at least two kills landed while the stage was still writing
    _finish("ingest", out, params)
    assert not _tmp_files(out), _tmp_files(out)
    assert _files(out) == reference


def test_feature_stage_killed_mid_write(setup: tuple[Path, Path], tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    params, _ = setup
    reference = _reference("ee-labels", tmp_path / "ref", params, monkeypatch)
    out = tmp_path / "out"
    killed = _kill_when(_start("ee-labels", out, params), lambda: bool(_tmp_files(out)))
    _no_valid_looking_partials(out, reference)
    assert killed
    assert not (out / f"{SESSION}.parquet{STAMP_SUFFIX}").exists()
    _finish("ee-labels", out, params)
    assert _files(out) == reference
