"""SIGTERM while annotate writes its MCAP (issue 27, case 15): one `error:` line, no temp left.

It was a SIGSEGV (exit -11, the temp left, no line): the OpenVINO models of head pose had left
the main thread's signal stack unmapped, so the kernel could not deliver the signal at all
(stages.vision.face._openvino_core). The annotate child writes each message 10 ms apart
(`SLOW_WRITER`) so that the signal, sent as soon as the temp appears, lands inside the write
phase on any machine; nothing else about the command changes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import inject as inj
import pytest
from test_outputs_safety import ROOT

from stages.vision import face

PARAMS = "roles: {}\nhead_pose: {workers: 1}\nhand_track: {workers: 1}\n"  # models in-process
SLOW_WRITER = """\
import sys, time
sys.argv[0] = "reachcast"
import stages
from stages.core import interrupts
from stages.cli import main
check = interrupts.check
def slow_check():
    time.sleep(0.01)
    check()
interrupts.check = slow_check  # annotate's write loop calls it once per message
sys.exit(main())
"""


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("sigwrite")
    rec = inj.write(d / "p01-reach.mcap", inj.session_messages(frames=60, joints=240,
                                                                glove=180, trials=2))  # fmt: skip
    params = d / "params.yaml"
    params.write_text(PARAMS)
    return rec, params


def test_sigterm_in_the_write_phase_is_one_line_and_no_temp(
        session: tuple[Path, Path], tmp_path: Path) -> None:  # fmt: skip
    rec, params = session
    out = tmp_path / "out.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, "annotate", str(rec), "-o", str(out),
         "--params", str(params)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        while (proc.poll() is None and time.monotonic() < deadline
               and not list(tmp_path.glob(".out.mcap*"))):  # fmt: skip
            time.sleep(0.001)
        assert proc.poll() is None, proc.communicate()
        os.kill(proc.pid, signal.SIGTERM)
        stdout, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, (proc.returncode, err)
    assert [x for x in err.splitlines() if x.startswith("error:")] == ["error: terminated"], err
    assert "Traceback" not in err and stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no temp, no output


@pytest.mark.skipif(not face.openvino_installed(), reason="OpenVINO is not installed")
def test_openvino_models_freed_in_creation_order_leave_signals_deliverable() -> None:
    """The mechanism itself: two models, freed first-made first (a plugin restoring a signal
    stack the other had unmapped), then a signal whose handler must run."""
    code = """\
import os, signal, sys
import stages
from stages.core import assets
from stages.vision import face
blob = assets.path(assets.FACE_DETECTOR_FULL_RANGE).read_bytes()
a, b = face.Model(blob, "openvino"), face.Model(blob, "openvino")
del a
del b
signal.signal(signal.SIGTERM, lambda *_: sys.exit(7))
os.kill(os.getpid(), signal.SIGTERM)
"""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=240)  # fmt: skip
    assert p.returncode == 7, (p.returncode, p.stderr)
