"""Security: safe checkpoint loading only, recording text escaped in the report, session names
that cannot leave data/, and chunk-size claims refused without allocating them."""

from __future__ import annotations

import ast
import json
import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path

import inject as inj
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from pipeline import ROOT, params_file, run_cli

from stages.core.errors import ReachcastError
from stages.core.recordings import find_recordings, session_name
from stages.io.writer import RecordingWriter
from stages.models.loop import load_checkpoint, save_checkpoint
from stages.per_recording import main as per_recording

STAGES_DIR = ROOT / "stages"
EVIL_TYPE = "<img src=x onerror=alert(1)>"
EVIL_TOPIC = "/<script>alert(1)</script>"


# --- checkpoints -----------------------------------------------------------------------------


def _calls(tree: ast.AST) -> list[tuple[str, ast.Call]]:
    """Return (dotted callee, call) for every call of an attribute, e.g. ("torch.load", call)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            v = node.func.value
            if isinstance(v, ast.Name):
                out.append((f"{v.id}.{node.func.attr}", node))
    return out


def test_every_torch_load_uses_weights_only_and_nothing_unpickles() -> None:
    """Scan stages/: torch.load(..., weights_only=True) only; no pickle/yaml/numpy unpickling."""
    loads, bad = 0, []
    for path in sorted(STAGES_DIR.rglob("*.py")):
        for name, call in _calls(ast.parse(path.read_text(), str(path))):
            where = f"{path.relative_to(ROOT)}:{call.lineno}"
            kw = {k.arg: k.value for k in call.keywords}
            if name == "torch.load":
                loads += 1
                w = kw.get("weights_only")
                if not (isinstance(w, ast.Constant) and w.value is True):
                    bad.append(f"{where}: torch.load without weights_only=True")
            elif name in ("pickle.load", "pickle.loads", "yaml.load", "yaml.unsafe_load",
                          "marshal.loads", "dill.load", "joblib.load"):  # fmt: skip
                bad.append(f"{where}: {name}")
            elif name == "np.load" and "allow_pickle" in kw:
                bad.append(f"{where}: np.load(allow_pickle=...)")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
                    node.func.id in ("eval", "exec"):  # fmt: skip
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.func.id}()")
    assert loads >= 1  # the scan sees the model loader
    assert not bad, bad


class _Payload:
    """Unpickling this runs code: it creates the file named in `marker`."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (open, (self.marker, "w"))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_malicious_checkpoint_is_refused(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"family": "mlp", "config": {}, "state_dict": _Payload(str(marker))}, evil)
    legacy = tmp_path / "legacy.pt"
    legacy.write_bytes(pickle.dumps({"state_dict": _Payload(str(marker))}))
    for path in (evil, legacy):
        with pytest.raises(ReachcastError, match="cannot load checkpoint"):
            load_checkpoint(path)
    assert not marker.exists()
    good = save_checkpoint(tmp_path / "ok.pt", "mlp", {"hidden": [2]}, torch.nn.Linear(2, 1))
    ck = load_checkpoint(good)
    assert ck["family"] == "mlp" and ck["state_dict"]["weight"].shape == (1, 2)


# --- strings from recordings in the report -----------------------------------------------------


def test_recording_strings_are_escaped_in_the_report(tmp_path: Path) -> None:
    """A message type and a topic named like markup travel ingest -> ee-labels -> the page."""
    msgs = [m for m in inj.session_messages(frames=0, glove=0) if m.topic != inj.JOINTS]
    rec = tmp_path / "s01-reach.mcap"
    with RecordingWriter(rec) as w:  # joints as JSON of a hostile type, and one odd topic
        for m in msgs:
            w.write(m.topic, m.record, log_time=m.log_time)
        w.write_json(inj.JOINTS, b'{"x": 1}', log_time=inj.T0, schema_name=EVIL_TYPE)
        w.write_json(EVIL_TOPIC, b'{"x": 1}', log_time=inj.T0, schema_name=EVIL_TYPE)
    root = tmp_path / "root"
    params = params_file(tmp_path / "params.yaml")
    assert run_cli(["ingest", str(rec), "-o", str(root / "data/interim/s01-reach"),
                    "--params", str(params)])[0] == 0  # fmt: skip
    manifest = json.loads((root / "data/interim/s01-reach/manifest.json").read_text())
    assert EVIL_TOPIC in manifest["other_topics"]
    assert any(EVIL_TYPE in k for k in manifest["roles"]["joints"]["dropped"])
    ee_out = root / "data/features/ee/s01-reach.parquet"
    rc, err = run_cli(["ee-labels", str(rec), "-o", str(ee_out), "--params", str(params)])
    assert rc == 0, err
    ee = json.loads((root / "data/features/ee/s01-reach.metrics.json").read_text())
    assert any(EVIL_TYPE in k for k in ee["dropped"])
    rc, err = run_cli(["report", "--root", str(root), "--params", str(params)])
    assert rc == 0, err
    page = (root / "reports/index.html").read_text()
    assert "&lt;img src=x onerror=alert(1)&gt;" in page  # the drop reason is on the page ...
    for raw in (EVIL_TYPE, "<script>alert(1)", "onerror=alert(1)>"):
        assert raw not in page  # ... only as text


