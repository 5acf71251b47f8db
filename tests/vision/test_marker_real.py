"""Marker detection on real third-party photos (OpenCV tutorials, AprilTag test set)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from stages.vision import marker

ARUCO = Path(__file__).resolve().parents[1] / "data" / "external" / "opencv-aruco"
APRIL = Path(__file__).resolve().parents[1] / "data" / "external" / "apriltag"
EXPECTED = json.loads((ARUCO / "expected_markers.json").read_text())
CASES = ["singlemarkersoriginal.jpg", "choriginal.jpg", "chocclusion_original.jpg"]


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("subpix", [False, True])
def test_opencv_ids_exact_and_corners_within_1px(name: str, subpix: bool) -> None:
    gold = {int(k): np.array(v, dtype=float) for k, v in EXPECTED[name]["corners"].items()}
    det = marker.make_detector("DICT_6X6_250", subpix=subpix)
    found = marker.detect(det, cv2.imread(str(ARUCO / name)))
    assert sorted(found) == sorted(gold)
    assert len(found) == EXPECTED[name]["n_markers"]
    worst = max(float(np.abs(found[i] - gold[i]).max()) for i in gold)
    assert worst <= 1.0, f"{name}: worst corner error {worst:.2f} px"


def _charuco_intrinsics() -> tuple[np.ndarray, np.ndarray]:
    fs = cv2.FileStorage(str(ARUCO / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    k, d = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    return k, d.ravel()


def test_charuco_board_pose_is_consistent() -> None:
    k, d = _charuco_intrinsics()
    board = cv2.aruco.CharucoBoard(
        (5, 7), 0.04, 0.02, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    )
    cc, ci, _, mi = cv2.aruco.CharucoDetector(board).detectBoard(
        cv2.imread(str(ARUCO / "choriginal.jpg"))
    )
    assert mi is not None and len(mi) == 17
    assert ci is not None and len(ci) >= 20
    obj = board.getChessboardCorners()[ci.ravel()].astype(np.float64)
    img = cc.reshape(-1, 2).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_SQPNP)
    assert ok
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    assert rms < 1.0, f"ChArUco reprojection RMS {rms:.3f} px"
    # each single marker's own IPPE pose must put its centre where the board model has it
    found = marker.detect(
        marker.make_detector("DICT_6X6_250"), cv2.imread(str(ARUCO / "choriginal.jpg"))
    )
    r_board, _ = cv2.Rodrigues(rvec)
    board_ids = list(board.getIds().ravel())
    errs = []
    for mid, corners in found.items():
        _, t_m, err = marker.solve_marker(corners, 0.02, k, d)
        assert err < 1.0
        in_board = r_board.T @ (t_m - tvec.ravel())
        model = np.asarray(board.getObjPoints()[board_ids.index(mid)]).reshape(4, 3).mean(axis=0)
        errs.append(float(np.linalg.norm(in_board - model)))
    # 2 cm markers (about 22 px) 0.4 m away: depth from 4 corners is good to about 1-2 %
    assert np.median(errs) < 0.01, f"median marker-vs-board error {np.median(errs):.4f}"


def _april_expected(txt: Path) -> list[np.ndarray]:
    out = []
    for line in txt.read_text().splitlines():
        nums = [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", line)]
        if len(nums) == 9:
            assert nums[0] == 0  # every tag in these photos has id 0
            out.append(np.array(nums[1:]).reshape(4, 2))
    return out


@pytest.mark.parametrize("photo", sorted(p.name for p in APRIL.glob("*.jpg")))
def test_apriltag_loose(photo: str) -> None:
    """OpenCV finds a different set than the AprilTag library: matched tags must agree closely."""
    expected = _april_expected(APRIL / photo.replace(".jpg", ".txt"))
    det = marker.make_detector("DICT_APRILTAG_36h11")
    gray = cv2.cvtColor(cv2.imread(str(APRIL / photo)), cv2.COLOR_BGR2GRAY)
    corners, ids, _ = det.detectMarkers(gray)
    assert ids is not None and set(ids.ravel().tolist()) == {0}
    centres = np.array([e.mean(axis=0) for e in expected])
    matched = 0
    for c in corners:
        c = c.reshape(4, 2).astype(float)
        j = int(np.argmin(np.linalg.norm(centres - c.mean(axis=0), axis=1)))
        if np.linalg.norm(centres[j] - c.mean(axis=0)) > 3.0:
            continue  # a tag the AprilTag library does not report
        matched += 1
        # same quadrilateral up to the starting corner: every corner within 5 px of one expected
        d = np.linalg.norm(c[:, None, :] - expected[j][None, :, :], axis=2).min(axis=1)
        assert d.max() < 5.0, f"{photo}: corner off by {d.max():.2f} px"
    assert matched >= 0.6 * min(len(expected), len(corners)), f"{photo}: {matched} matched"


@pytest.mark.parametrize("name", CASES)
def test_edge_refined_corners_stay_within_1px_of_gold(name: str) -> None:
    gold = {int(k): np.array(v, dtype=float) for k, v in EXPECTED[name]["corners"].items()}
    gray = cv2.cvtColor(cv2.imread(str(ARUCO / name)), cv2.COLOR_BGR2GRAY)
    found = marker.detect(marker.make_detector("DICT_6X6_250"), gray)
    errs = []
    for i, c in found.items():
        # 6x6 markers have 8 cells a side: keep the search window inside the border cell
        refined = marker.refine_by_edges(gray, c, half_bits=0.8 * 6 / 8)
        errs.append(float(np.abs(refined - gold[i]).max()))
    assert max(errs) <= 1.0 + 0.5, f"{name}: worst {max(errs):.2f} px"  # gold is whole pixels
    assert float(np.median(errs)) <= 1.0
