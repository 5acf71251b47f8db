"""Hostile params and signals (issue 27, cases 9, 14, 16, 17, 18, 20), each run as a user would.

Each case gives one `error:` line and writes nothing, or a correct result with exit 0.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import inject as inj
import polars as pl
import pytest
from test_outputs_safety import ROOT

from stages.core.params import load_section, load_yaml
from stages.core.reading import Unreadable, read_small

PROJECT = (ROOT / "params.yaml").read_text()


def reachcast(*argv: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stages.cli", *map(str, argv)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=300)  # fmt: skip


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "p01-reach.mcap"
    inj.write(path, inj.session_messages())
    return path


def refused(proc: subprocess.CompletedProcess[str], pattern: str) -> None:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert re.fullmatch(pattern, line), line


def with_scale(value: str) -> str:
    """The project's params with glove.scale_deg (a float) set to the text `value`."""
    text, n = re.subn(r"(\n  scale_deg: )[^\n#]*", lambda m: m.group(1) + value + " ", PROJECT,
                      count=1)  # fmt: skip
    assert n == 1
    return text


LAUGHS = "".join(
    [f"x-{c}: &{c} [{', '.join([f'*{p}'] * 9) if p else ', '.join(['lol'] * 9)}]\n"
     for p, c in zip(["", *"abcdefgh"], "abcdefghi", strict=True)]
)  # 9 levels of 9: 387 million strings (490 million values with the lists) from 1 KB


@pytest.mark.parametrize(("name", "text", "pattern"), [
    ("400 digits", with_scale("9" * 400),
     r"error: .*: not valid YAML \(line \d+, column \d+: an integer of 400 digits is out of "
     r"range \(at most 32\)\)"),
    ("5000 digits", with_scale("9" * 5000),
     r"error: .*: not valid YAML \(line \d+, column \d+: an integer of 5000 digits .*\)"),
    ("2^64 in an int field", re.sub(r"(\nhand_track:[^\n]*\n(?:  [^\n]*\n)*?  chunk_frames: )",
                                    r"\g<1>18446744073709551616 #", PROJECT, count=1),
     r"error: .*:hand_track\.chunk_frames: out of range \(at most 2\^63 - 1\), got an integer "
     r"of 20 digits"),
    ("laughs in roles", LAUGHS + PROJECT.replace("\nroles:\n", "\nroles:\n  extra: *i\n", 1),
     r"error: .*: expands to 4\.9e\+08 values through its aliases \(\*name\), over the 100000 "
     r"a params file may hold"),
    ("laughs in gap_factor", LAUGHS + re.sub(r"\n  gap_factor: [^\n]*", "\n  gap_factor: *i",
                                             PROJECT, count=1),
     r"error: .*: expands to 9\.26e\+08 values .*"),
    ("an alias inside itself", "x-a: &a [1, *a]\n" + PROJECT,
     r"error: .*: an alias \(\*name\) refers to the value that holds it"),
])  # fmt: skip
def test_hostile_params_text_is_one_error(tmp_path: Path, recording: Path, name: str, text: str,
                                          pattern: str) -> None:  # fmt: skip
    p = tmp_path / "params.yaml"
    p.write_text(text)
    command = "hand-track" if "int field" in name else "glove"
    proc = reachcast(command, recording, "-o", tmp_path / "out.parquet", "--params", p,
                     cwd=tmp_path)  # fmt: skip
    refused(proc, pattern)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["params.yaml"]


def test_params_not_a_small_regular_file_are_one_error(tmp_path: Path, recording: Path) -> None:
    """A symlink loop, /dev/zero, a FIFO (which would block forever) and a 2 MB file."""
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    os.mkfifo(tmp_path / "fifo.yaml")
    (tmp_path / "big.yaml").write_text(PROJECT + "#" * (2 << 20))
    for params, why in ((tmp_path / "loop1", "is a symlink loop: cannot tell where it leads"),
                        ("/dev/zero", "cannot read params file \\(a character device, not a "
                                      "regular file\\)"),
                        (tmp_path / "fifo.yaml", "cannot read params file \\(a FIFO, not a "
                                                 "regular file\\)"),
                        (tmp_path / "big.yaml", "cannot read params file \\(\\d+ bytes, over "
                                                "the 1048576-byte limit\\)")):  # fmt: skip
        out = tmp_path / "out" / "o.parquet"
        proc = reachcast("glove", recording, "-o", out, "--params", params, cwd=tmp_path)
        refused(proc, f"error: {re.escape(str(params))}: {why}")
        assert not (tmp_path / "out").exists()


def test_read_small_never_blocks_and_never_reads_past_its_limit(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "f")
    with pytest.raises(Unreadable, match="a FIFO, not a regular file"):
        read_small(tmp_path / "f", 10)
    (tmp_path / "a").write_bytes(b"x" * 11)
    with pytest.raises(Unreadable, match="11 bytes, over the 10-byte limit"):
        read_small(tmp_path / "a", 10)
    assert read_small(tmp_path / "a", 11) == b"x" * 11
    with pytest.raises(Unreadable, match="a folder, not a regular file"):
        read_small(tmp_path, 10)


