"""A command never destroys what it was given: outputs checked, written whole, announced."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import inject as inj
import pytest
from pipeline import params_file

ROOT = Path(__file__).resolve().parents[2]
FILE_STAGES = ["glove", "ee-labels", "head-pose", "hand-track"]


def cli(*argv: str | Path, timeout: float = 120, **kw: object) -> subprocess.CompletedProcess[str]:
    """Run `reachcast ARGV` as a user would, in a child process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "stages.cli", *map(str, argv)], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=timeout, **kw,  # type: ignore[call-overload]
    )  # fmt: skip


def one_error(p: subprocess.CompletedProcess[str], *needles: str) -> str:
    """Assert exit 1 and exactly one stderr line, an `error:` naming every needle; return it."""
    lines = p.stderr.splitlines()
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert "Traceback" not in p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def tree(folder: Path) -> dict[str, bytes]:
    """Return {relative path: bytes} of every file under folder."""
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*"))
            if f.is_file()}  # fmt: skip


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "s01-reach.mcap"
    inj.write(path, inj.session_messages(frames=6, joints=200, glove=120))
    return path


@pytest.fixture(scope="module")
def params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return params_file(tmp_path_factory.mktemp("params") / "params.yaml")


@pytest.mark.parametrize("stage", FILE_STAGES)
def test_output_onto_its_own_input_is_refused(stage: str, rec: Path, params: Path,
                                              tmp_path: Path) -> None:  # fmt: skip
    copy = tmp_path / rec.name
    copy.write_bytes(rec.read_bytes())
    before = copy.read_bytes()
    one_error(cli(stage, copy, "-o", copy, "--params", params), str(copy), "is the input")
    assert copy.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [rec.name]


def test_output_inside_or_around_the_input_is_refused(rec: Path, params: Path,
                                                      tmp_path: Path) -> None:  # fmt: skip
    bag = tmp_path / "bag"
    bag.mkdir()
    inj.write(bag / "bag_0.mcap", inj.session_messages(frames=2, joints=20, glove=20))
    before = tree(tmp_path)
    one_error(cli("glove", bag, "-o", bag / "x.parquet", "--params", params), "inside the input")
    # ingest replaces its folder whole: a folder that holds the input would take it along
    copy = tmp_path / "data" / rec.name
    copy.parent.mkdir()
    copy.write_bytes(rec.read_bytes())
    one_error(cli("ingest", copy, "-o", tmp_path / "data", "--params", params),
              "contains the input")
    assert tree(tmp_path) == {**before, f"data/{rec.name}": rec.read_bytes()}


def test_ingest_never_deletes_files_it_did_not_write(rec: Path, params: Path,
                                                     tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.parquet").write_bytes(b"my thesis data")
    (out / ".notes.tmp").write_bytes(b"mine too")
    one_error(cli("ingest", rec, "-o", out, "--params", params), "did not write")
    assert tree(out) == {"precious.parquet": b"my thesis data", ".notes.tmp": b"mine too"}
    # its own earlier output is replaced whole (a role that is gone leaves no stale table)
    fresh = tmp_path / "fresh"
    assert cli("ingest", rec, "-o", fresh, "--params", params).returncode == 0
    first = tree(fresh)
    assert "manifest.json" in first and "glove.parquet" in first
    manifest = json.loads(first["manifest.json"])
    assert sorted(manifest["files"]) == sorted(first)
    assert cli("ingest", rec, "-o", fresh, "--params", params).returncode == 0
    assert tree(fresh) == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh", "out"]  # no temp left beside


def test_a_failed_ingest_leaves_the_previous_output_whole(rec: Path, params: Path,
                                                          tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "out"
    assert cli("ingest", rec, "-o", out, "--params", params).returncode == 0
    before = tree(out)
    other = tmp_path / "s02-reach.mcap"
    inj.write(other, inj.session_messages(frames=6, joints=400, glove=200))

    def small_files() -> None:  # a file system that fills up: writes beyond 2 KB fail (EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))

    p = cli("ingest", other, "-o", out, "--params", params, preexec_fn=small_files)
    one_error(p, "File too large")
    assert tree(out) == before  # the previous recording's complete output, nothing mixed in
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out", "s02-reach.mcap"]


def test_a_table_and_its_metrics_land_together_or_not_at_all(rec: Path, params: Path,
                                                            tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "g.parquet"
    (tmp_path / "g.metrics.json").mkdir()  # the metrics cannot be written there
    one_error(cli("glove", rec, "-o", out, "--params", params), "g.metrics.json", "is a folder")
    assert not out.exists()

    def tiny() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    out2 = tmp_path / "h.parquet"
    one_error(cli("glove", rec, "-o", out2, "--params", params, preexec_fn=tiny), "too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.metrics.json"]


def test_concurrent_ingests_into_one_folder_all_complete(rec: Path, params: Path,
                                                         tmp_path: Path) -> None:  # fmt: skip
    ref = tmp_path / "ref"
    assert cli("ingest", rec, "-o", ref, "--params", params).returncode == 0
    want = tree(ref)
    for round_ in range(2):
        out = tmp_path / f"out{round_}"
        with ThreadPoolExecutor(6) as ex:
            runs = list(ex.map(lambda _, o=out: cli("ingest", rec, "-o", o, "--params", params),
                               range(6)))  # fmt: skip
        assert [r.returncode for r in runs] == [0] * 6, [r.stderr for r in runs]
        assert tree(out) == want
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda t: t / "afile" / "out.parquet", "is a file"),
        (lambda t: t, "is a folder"),
        (lambda t: Path("/proc/reachcast/out.parquet"), "/proc"),
    ],
    ids=["parent-is-a-file", "existing-folder", "proc"],
)
def test_bad_output_paths_give_one_error(make: object, needle: str, rec: Path, params: Path,
                                         tmp_path: Path) -> None:  # fmt: skip
    (tmp_path / "afile").write_text("x")
    out = make(tmp_path)  # type: ignore[operator]
    one_error(cli("ee-labels", rec, "-o", out, "--params", params), needle)
    assert (tmp_path / "afile").read_text() == "x"


