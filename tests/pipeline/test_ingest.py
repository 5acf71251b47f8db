"""Ingest: typed tables per role, manifest counts, duplicates, disorder, bad rows, missing roles."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest
from factories import JOINTS, jpeg_bytes, write_small_recording

from stages.io.roles import Roles
from stages.pipeline.ingest import IngestParams, ingest, ingest_to


def test_tables_and_manifest(tmp_path: Path) -> None:
    rec = tmp_path / "s1.mcap"
    write_small_recording(rec)
    out = tmp_path / "out"
    manifest = ingest_to(rec, out, Roles(), IngestParams())
    joints = pl.read_parquet(out / "joints.parquet")
    j = manifest["roles"]["joints"]
    assert j["messages"] == 102 and j["duplicates"] == 1 and j["out_of_order"] == 1
    assert joints.height == 100  # the NaN joint state is dropped and counted, as in ee_labels
    assert j["dropped"] == {"non_finite_position": 1}
    assert joints["time_ns"].is_sorted()
    assert j["rate_hz"] == pytest.approx(125.0, rel=0.02)
    assert joints["name"][0].to_list() == list(JOINTS)
    trials = pl.read_parquet(out / "trials.parquet")
    assert trials["event"].to_list() == ["start", "end"]
    assert manifest["roles"]["trials"]["dropped"] == {"malformed trial JSON": 1}
    tf = pl.read_parquet(out / "tf_static.parquet")
    assert sorted(tf["child"].to_list()) == ["camera_a_optical", "camera_b_optical"]
    img = pl.read_parquet(out / "hand_image.parquet")
    assert img.height == 30 and img["nbytes"].to_list() == [len(jpeg_bytes())] * 30
    assert sum(manifest["roles"]["hand_image"]["dropped"].values()) == 1  # the corrupt frame
    assert manifest["roles"]["hand_image"]["rate_hz"] == pytest.approx(30.0, rel=0.01)
    assert set(manifest["roles_missing"]) == {"face_image", "face_info"}
    assert "/unrelated" in manifest["other_topics"]
    # books balance per role: rows + dropped + duplicates == messages (TF: one row per transform)
    for role, info in manifest["roles"].items():
        if role != "tf_static":
            assert (
                info["rows"] + sum(info["dropped"].values()) + info["duplicates"]
                == info["messages"]
            )


def test_partial_recording_and_determinism(tmp_path: Path) -> None:
    rec = tmp_path / "nocam.mcap"
    write_small_recording(rec, cameras=False)
    a, b = tmp_path / "a", tmp_path / "b"
    ingest_to(rec, a, Roles(), IngestParams())
    ingest_to(rec, b, Roles(), IngestParams())
    names = sorted(p.name for p in a.iterdir())
    assert "hand_image.parquet" not in names and "joints.parquet" in names
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n
    _, manifest = ingest(rec, Roles(), IngestParams())
    assert {"face_image", "hand_image", "hand_info"} <= set(manifest["roles_missing"])


@pytest.mark.parametrize("content", [b"", b"\x00garbage\xff" * 100])
def test_unreadable_file_gives_one_error_line(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    res = subprocess.run(
        [sys.executable, "-m", "stages.cli", "ingest", str(bad), "-o", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "bad.mcap" in lines[0]
    assert "Traceback" not in res.stderr


def test_unsafe_session_name_refused(tmp_path: Path) -> None:
    from stages.core.errors import ReachcastError
    from stages.core.recordings import session_name

    assert session_name(tmp_path / "p01-reach.mcap") == "p01-reach"
    for bad in ("..mcap", ".hidden.mcap", "a b.mcap"):
        with pytest.raises(ReachcastError):
            session_name(tmp_path / bad)


def test_tf_over_time_is_ingested_and_never_missing(tmp_path: Path) -> None:
    """/tf (camera poses over time) gets its own table; a recording without it lacks nothing."""
    from stages.io.records import TFMessage, Transform
    from stages.io.writer import RecordingWriter

    rec = tmp_path / "moving.mcap"
    with RecordingWriter(rec) as w:
        for i in range(5):
            t = 10**9 + i * 10**8
            tr = Transform(t, "base_link", "camera_b_optical", (0.1 * i, 0.0, 1.0),
                           (0.0, 0.0, 0.0, 1.0))  # fmt: skip
            w.write("/tf", TFMessage(t, t, (tr,)))
    out = tmp_path / "out"
    manifest = ingest_to(rec, out, Roles(), IngestParams())
    tf = pl.read_parquet(out / "tf.parquet")
    assert tf["tx"].to_list() == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert tf["time_ns"].to_list() == [10**9 + i * 10**8 for i in range(5)]
    assert manifest["roles"]["tf"]["messages"] == 5
    assert "tf" not in manifest["roles_missing"]
    plain = tmp_path / "plain.mcap"
    write_small_recording(plain)
    assert "tf" not in ingest(plain, Roles(), IngestParams())[1]["roles_missing"]