# --- session names ---------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.text(min_size=1, max_size=40))
def test_session_names_never_leave_their_folder(name: str) -> None:
    data = Path("/srv/data/interim")
    for rec in (data.parent / f"{name}.mcap", data.parent / name):
        try:
            s = session_name(rec)
        except ReachcastError:
            continue
        except ValueError:  # a name Path itself cannot hold (NUL byte)
            assert "\x00" in name
            continue
        out = Path(os.path.normpath(data / s))
        assert out.parent == data and s not in (".", "..") and "/" not in s, s


def test_odd_recording_names_are_refused_with_one_error_line(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    """`..` or shell metacharacters in raw/ stop the stage before any write."""
    for bad in ("a;touch x.mcap", "$(id).mcap", "..", "-rf.mcap"):
        raw = tmp_path / f"raw{abs(hash(bad))}"
        raw.mkdir()
        if bad == "..":  # the folder above raw/, given as a recording
            with pytest.raises(ReachcastError, match="not safe"):
                session_name(raw / "..")
            continue
        inj.write(raw / bad, inj.session_messages(frames=0, joints=5, glove=0))
        with pytest.raises(ReachcastError, match="not safe"):
            find_recordings(raw)
        out = tmp_path / f"out{abs(hash(bad))}"
        params = params_file(tmp_path / "p.yaml", raw_dir=raw)
        rc = per_recording(["ingest", "--out", str(out), "--suffix", "", "--params", str(params),
                            "--sections", "roles", "ingest", "--code", "stages/pipeline/ingest.py"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 1 and len(err) == 1 and err[0].startswith("error: "), err
        assert "not safe as a folder name" in err[0]
        assert not out.exists()


def test_hidden_entries_are_passed_over_and_listed(tmp_path: Path) -> None:
    """A hidden file (macOS's `._x.mcap`) is not a recording: skipped, and named in the summary."""
    raw = tmp_path / "raw"
    raw.mkdir()
    inj.write(raw / "good.mcap", inj.session_messages(frames=0, joints=5, glove=0))
    (raw / "._good.mcap").write_bytes(b"\x00\x05\x16\x07resource fork")
    assert [p.name for p in find_recordings(raw)] == ["good.mcap"]
    out = tmp_path / "out"
    params = params_file(tmp_path / "p.yaml", raw_dir=raw)
    rc = per_recording(["ingest", "--out", str(out), "--suffix", "", "--params", str(params),
                        "--sections", "roles", "ingest", "--code", "stages/pipeline/ingest.py"])
    assert rc == 0 and (out / "good" / "manifest.json").exists()
    summary = json.loads((out / "_summary.json").read_text())
    assert summary["ignored_entries"] == ["._good.mcap"]


# --- chunk-size claims -----------------------------------------------------------------------


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _bomb(claim: int, compression: str, payload: bytes, *, footer: bool = True) -> bytes:
    """An MCAP file whose one chunk claims `claim` bytes uncompressed."""
    chunk = struct.pack("<QQQI", 1, 2, claim, 0) + _s(compression)
    chunk += struct.pack("<Q", len(payload)) + payload
    data = b"\x89MCAP0\r\n" + _rec(1, _s("ros2") + _s("x")) + _rec(6, chunk)
    if footer:
        data += _rec(15, b"\0" * 4) + _rec(2, b"\0" * 20) + b"\x89MCAP0\r\n"
    return data


_PROBE = """
import sys
from stages.io.reader import open_recording
for p in sys.argv[1:]:
    with open_recording(p) as rec:
        n = sum(1 for _ in rec.messages())
        s = rec.salvage
        print(p, n, s.skipped_chunks, s.truncated, "|".join(s.problems), s.reason, sep="\\t")
hwm = [x for x in open("/proc/self/status") if x.startswith("VmHWM:")]  # peak RSS since exec
print("peak_kib", hwm[0].split()[1])
"""


def test_chunks_claiming_gigabytes_are_refused_without_allocating(tmp_path: Path) -> None:
    import lz4.frame
    import zstandard

    z = zstandard.ZstdCompressor().compress(b"\0" * 4096)
    files = {
        "zstd_8GiB": _bomb(8 << 30, "zstd", z),
        "lz4_8GiB": _bomb(8 << 30, "lz4", lz4.frame.compress(b"\0" * 4096)),
        "none_4GiB": _bomb(4 << 30, "", b"\0" * 64),
        "zstd_64GiB_no_footer": _bomb(64 << 30, "zstd", z, footer=False),
        "record_length_16EiB": b"\x89MCAP0\r\n" + _rec(1, _s("ros2") + _s("x"))
        + struct.pack("<BQ", 6, (1 << 64) - 1) + b"\0" * 64,
    }  # fmt: skip
    paths = []
    for name, data in files.items():
        (tmp_path / f"{name}.mcap").write_bytes(data)
        paths.append(str(tmp_path / f"{name}.mcap"))
    r = subprocess.run([sys.executable, "-c", _PROBE, *paths], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    rows = {Path(x.split("\t")[0]).stem: x.split("\t")[1:] for x in lines[:-1]}
    for name in ("zstd_8GiB", "lz4_8GiB", "none_4GiB", "zstd_64GiB_no_footer"):
        n, skipped, _truncated, problems, _reason = rows[name]
        assert n == "0" and skipped == "1" and "refused" in problems, (name, rows[name])
    n, _, truncated, _, reason = rows["record_length_16EiB"]
    assert n == "0" and truncated == "True" and "record needs" in reason, reason
    peak_mib = int(lines[-1].split()[1]) / 1024
    assert peak_mib < 200, f"peak RSS {peak_mib:.0f} MiB while refusing the chunks"