def test_a_newline_in_a_file_name_cannot_forge_a_line(params: Path, tmp_path: Path) -> None:
    evil = tmp_path / "x\nerror: forged.mcap"
    evil.write_bytes(b"not a recording at all")
    line = one_error(cli("inspect", evil, "--params", params))
    assert "\\n" in line and "forged" in line


def test_every_stage_announces_a_salvaged_recording(rec: Path, params: Path,
                                                    tmp_path: Path) -> None:  # fmt: skip
    src = tmp_path / "big.mcap"  # 2 s of every role, interleaved in small chunks
    inj.write(src, inj.session_messages(frames=60, joints=250, glove=200), chunk_size=16_384)
    damaged = tmp_path / "s03-reach.mcap"
    for i in range(2, 12):  # ten chunks in a row: every role loses messages
        inj.corrupt_chunk(src if i == 2 else damaged, damaged, i)
    for stage in ["ingest", "glove", "ee-labels", "hand-track", "head-pose"]:
        out = tmp_path / (stage if stage == "ingest" else f"{stage}.parquet")
        p = cli(stage, damaged, "-o", out, "--params", params)
        assert p.returncode == 0, p.stderr
        warnings = [ln for ln in p.stderr.splitlines() if ln.startswith("warning:")]
        assert len(warnings) == 1 and "damaged recording" in warnings[0], (stage, p.stderr)
        assert "chunk(s) skipped" in warnings[0]
        metrics = (out / "manifest.json") if stage == "ingest" else out.with_suffix(".metrics.json")
        salvage = json.loads(metrics.read_text())["salvage"]
        assert salvage["damaged"] and salvage["skipped_chunks"] >= 1, (stage, salvage)
    clean = cli("glove", rec, "-o", tmp_path / "clean.parquet", "--params", params)
    assert clean.returncode == 0 and "warning" not in clean.stderr
    assert not json.loads((tmp_path / "clean.metrics.json").read_text())["salvage"]["damaged"]


def _children(pid: int) -> set[int]:
    """Return every live descendant pid of `pid` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pids: set[int]) -> set[int]:
    """Return the pids that still run (a zombie has stopped: it only waits to be reaped)."""
    out = set()
    for pid in pids:
        try:
            if "zombie" not in Path(f"/proc/{pid}/status").read_text().lower():
                out.add(pid)
        except OSError:
            continue
    return out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_the_main_process_stops_it_and_its_workers(sig: signal.Signals,
                                                               tmp_path: Path) -> None:  # fmt: skip
    rec = tmp_path / "s04-face.mcap"
    inj.write(rec, inj.session_messages(frames=1500, joints=10, glove=10))
    params = params_file(tmp_path / "params.yaml", workers=2)
    out = tmp_path / "hp.parquet"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "stages.cli", "head-pose", str(rec), "-o", str(out),
         "--params", str(params)], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(_children(proc.pid)) < 3:  # workers up
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(1.0)  # well inside the frames
        workers = _children(proc.pid)
        os.kill(proc.pid, sig)  # the main process alone, as `timeout` or a scheduler does
        # a generous deadline, not a speed: on a loaded machine (load 8 on 2 cores) the exit
        # takes longer, and only a process that never stops fails
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode in (130, 143), (proc.returncode, err)
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("error: ")
    deadline = time.monotonic() + 120
    while (alive := _alive(workers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive, alive
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml", rec.name]
    again = cli("head-pose", rec, "-o", out, "--params", params)  # the next run completes
    assert again.returncode == 0, again.stderr
    assert json.loads(out.with_suffix(".metrics.json").read_text())["rows_in"] == 1500
