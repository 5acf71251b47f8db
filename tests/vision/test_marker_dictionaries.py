"""Every cv2.aruco predefined dictionary: position at known poses, params errors, AprilTag e2e."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import planar
import polars as pl
import pytest

from stages.cli import main
from stages.core import geometry
from stages.pipeline.hand_track import HandTrackParams
from stages.sim import render
from stages.vision import marker

K = render.camera_matrix(hfov_deg=render.HAND_HFOV_DEG)
ALL_NAMES = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))  # aliases included
APRIL = Path(__file__).resolve().parents[1] / "data" / "external" / "apriltag"
R_MARKER = geometry.rz(20.0) @ geometry.rx(195.0)  # printed face toward the camera, tilted
T_MARKER = np.array([0.03, -0.02, 0.45])


@pytest.mark.parametrize("name", ALL_NAMES)
def test_every_predefined_dictionary_gives_the_position_within_mm(name: str) -> None:
    last = marker.dictionary_size(name) - 1  # the highest id: the end of the range works too
    err = []
    far = geometry.rz(-50.0) @ geometry.rx(215.0) @ geometry.ry(20.0)
    for mid, r, t in ((last, R_MARKER, T_MARKER), (last // 2, far, np.array([-0.12, 0.08, 0.8]))):
        tex, s = planar.marker_texture(name, mid, 0.05)
        img = planar.draw(tex, s, r, t, K, rng=np.random.default_rng(mid))
        m = marker.find_marker(marker.make_detector(name), img, mid, 0.05, K)
        assert m is not None and m.marker_id == mid
        err.append(float(np.linalg.norm(m.tvec - t)) * 1000)
    print(f"\n{name}: id {last} at 0.45 m: {err[0]:.3f} mm; id {last // 2} at 0.8 m, tilted "
          f"40 deg: {err[1]:.3f} mm")
    assert err[0] < 1.0 and err[1] < 3.0


def test_params_offer_every_dictionary_once() -> None:
    values = {getattr(cv2.aruco, n): n for n in marker.DICTIONARIES}
    assert len(values) == len(marker.DICTIONARIES) == 22  # no alias twice
    assert {getattr(cv2.aruco, n) for n in ALL_NAMES} == set(values)  # every alias has its name
    field = HandTrackParams.__dataclass_fields__["dictionary"]
    assert field.default == "DICT_4X4_50"
    assert field.metadata["reachcast.rule"].choices == marker.DICTIONARIES
    assert [marker.dictionary_size(n) for n in ("DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9",
            "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11", "DICT_ARUCO_MIP_36h12",
            "DICT_ARUCO_ORIGINAL")] == [30, 35, 2320, 587, 250, 1024]  # fmt: skip
    with pytest.raises(ValueError, match="unknown ArUco dictionary 'DICT_9X9_50'"):
        marker.make_detector("DICT_9X9_50")


def _april_frames(n: int, marker_id: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Return n frames of a 36h11 tag sweeping 0.40 -> 0.62 m, and its centres (n, 3), camera."""
    tex, s = planar.marker_texture("DICT_APRILTAG_36h11", marker_id, 0.05)
    pts = np.column_stack([np.linspace(-0.06, 0.06, n), np.linspace(0.04, -0.03, n),
                           np.linspace(0.40, 0.62, n)])  # fmt: skip
    rng = np.random.default_rng(11)
    return [planar.draw(tex, s, R_MARKER, p, K, rng=rng) for p in pts], pts


@pytest.fixture(scope="module")
def april_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    frames, pts = _april_frames(12, 42)
    return planar.write_recording(tmp_path_factory.mktemp("april") / "a.mcap", frames, K), pts


def _run(
    tmp_path: Path, rec: Path, section: str, capsys: pytest.CaptureFixture[str]
) -> tuple[int, str]:
    """Run `reachcast hand-track` with `section` in hand_track; return (exit status, stderr)."""
    params = tmp_path / "params.yaml"
    params.write_text(f"roles: {{}}\nhand_track: {{workers: 1, {section}}}\n")
    capsys.readouterr()
    rc = main(["hand-track", str(rec), "-o", str(tmp_path / "h.parquet"), "--params", str(params)])
    return rc, capsys.readouterr().err


