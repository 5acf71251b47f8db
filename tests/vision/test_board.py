"""Grid and ChArUco boards: known poses, occlusion, the point, accuracy, params, real photos."""

from __future__ import annotations

import json
import re
from dataclasses import asdict, replace
from pathlib import Path

import cv2
import numpy as np
import planar
import polars as pl
import pytest

from stages.cli import main
from stages.core import geometry
from stages.core.errors import ParamsError
from stages.core.params import from_dict, load_section
from stages.io.roles import Roles
from stages.pipeline.hand_track import HandTrackParams, hand_track
from stages.sim import render
from stages.vision import board, marker

K = render.camera_matrix(hfov_deg=render.HAND_HFOV_DEG)
ARUCO = Path(__file__).resolve().parents[1] / "data" / "external" / "opencv-aruco"
GRID = board.BoardParams(2, 2, 0.036, 0.03, type="grid")  # 2 x 2 markers of 30 mm: 66 mm
CHARUCO = board.BoardParams(4, 4, 0.02, 0.015, type="charuco")  # 8 markers, 9 saddles: 80 mm
BOARDS = {"grid": GRID, "charuco": CHARUCO}
POSES = [  # board frame: z into the board, so the print faces the camera when z points away
    (geometry.rz(20.0) @ geometry.rx(15.0), np.array([0.03, -0.02, 0.40])),
    (geometry.rz(-140.0) @ geometry.ry(30.0), np.array([-0.10, 0.05, 0.50])),
    (geometry.rz(75.0) @ geometry.rx(-25.0) @ geometry.ry(-20.0), np.array([0.08, 0.07, 0.35])),
]


def _texture(b: board.BoardParams) -> tuple[np.ndarray, np.ndarray]:
    c = board.centre(asdict(b))
    return planar.board_texture(board.make_board(asdict(b), "DICT_4X4_50"), (2 * c[0], 2 * c[1]))


def _rot_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0))))


