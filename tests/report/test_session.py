"""Session quality pages: built from real stage outputs of small recordings, written by report."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages import cli
from stages.core.errors import MissingRoleError
from stages.io.roles import Roles
from stages.pipeline import ee_labels, glove, hand_track, head_pose, ingest, report
from stages.report import session as rs

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "faults"))
import inject as inj

EVIL = "<script>alert(1)</script>"


def write_session(root: Path, name: str, msgs: list[inj.Message]) -> None:
    """Run ingest and the feature stages on one recording; write their outputs under root."""
    (root / "raw").mkdir(exist_ok=True)
    rec = inj.write(root / "raw" / f"{name}.mcap", msgs)
    tables, manifest = ingest.ingest(rec, Roles(), ingest.IngestParams())
    ingest.write_outputs(tables, manifest, root / "data" / "interim" / name)
    for stage, fn, p in (("head_pose", head_pose.head_pose, head_pose.HeadPoseParams(workers=1)),
                         ("hand_track", hand_track.hand_track,
                          hand_track.HandTrackParams(workers=1)),
                         ("ee", ee_labels.ee_labels, ee_labels.EeParams()),
                         ("glove", glove.glove, glove.GloveParams())):  # fmt: skip
        try:
            df, metrics = fn(rec, p, Roles())  # type: ignore[operator]
        except MissingRoleError:  # a role this recording lacks: no table
            continue
        d = root / "data" / "features" / stage
        d.mkdir(parents=True, exist_ok=True)
        df.write_parquet(d / f"{name}.parquet")
        (d / f"{name}.metrics.json").write_text(json.dumps(metrics))


def write_sessions(root: Path) -> None:
    """One all-roles session with faults, and one with only joint states and glove."""
    full = inj.session_messages(frames=12, joints=200, glove=120)
    full = inj.flip_jpeg_bytes(full, inj.HAND_TOPIC, {4})
    joints = [m for m in full if m.topic == inj.JOINTS]
    gone = {id(m) for m in joints[80:110]}  # a 0.24 s JointState gap
    write_session(root, "p01-reach", [m for m in full if id(m) not in gone])
    write_session(root, "p02-poses", [m for m in inj.session_messages(frames=4)
                                      if m.topic in (inj.JOINTS, inj.GLOVE)])  # fmt: skip
    (root / "params.yaml").write_text("report:\n  title: test report\n")


def build(root: Path) -> str:
    """Run the report command on root; return the index page."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--params")
    cli.configure("report", parser)
    args = parser.parse_args(["--params", str(root / "params.yaml"), "--root", str(root)])
    assert report.run(args) == 0
    return (root / "reports" / "index.html").read_text()


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("site")
    write_sessions(root)
    build(root)
    return root


def _page(site: Path, name: str) -> str:
    return (site / "reports" / "sessions" / f"{name}.html").read_text()


def test_index_links_every_session_page(site: Path) -> None:
    index = (site / "reports" / "index.html").read_text()
    assert re.findall(r'href="(sessions/[^"]+)"', index) == [
        "sessions/p01-reach.html", "sessions/p02-poses.html"]  # fmt: skip
    assert sorted(p.name for p in (site / "reports" / "sessions").iterdir()) == [
        "p01-reach.html", "p02-poses.html"]  # fmt: skip


def test_full_session_page_has_every_panel(site: Path) -> None:
    html = _page(site, "p01-reach")
    assert re.findall(r'data-figure="([^"]+)"', html) == [
        "timeline", "head", "hand-position", "hand-speed"]  # fmt: skip
    for row in ("face (head_pose)", "marker (hand_track)", "JointState", "glove",
                "trials (events)"):
        assert f">{row}</text>" in html, row
    assert "JointState gap: 0.248 s" in html  # 31 states missing at 8 ms: 0.248 s between two
    assert html.count("trial 1: events") == 1 and html.count("trial 2: events") == 1
    assert "<td>trial cut</td><td>events</td>" in html
    assert "<td>hand_track</td><td>corrupt_compressed_image</td><td class=\"n\">1</td>" in html
    assert "marker found</td><td>11 of 11 frames, 0 rejected" in html


def test_joints_and_glove_only_page_has_no_camera_layers(site: Path) -> None:
    html = _page(site, "p02-poses")
    assert re.findall(r'data-figure="([^"]+)"', html) == ["timeline"]
    assert ">JointState</text>" in html and ">glove</text>" in html
    assert "face (head_pose)" not in html and "marker (hand_track)" not in html
    assert "<td>trial cut</td><td>none</td>" in html


def test_page_is_offline_and_escapes_recording_text(tmp_path: Path) -> None:
    s = rs.SessionData("s", {"roles": {EVIL: {"dropped": {EVIL: 2}}}}, {}, {}, None)
    html = rs.render_session(s)
    assert EVIL not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    csp = re.findall(r'http-equiv="Content-Security-Policy" content="([^"]+)"', html)
    assert len(csp) == 1 and csp[0].startswith("default-src 'none'; style-src 'sha256-")
    assert "<script" not in html and "http" not in html.replace('http-equiv', "")
    assert rs.render_session(s) == html  # same inputs, same bytes


def test_runs_and_gaps() -> None:
    assert rs.runs([0.0, 1.0, 2.0, 3.0], ["a", "a", "b", "a"]) == [
        (0.0, 2.0, "a"), (2.0, 3.0, "b"), (3.0, 3.0, "a")]  # fmt: skip
    t = pl.Series([0, 10, 20, 30, 100, 110]).to_numpy()
    assert rs.gaps(t) == [(30, 100)]


def test_stale_pages_are_removed_and_a_users_page_stays(site: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:  # fmt: skip
    folder = tmp_path / "sessions"
    folder.mkdir()
    old = rs.render_session(rs.SessionData("gone", {"roles": {}}, {}, {}, None))
    (folder / "gone.html").write_text(old)  # a page the report wrote for a session now gone
    (folder / "my-notes.html").write_text("<html><body>mine</body></html>")
    problems = rs.write_pages(site, folder, lambda text, path: path.write_text(text))
    assert problems == [] and sorted(p.name for p in folder.iterdir()) == [
        "my-notes.html", "p01-reach.html", "p02-poses.html"]  # fmt: skip
    assert (folder / "my-notes.html").read_text() == "<html><body>mine</body></html>"
    err = capsys.readouterr().err
    assert "warning: report: left 1 pages in" in err and "my-notes.html" in err


def test_speed_breaks_across_lost_frames() -> None:
    df = pl.DataFrame({"time_ns": [0, 10**8, 2 * 10**8, 3 * 10**8, 4 * 10**8],
                       "x": [0.0, 0.1, None, 0.3, 0.4], "y": [0.0] * 5, "z": [0.0] * 5})
    t, v = rs.speed(df)
    assert t.tolist() == [10**8, 3 * 10**8, 4 * 10**8]
    assert v[0] == pytest.approx(1.0) and np.isnan(v[1]) and v[2] == pytest.approx(1.0)