def test_hand_track_end_to_end_with_an_apriltag_36h11_marker(
    april_recording: tuple[Path, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, pts = april_recording
    rc, err = _run(tmp_path, rec, "dictionary: DICT_APRILTAG_36h11, marker_id: 42", capsys)
    assert rc == 0, err
    df = pl.read_parquet(tmp_path / "h.parquet")
    assert df.height == 12 and df["detected"].all() and df["marker_id"].unique().to_list() == [42]
    got = df.select("x", "y", "z").to_numpy()
    e = np.linalg.norm(got - planar.to_base(pts), axis=1) * 1000
    print(f"\nAprilTag 36h11 in base_link: median {np.median(e):.3f} mm, max {e.max():.3f} mm")
    assert e.max() < 2.0
    # the default dictionary does not read a 36h11 tag: rows, no detections
    rc, err = _run(tmp_path, rec, "marker_id: 42", capsys)
    assert rc == 0 and not pl.read_parquet(tmp_path / "h.parquet")["detected"].any()


@pytest.mark.parametrize(("section", "line"), [
    ("dictionary: DICT_APRILTAG_99h1",
     r"hand_track\.dictionary: must be one of DICT_4X4_50, .*, DICT_ARUCO_MIP_36h12; "
     r"got 'DICT_APRILTAG_99h1'"),
    ("dictionary: DICT_APRILTAG_16h5, marker_id: 30",
     r"hand_track\.marker_id: DICT_APRILTAG_16h5 has ids 0\.\.29, got 30"),
    ("marker_id: 50", r"hand_track\.marker_id: DICT_4X4_50 has ids 0\.\.49, got 50"),
])  # fmt: skip
def test_bad_dictionary_or_id_is_one_error_line(
    april_recording: tuple[Path, np.ndarray], tmp_path: Path, section: str, line: str,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    rc, err = _run(tmp_path, april_recording[0], section, capsys)
    assert rc == 1
    assert len(err.splitlines()) == 1 and re.fullmatch(rf"error: .*{line}\n", err), err
    assert not (tmp_path / "h.parquet").exists()


def _april_expected(txt: Path) -> list[np.ndarray]:
    num = re.compile(r"-?\d+(?:\.\d+)?")
    rows = [[float(x) for x in num.findall(ln)] for ln in txt.read_text().splitlines()]
    return [np.array(r[1:]).reshape(4, 2) for r in rows if len(r) == 9]


def test_real_apriltag_photos_edge_refined_corners_agree_with_the_apriltag_library() -> None:
    """OpenCV's 36h11 tags that the AprilTag library also reports: refined corners within 1 px.

    The AprilTag library puts pixel centres at +0.5 (its test files' corners sit 0.5 px right and
    below OpenCV's), so the expected corners are shifted by -0.5 px before comparing.
    """
    raw_all, ref_all = [], []
    for photo in sorted(APRIL.glob("*.jpg")):
        expected = _april_expected(photo.with_suffix(".txt"))
        gray = cv2.cvtColor(cv2.imread(str(photo)), cv2.COLOR_BGR2GRAY)
        corners, ids, _ = marker.make_detector("DICT_APRILTAG_36h11").detectMarkers(gray)
        assert ids is not None and set(ids.ravel().tolist()) == {0}
        centres = np.array([e.mean(axis=0) for e in expected])
        for c in corners:
            c = c.reshape(4, 2).astype(np.float64)
            j = int(np.argmin(np.linalg.norm(centres - c.mean(axis=0), axis=1)))
            if np.linalg.norm(centres[j] - c.mean(axis=0)) > 3.0:
                continue  # a tag the AprilTag library does not report
            gold = expected[j] - 0.5
            ref = marker.refine_by_edges(gray, c, half_bits=0.8 * 6 / 8)  # find_marker's, 6x6 bits
            for q, out in ((c, raw_all), (ref, ref_all)):
                out.extend(np.linalg.norm(q[:, None, :] - gold[None], axis=2).min(axis=1))
    raw, ref = np.array(raw_all), np.array(ref_all)
    print(f"\nAprilTag photos, {len(ref) // 4} tags: corner distance to the AprilTag library: "
          f"detector median {np.median(raw):.2f} px (p95 {np.percentile(raw, 95):.2f}), "
          f"edge-refined median {np.median(ref):.2f} px (p95 {np.percentile(ref, 95):.2f})")
    assert len(ref) >= 4 * 30
    assert np.median(ref) < 0.6 and np.median(ref) < np.median(raw)
    assert np.percentile(ref, 95) < 2.0