def _render(b: board.BoardParams, r: np.ndarray, centre_cam: np.ndarray, seed: int,
            **kw: object) -> np.ndarray:  # fmt: skip
    """Render board `b` with its centre at `centre_cam` (camera frame, metres)."""
    t = centre_cam - r @ board.centre(asdict(b))
    rng = np.random.default_rng(seed)
    return planar.draw(*_texture(b), r, t, K, rng=rng, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("pose", range(len(POSES)))
@pytest.mark.parametrize("kind", list(BOARDS))
def test_board_recovered_at_known_poses(kind: str, pose: int) -> None:
    b = BOARDS[kind]
    r, c = POSES[pose]
    f = board.make_finder(asdict(b), "DICT_4X4_50")
    m = board.find_board(f, _render(b, r, c, seed=pose), K)
    assert m is not None and m.marker_id in board.marker_ids(asdict(b))
    err, rot = np.linalg.norm(m.tvec - c) * 1000, _rot_deg(cv2.Rodrigues(m.rvec)[0], r)
    print(f"\n{kind} pose {pose}: centre {err:.3f} mm, rotation {rot:.3f} deg, "
          f"{len(m.corners)} points")
    # grid: every marker's corners; charuco: the saddles and marker corners found (a 15 mm marker
    # 0.5 m away at 30 deg, 11 px, can be missed, and the saddles next to it with it)
    assert len(m.corners) == 16 if kind == "grid" else len(m.corners) >= 24
    assert err < 0.5 and rot < 0.3 and m.reproj_err_px < 0.3


def _plane_quad(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def test_partial_occlusion_board_still_found_single_marker_lost() -> None:
    r, c = POSES[0]
    # grid: the top-left marker under a fold of the glove (board frame, metres)
    img = _render(GRID, r, c, seed=4, hide=[_plane_quad(-0.005, -0.005, 0.033, 0.033)])
    m = board.find_board(board.make_finder(asdict(GRID), "DICT_4X4_50"), img, K)
    assert m is not None and m.marker_id == 1 and len(m.corners) == 12  # 3 of 4 markers
    e_grid = np.linalg.norm(m.tvec - c) * 1000
    # charuco: the left half hidden (4 of 8 markers, 3 of 9 saddles left)
    img = _render(CHARUCO, r, c, seed=5, hide=[_plane_quad(-0.01, -0.01, 0.041, 0.09)])
    m = board.find_board(board.make_finder(asdict(CHARUCO), "DICT_4X4_50"), img, K)
    assert m is not None and 0 < len(m.corners) < 9 + 8 * 4
    e_ch = np.linalg.norm(m.tvec - c) * 1000
    print(f"\noccluded: grid (1 of 4 markers hidden) {e_grid:.3f} mm, "
          f"charuco (left half hidden) {e_ch:.3f} mm")
    assert e_grid < 1.0 and e_ch < 2.0
    # one marker with one corner hidden is not found at all
    tex, s = planar.marker_texture("DICT_4X4_50", 7, 0.066)
    rm = r @ geometry.rx(180.0)
    img = planar.draw(tex, s, rm, c, K, rng=np.random.default_rng(6),
                      hide=[_plane_quad(-0.045, 0.012, -0.012, 0.045)])  # fmt: skip
    assert marker.find_marker(marker.make_detector(), img, 7, 0.066, K) is None


def test_point_m_is_the_reported_point() -> None:
    r, c = POSES[1]
    img = _render(GRID, r, c, seed=7)
    origin = c - r @ board.centre(asdict(GRID))  # the board's top-left outer corner
    off = (0.01, 0.02, -0.005)
    for point, want in (((0.0, 0.0, 0.0), origin), (off, origin + r @ np.array(off))):
        f = board.make_finder(asdict(replace(GRID, point_m=point)), "DICT_4X4_50")
        m = board.find_board(f, img, K)
        assert m is not None and np.linalg.norm(m.tvec - want) < 5e-4


N = 30


@pytest.fixture(scope="module")
def accuracy() -> dict[str, dict[str, np.ndarray]]:
    """Board vs one marker over N noisy renders: 0.3-0.5 m, tilt to 35 deg, noise 3, defocus 0.8."""
    det = marker.make_detector()
    out: dict[str, dict[str, np.ndarray]] = {}
    for kind, b in BOARDS.items():
        f = board.make_finder(asdict(b), "DICT_4X4_50")
        tex = _texture(b)
        sides = {"board": 0.0, "marker of the board's marker size": b.marker_length_m,
                 "marker of the board's footprint": 2 * board.centre(asdict(b))[0]}  # fmt: skip
        singles = {n: planar.marker_texture("DICT_4X4_50", 7, s) for n, s in sides.items() if s}
        rng = np.random.default_rng(5)
        pos: dict[str, list[float]] = {n: [] for n in sides}
        rot: dict[str, list[float]] = {n: [] for n in sides}
        for _ in range(N):
            z = rng.uniform(0.3, 0.5)
            c = np.array([rng.uniform(-0.2, 0.2) * z, rng.uniform(-0.15, 0.15) * z, z])
            r = (geometry.rz(rng.uniform(-180, 180)) @ geometry.rx(rng.uniform(-35, 35))
                 @ geometry.ry(rng.uniform(-35, 35)))  # fmt: skip
            for name, (mt, ms) in singles.items():
                rm = r @ geometry.rx(180.0)  # the marker frame's z comes out of the print
                img = planar.draw(mt, ms, rm, c, K, rng=rng, noise_sigma=3.0, defocus_sigma=0.8)
                m = marker.find_marker(det, img, 7, sides[name], K)
                pos[name].append(np.linalg.norm(m.tvec - c) * 1000 if m else np.nan)
                rot[name].append(_rot_deg(cv2.Rodrigues(m.rvec)[0], rm) if m else np.nan)
            img = planar.draw(*tex, r, c - r @ board.centre(asdict(b)), K, rng=rng,
                              noise_sigma=3.0, defocus_sigma=0.8)  # fmt: skip
            m = board.find_board(f, img, K)
            pos["board"].append(np.linalg.norm(m.tvec - c) * 1000 if m else np.nan)
            rot["board"].append(_rot_deg(cv2.Rodrigues(m.rvec)[0], r) if m else np.nan)
        for name in sides:
            out[f"{kind}: {name}"] = {"pos": np.array(pos[name]), "rot": np.array(rot[name])}
    return out


def test_board_is_more_accurate_than_one_of_its_markers(
    accuracy: dict[str, dict[str, np.ndarray]],
) -> None:
    print(f"\ncentre position / rotation error over {N} noisy renders (0.3-0.5 m):")
    for name, e in accuracy.items():
        print(f"  {name}: found {np.isfinite(e['pos']).sum()}/{N}, median "
              f"{np.nanmedian(e['pos']):.3f} mm (p90 {np.nanpercentile(e['pos'], 90):.3f}), "
              f"rotation median {np.nanmedian(e['rot']):.3f} deg")  # fmt: skip
    for kind in BOARDS:
        bd, one = accuracy[f"{kind}: board"], accuracy[f"{kind}: marker of the board's marker size"]
        assert np.isfinite(bd["pos"]).all()  # every render found
        assert np.nanmedian(bd["pos"]) < 0.5 * np.nanmedian(one["pos"])
        assert np.nanmedian(bd["rot"]) < 0.5 * np.nanmedian(one["rot"])
    # 4 markers of 30 mm beat one 66 mm marker; the ChArUco board's 15 mm markers do not
    grid, big = accuracy["grid: board"], accuracy["grid: marker of the board's footprint"]
    assert np.nanmedian(grid["pos"]) < np.nanmedian(big["pos"])


def _yaml(tmp_path: Path, board_yaml: str, extra: str = "") -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(f"roles: {{}}\nhand_track: {{workers: 1, {extra}board: {board_yaml}}}\n")
    return p


@pytest.mark.parametrize(("board_yaml", "extra", "line"), [
    ("{type: grid, squares_x: 2, squares_y: 2, square_length_m: 0.03, marker_length_m: 0.03}", "",
     r"hand_track\.board\.marker_length_m: must be < square_length_m \(0\.03\), got 0\.03"),
    ("{type: charuco, squares_x: 3, squares_y: 3, square_length_m: 0.02, marker_length_m: 0.025}",
     "",
     r"hand_track\.board\.marker_length_m: must be < square_length_m \(0\.02\), got 0\.025"),
    ("{type: grid, squares_x: 2, squares_y: 2, square_length_m: 0.04, marker_length_m: 0.03, "
     "ids: [3, 4, 3, 5]}", "", r"hand_track\.board\.ids: ids overlap \(repeated: 3\)"),
    ("{type: grid, squares_x: 2, squares_y: 2, square_length_m: 0.04, marker_length_m: 0.03, "
     "ids: [3, 4]}", "", r"hand_track\.board\.ids: the board holds 4 markers, got 2 ids"),
    ("{type: grid, squares_x: 3, squares_y: 3, square_length_m: 0.04, marker_length_m: 0.03, "
     "first_id: 45}", "", r"hand_track\.board\.first_id: DICT_4X4_50 has ids 0\.\.49; the board "
     r"needs up to 53"),
    ("{type: charuco, squares_x: 8, squares_y: 9, square_length_m: 0.02, marker_length_m: 0.015}",
     "dictionary: DICT_APRILTAG_25h9, ", r"hand_track\.board\.first_id: DICT_APRILTAG_25h9 has "
     r"ids 0\.\.34; the board needs up to 35"),
    ("{type: hex, squares_x: 2, squares_y: 2, square_length_m: 0.04, marker_length_m: 0.03}", "",
     r"hand_track\.board\.type: must be one of grid, charuco; got 'hex'"),
    ("{type: grid, squares_x: 2, square_length_m: 0.04, marker_length_m: 0.03}", "",
     r"hand_track\.board: missing key\(s\) squares_y"),
    ("{type: charuco, squares_x: 1, squares_y: 4, square_length_m: 0.04, marker_length_m: 0.03}",
     "", r"hand_track\.board\.squares_x, squares_y: a ChArUco board needs >= 2 of each, got 1 x 4"),
])  # fmt: skip
def test_impossible_board_is_one_error_line(
    tmp_path: Path, board_yaml: str, extra: str, line: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = planar.write_recording(tmp_path / "r.mcap", [_render(GRID, *POSES[0], seed=0)], K)
    capsys.readouterr()
    params = _yaml(tmp_path, board_yaml, extra)
    rc = main(["hand-track", str(rec), "-o", str(tmp_path / "h.parquet"), "--params", str(params)])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.splitlines()) == 1 and re.fullmatch(rf"error: .*{line}\n", err), err
    assert not (tmp_path / "h.parquet").exists()


def test_board_params_from_a_mapping() -> None:
    got = from_dict(HandTrackParams, {"board": {"type": "charuco", "squares_x": 4, "squares_y": 4,
                    "square_length_m": 0.02, "marker_length_m": 0.015}}, "hand_track")  # fmt: skip
    assert got.board == CHARUCO and board.marker_ids(asdict(CHARUCO)) == list(range(8))
    with pytest.raises(ParamsError, match=r"hand_track\.board\.square_length_m: must be > 0"):
        from_dict(HandTrackParams, {"board": {"squares_x": 2, "squares_y": 2,
                  "square_length_m": 0, "marker_length_m": 0.01}}, "hand_track")  # fmt: skip


def test_hand_track_end_to_end_with_a_charuco_board(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pts = np.column_stack([np.linspace(-0.05, 0.05, 8), np.linspace(0.03, -0.02, 8),
                           np.linspace(0.32, 0.45, 8)])  # fmt: skip
    r = POSES[0][0]
    rec = planar.write_recording(
        tmp_path / "c.mcap", [_render(CHARUCO, r, p, seed=i) for i, p in enumerate(pts)], K)
    board_yaml = ("{type: charuco, squares_x: 4, squares_y: 4, square_length_m: 0.02, "
                  "marker_length_m: 0.015}")  # fmt: skip
    params = _yaml(tmp_path, board_yaml)
    out = tmp_path / "c.parquet"
    assert main(["hand-track", str(rec), "-o", str(out), "--params", str(params)]) == 0
    df = pl.read_parquet(out)
    assert df.height == 8 and df["detected"].all() and df["marker_id"].unique().to_list() == [0]
    e = np.linalg.norm(df.select("x", "y", "z").to_numpy() - planar.to_base(pts), axis=1) * 1000
    print(f"\nChArUco board through hand-track, base_link: median {np.median(e):.3f} mm, "
          f"max {e.max():.3f} mm")  # fmt: skip
    assert e.max() < 1.5
    m = json.loads((tmp_path / "c.metrics.json").read_text())
    assert m["median_reproj_err_px"] < 0.3
    # chunks of 3 frames (the search near the previous points restarts per chunk): one worker or
    # two, the same table
    p = replace(load_section(HandTrackParams, "hand_track", params), chunk_frames=3)
    one, _ = hand_track(rec, p, Roles())
    two, _ = hand_track(rec, replace(p, workers=2), Roles())
    assert one.equals(two) and one["detected"].all()


def _camera(name: str) -> tuple[np.ndarray, np.ndarray]:
    fs = cv2.FileStorage(str(ARUCO / name), cv2.FILE_STORAGE_READ)
    k, d = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    return k, d.ravel()


@pytest.mark.parametrize("photo", ["choriginal.jpg", "chocclusion_original.jpg"])
def test_real_charuco_photos(photo: str) -> None:
    """OpenCV's 5x7 ChArUco photos: its expected markers, and one consistent board pose."""
    expected = json.loads((ARUCO / "expected_markers.json").read_text())[photo]
    gold = {int(i): np.array(c, dtype=np.float64) for i, c in expected["corners"].items()}
    k, d = _camera("tutorial_camera_charuco.yml")
    b = board.BoardParams(5, 7, 0.04, 0.02, type="charuco")
    f = board.make_finder(asdict(b), "DICT_6X6_250")
    img = cv2.imread(str(ARUCO / photo))
    cc, ci, mc, mi = f.charuco.detectBoard(img)  # type: ignore[union-attr]
    found = {int(i): c.reshape(4, 2) for c, i in zip(mc, mi.ravel(), strict=True)}
    assert sorted(found) == sorted(gold)  # 17 markers; occluded: 13 (11, 13, 14, 16 hidden)
    worst = max(float(np.abs(found[i] - gold[i]).max()) for i in gold)
    assert worst <= 1.0
    poses = {er: board.find_board(f, img, k, d, edge_refine=er) for er in (False, True)}
    assert all(m is not None for m in poses.values())
    raw, ref = poses[False], poses[True]
    assert raw is not None and ref is not None
    assert len(ref.corners) == len(ci) + 4 * len(gold)  # saddles + marker corners
    # the board's 24 (occluded: 16) saddles alone give nearly the same centre
    o, i = f.board.matchImagePoints(cc, ci)
    rv, tv, rms = board.solve_board(np.reshape(o, (-1, 3)), np.reshape(i, (-1, 2)), k, d)
    saddles = cv2.Rodrigues(rv)[0] @ f.point + tv
    gap = np.linalg.norm(ref.tvec - saddles) * 1000
    print(f"\n{photo}: {len(gold)} markers (corners within {worst:.1f} px of OpenCV's), "
          f"{len(ci)} saddles; reprojection RMS {raw.reproj_err_px:.3f} px as detected, "
          f"{ref.reproj_err_px:.3f} px edge-refined, {rms:.3f} px saddles only; centre "
          f"{ref.tvec.round(4).tolist()} m, {gap:.2f} mm from the saddles-only centre")
    assert ref.reproj_err_px < 0.5 < raw.reproj_err_px  # the edge fit helps on real photos too
    assert rms < 0.3 and gap < 1.0


def test_real_grid_board_photo_with_a_custom_dictionary() -> None:
    """OpenCV's gboriginal.png: 5x7 GridBoard of 35 markers (tutorial_dict.yml), every one used."""
    fs = cv2.FileStorage(str(ARUCO / "tutorial_dict.yml"), cv2.FILE_STORAGE_READ)
    dic = cv2.aruco.Dictionary()
    assert dic.readDictionary(fs.root())
    fs.release()
    gb = cv2.aruco.GridBoard((5, 7), 0.04, 0.01, dic)
    det = cv2.aruco.ArucoDetector(dic, cv2.aruco.DetectorParameters())
    f = board.BoardFinder(gb, "grid", det, None, np.zeros(3), dic.markerSize + 2)
    img = cv2.imread(str(ARUCO / "gboriginal.png"))
    expected = json.loads((ARUCO / "expected_markers.json").read_text())["gboriginal.png"]
    gold = {int(i): np.array(c, dtype=np.float64) for i, c in expected["corners"].items()}
    found = marker.detect(det, img)
    assert sorted(found) == sorted(gold) == list(range(35))
    assert max(float(np.abs(found[i] - gold[i]).max()) for i in gold) <= 1.0
    k, d = _camera("tutorial_camera_params.yml")  # the tutorials' generic intrinsics
    m = board.find_board(f, img, k, d)
    assert m is not None and len(m.corners) == 140 and m.marker_id == 0
    print(f"\ngboriginal.png: 35 markers, board origin {m.tvec.round(4).tolist()} m, "
          f"reprojection RMS {m.reproj_err_px:.2f} px (intrinsics not of this camera)")
    assert m.reproj_err_px < 3.0 and 0.3 < m.tvec[2] < 1.0
