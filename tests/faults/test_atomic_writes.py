"""A per-recording stage killed (SIGKILL) mid-write leaves nothing a later run takes as valid,
and the next run completes with the bytes of an uninterrupted run."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import inject as inj
import pyarrow.parquet as pq
import pytest
import yaml
from pipeline import ROOT, params_file

from stages.core.incremental import STAMP_SUFFIX
from stages.per_recording import main as per_recording

SESSION = "s01-reach"
DVC = str(Path(sys.executable).parent / "dvc")
# per_recording arguments of the two stages exercised (as dvc.yaml runs them)
COMMANDS = {
    "ingest": ["ingest", "--suffix", "", "--sections", "roles", "ingest",
               "--code", "stages/pipeline/ingest.py", "stages/io"],
    "ee-labels": ["ee-labels", "--sections", "roles", "ee_labels",
                  "--code", "stages/pipeline/ee_labels.py", "stages/kinematics"],
}  # fmt: skip


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Return (params file, raw folder) with one recording that takes a second or two to ingest."""
    tmp = tmp_path_factory.mktemp("atomic")
    raw = tmp / "raw"
    raw.mkdir()
    inj.write(raw / f"{SESSION}.mcap", inj.session_messages(joints=20_000, glove=3_000))
    return params_file(tmp / "params.yaml", raw_dir=raw), raw


def _start(stage: str, out: Path, params: Path, cwd: Path = ROOT) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "stages.per_recording", *COMMANDS[stage], "--out", str(out),
            "--params", str(params)]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip


def _finish(stage: str, out: Path, params: Path, cwd: Path = ROOT) -> None:
    p = _start(stage, out, params, cwd)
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


def _dvc_repo(tmp: Path, recording: Path) -> Path:
    """A git + DVC repo with the project's code and dvc.yaml's ingest stage as the lead wrote it."""
    repo = tmp / "repo"
    shutil.copytree(ROOT / "stages", repo / "stages", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "schemas", repo / "schemas")
    (repo / "data/raw").mkdir(parents=True)
    shutil.copy(recording, repo / "data/raw" / recording.name)
    params_file(repo / "params.yaml", raw_dir=Path("data/raw"))
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    (repo / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"ingest": stages["ingest"]}}))
    for cmd in (["git", "init", "-q"], [DVC, "init", "-q"]):
        subprocess.run(cmd, cwd=repo, check=True, env=_env(), capture_output=True)
    return repo


def _env() -> dict[str, str]:
    venv_bin = str(Path(sys.executable).parent)  # dvc.yaml's `python` is this one
    return {**os.environ, "PATH": f"{venv_bin}:{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}


def _dvc_repro(repo: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([DVC, "repro", "ingest"], cwd=repo, env=_env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip


def test_dvc_repro_after_a_kill_completes_with_the_same_bytes(
    setup: tuple[Path, Path], tmp_path: Path
) -> None:
    """SIGKILL the whole `dvc repro` mid-write; the next `dvc repro` finishes, same outputs."""
    _, raw = setup
    repo = _dvc_repo(tmp_path, raw / f"{SESSION}.mcap")
    out = repo / "data/interim"
    p = _dvc_repro(repo)
    end = time.monotonic() + 120
    while time.monotonic() < end and p.poll() is None and not _tmp_files(out):
        time.sleep(0.002)
    assert p.poll() is None, "dvc repro ended before writing"
    os.killpg(p.pid, signal.SIGKILL)  # dvc and the stage it runs
    p.wait(timeout=30)
    assert not (repo / "dvc.lock").exists()  # DVC recorded nothing for the killed run
    _no_valid_looking_partials(out, {})
    p = _dvc_repro(repo)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err.decode()
    lock = yaml.safe_load((repo / "dvc.lock").read_text())
    assert lock["stages"]["ingest"]["outs"][0]["path"] == "data/interim"
    assert not _tmp_files(out)
    args = shlex.split(yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]["ingest"]["cmd"])
    ref = tmp_path / "ref"
    args[args.index("--out") + 1] = str(ref)  # the same command, uninterrupted, elsewhere
    subprocess.run([sys.executable, *args[1:]], cwd=repo, env=_env(), check=True,
                   capture_output=True)  # fmt: skip
    assert _files(out) == _files(ref)