def test_merge_keys_and_anchors_within_the_cap_still_load(tmp_path: Path) -> None:
    p = tmp_path / "p.yaml"
    p.write_text("a: &x {p: 1}\nb:\n  <<: *x\n  q: 2\nc: [*x, *x]\n")
    assert load_yaml(p) == {"a": {"p": 1}, "b": {"p": 1, "q": 2}, "c": [{"p": 1}, {"p": 1}]}


def test_the_simulator_writes_trials_on_roles_trials(tmp_path: Path) -> None:
    """Case 9: `roles.trials: /task/trial` gives a sample whose trials the datasets find."""
    from stages.io.roles import Roles
    from stages.pipeline.sample import SampleParams, config
    from stages.sim.session import SessionSpec, session_streams

    roles = Roles(trials="/task/trial", tf_static="/lab/tf_static")
    sp = load_section(SampleParams, "sample", ROOT / "params.yaml")
    spec = SessionSpec("p01-poses", "poses", 1, poses=1, repetitions=1)
    s = session_streams(spec, config(sp, roles))
    assert {t for _, t, _ in s.streams["trial"]} == {"/task/trial"}
    assert {t for _, t, _ in s.streams["tf_static"]} == {"/lab/tf_static"}
    assert len(s.events) == 2  # the repetition's start and end, on the topic the roles name


def test_training_on_a_dataset_without_usable_sessions_is_one_error(tmp_path: Path) -> None:
    """Case 9: motion_dataset kept no session; split warns and train_motion names the fix."""
    ds = tmp_path / "datasets"
    ds.mkdir()
    cols = {"session": pl.String, "participant": pl.Int64, "pose": pl.Int64,
            "repetition": pl.Int64}  # fmt: skip
    pl.DataFrame(schema=cols).write_parquet(ds / "hand_motion.parquet")
    pl.DataFrame({"session": ["p01-reach"] * 4, "participant": [1] * 4,
                  "trial": [1, 2, 3, 4]}).write_parquet(ds / "reach.parquet")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    split = subprocess.run(
        [sys.executable, "-m", "stages.pipeline.split", "--params", str(ROOT / "params.yaml"),
         "--reach", str(ds / "reach.parquet"), "--motion", str(ds / "hand_motion.parquet"),
         "-o", str(ds / "splits.json")], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=300)  # fmt: skip
    assert split.returncode == 0, split.stderr
    assert f"warning: {ds / 'hand_motion.parquet'} holds no repetitions" in split.stderr
    train = subprocess.run(
        [sys.executable, "-m", "stages.pipeline.train", "--model", "var", "--params",
         str(ROOT / "params.yaml"), "--datasets", str(ds), "--models-dir", str(tmp_path / "m"),
         "--perf-dir", str(tmp_path / "perf")], cwd=tmp_path, env=env, capture_output=True,
        text=True, timeout=300)  # fmt: skip
    refused(train, r"error: splits\.json: motion fold seed/\w+ has no training repetitions: "
                   r"hand_motion\.parquet holds none it can use .*")


def _user_signals() -> None:
    """In the child: SIGINT and SIGTERM as a user's terminal gives them. A job started with `&`
    by a non-interactive shell (a CI script, `nohup ... &`) inherits SIGINT ignored, and a
    command rightly keeps an ignored signal ignored."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)


def _start(argv: list[str], cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "stages.cli", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_user_signals)  # fmt: skip


def _finish(proc: subprocess.Popen[str]) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_the_libraries_import_is_one_line(tmp_path: Path, recording: Path,
                                                         sig: signal.Signals) -> None:  # fmt: skip
    """Case 16: the signal lands while `stages.cli` and its libraries import (before main)."""
    proc = _start(["glove", str(recording), "-o", str(tmp_path / "o.parquet")], ROOT)
    time.sleep(0.3)  # python itself is up; numpy, polars and the rest are importing
    os.kill(proc.pid, sig)
    out, err = _finish(proc)
    word = "interrupted" if sig == signal.SIGINT else "terminated"
    assert (proc.returncode, err, out) == (128 + sig, f"error: {word}\n", "")
    assert not (tmp_path / "o.parquet").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_just_after_the_output_is_in_place_leaves_exit_0(
        tmp_path: Path, recording: Path, sig: signal.Signals) -> None:
    """Case 17: once the result is renamed into place the command has succeeded: a signal then
    (while it prints and exits) is ignored, not an exit status of -2 or -15."""
    out = tmp_path / "o.parquet"
    proc = _start(["glove", str(recording), "-o", str(out)], ROOT)
    deadline = time.monotonic() + 240
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    for _ in range(20):  # a burst, as an impatient user sends
        if proc.poll() is not None:
            break
        os.kill(proc.pid, sig)
        time.sleep(0.005)
    stdout, err = _finish(proc)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "error:" not in err
    assert stdout.startswith("glove: ") and pl.read_parquet(out).height > 0
