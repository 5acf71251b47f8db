"""Grid and ChArUco boards on the glove: params, geometry checks, detection and planar PnP.

Board frame (OpenCV's since 4.7): origin at the board's top-left outer corner as printed,
x along the rows to the right, y down the columns, z into the board; metres. A grid board has
squares_x by squares_y markers at a pitch of square_length_m; a ChArUco board has squares_x by
squares_y chessboard squares with a marker in each white one. The reported point is the
board's centre unless `point_m` names another point in the board frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stages.core.errors import ParamsError
from stages.core.params import at_least, choice, param, positive
from stages.vision import lens, marker


@dataclass(frozen=True)
class BoardParams:
    """params.yaml `hand_track.board`: the board printed on the glove (absent: one marker)."""

    squares_x: int = at_least(1)  # grid: markers per row; charuco: squares per row
    squares_y: int = at_least(1)  # grid: markers per column; charuco: squares per column
    square_length_m: float = positive()  # grid: marker pitch; charuco: chessboard square side
    marker_length_m: float = positive()  # side of each marker's black square, metres
    type: str = choice("grid", "charuco")
    first_id: int = at_least(0, default=0)  # the board's markers are first_id, first_id + 1, ...
    ids: tuple[int, ...] | None = param(None, ge=0)  # explicit marker ids (overrides first_id)
    point_m: tuple[float, float, float] | None = param(None, ge=-1, le=1, length=3)  # None: centre


def n_markers(b: Mapping[str, Any]) -> int:
    """Return how many markers the board holds."""
    n = b["squares_x"] * b["squares_y"]
    return n if b["type"] == "grid" else n // 2


def marker_ids(b: Mapping[str, Any]) -> list[int]:
    """Return the board's marker ids in board order."""
    if b.get("ids") is not None:
        return [int(i) for i in b["ids"]]
    return list(range(b["first_id"], b["first_id"] + n_markers(b)))


def check(b: Mapping[str, Any], dictionary: str, where: str = "hand_track.board") -> None:
    """Raise ParamsError naming the key when the board cannot be printed with `dictionary`."""
    if b["marker_length_m"] >= b["square_length_m"]:
        raise ParamsError(f"{where}.marker_length_m: must be < square_length_m "
                          f"({b['square_length_m']}), got {b['marker_length_m']}")  # fmt: skip
    if b["type"] == "charuco" and min(b["squares_x"], b["squares_y"]) < 2:
        raise ParamsError(f"{where}.squares_x, squares_y: a ChArUco board needs >= 2 of each, "
                          f"got {b['squares_x']} x {b['squares_y']}")  # fmt: skip
    ids, n = marker_ids(b), n_markers(b)
    key = "ids" if b.get("ids") is not None else "first_id"
    if len(ids) != n:
        raise ParamsError(f"{where}.ids: the board holds {n} markers, got {len(ids)} ids")
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ParamsError(f"{where}.ids: ids overlap (repeated: {', '.join(map(str, dup))})")
    size = marker.dictionary_size(dictionary)
    if max(ids) >= size:
        raise ParamsError(f"{where}.{key}: {dictionary} has ids 0..{size - 1}; the board "
                          f"needs up to {max(ids)}")  # fmt: skip


def check_target(
    dictionary: str, marker_id: int, b: Mapping[str, Any] | None, where: str = "hand_track"
) -> None:
    """Raise ParamsError naming the key when the marker id or the board does not fit."""
    if b is not None:
        check(b, dictionary, f"{where}.board")
        return
    size = marker.dictionary_size(dictionary)
    if marker_id >= size:
        raise ParamsError(f"{where}.marker_id: {dictionary} has ids 0..{size - 1}, "
                          f"got {marker_id}")  # fmt: skip


def make_board(b: Mapping[str, Any], dictionary: str) -> cv2.aruco.Board:
    """Return the cv2.aruco GridBoard or CharucoBoard the params describe."""
    d = cv2.aruco.getPredefinedDictionary(marker.dictionary_id(dictionary))
    ids = np.array(marker_ids(b), dtype=np.int32)
    size = (int(b["squares_x"]), int(b["squares_y"]))
    sq, ml = float(b["square_length_m"]), float(b["marker_length_m"])
    if b["type"] == "grid":
        return cv2.aruco.GridBoard(size, ml, sq - ml, d, ids)
    return cv2.aruco.CharucoBoard(size, sq, ml, d, ids)


def centre(b: Mapping[str, Any]) -> np.ndarray:
    """Return the board's centre (3,) in the board frame, metres."""
    sq, ml = float(b["square_length_m"]), float(b["marker_length_m"])
    gap = sq - ml if b["type"] == "grid" else 0.0  # a grid ends with a marker, not a gap
    return np.array([(b["squares_x"] * sq - gap) / 2, (b["squares_y"] * sq - gap) / 2, 0.0])


@dataclass(frozen=True)
class BoardFinder:
    """A board and the detectors that find it (built once per worker)."""

    board: cv2.aruco.Board
    kind: str  # grid | charuco
    aruco: cv2.aruco.ArucoDetector
    charuco: cv2.aruco.CharucoDetector | None
    point: np.ndarray  # (3,) reported point, board frame, metres
    cells: int  # marker side in cells (bits + border), for the edge refinement window
    square_over_marker: float = 1.0  # square_length_m / marker_length_m (ChArUco saddle window)


def make_finder(b: Mapping[str, Any], dictionary: str) -> BoardFinder:
    """Return a BoardFinder for board params `b` (BoardParams as a dict) in `dictionary`."""
    board = make_board(b, dictionary)
    point = centre(b) if b.get("point_m") is None else np.asarray(b["point_m"], dtype=np.float64)
    det = marker.make_detector(dictionary)
    charuco = (
        cv2.aruco.CharucoDetector(board) if isinstance(board, cv2.aruco.CharucoBoard) else None
    )
    cells = det.getDictionary().markerSize + 2
    ratio = float(b["square_length_m"]) / float(b["marker_length_m"])
    return BoardFinder(board, b["type"], det, charuco, point, cells, ratio)


def _marker_points(
    f: BoardFinder, found: dict[int, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Return (object (N, 3), image (N, 2), ids) for the board's markers among `found`."""
    ids = [int(i) for i in np.asarray(f.board.getIds()).ravel()]
    obj = f.board.getObjPoints()
    seen = sorted(i for i in found if i in ids)
    if not seen:
        return np.zeros((0, 3)), np.zeros((0, 2)), []
    o = np.concatenate([np.asarray(obj[ids.index(i)], np.float64).reshape(4, 3) for i in seen])
    return o, np.concatenate([found[i] for i in seen]), seen


def _spread(obj: np.ndarray) -> bool:
    """Return whether planar points span two dimensions (PnP needs non-collinear points)."""
    if len(obj) < 4:
        return False
    s = np.linalg.svd(obj[:, :2] - obj[:, :2].mean(axis=0), compute_uv=False)
    return bool(s[1] > 1e-3 * max(s[0], 1e-12))


def solve_board(
    obj: np.ndarray, img_px: np.ndarray, k: np.ndarray, dist: lens.Distortion | None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Return (rvec, tvec of the board origin, RMS reprojection px) from planar IPPE + LM."""
    obj = np.ascontiguousarray(obj, dtype=np.float64).reshape(-1, 1, 3)
    pts = np.asarray(img_px, dtype=np.float64).reshape(-1, 1, 2)
    img, d = lens.for_pnp(pts, k, dist)
    img = np.ascontiguousarray(img, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return np.full(3, np.nan), np.full(3, np.nan), float("nan")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    err = float(np.sqrt(np.mean(np.sum((proj - img).reshape(-1, 2) ** 2, axis=1))))
    return rvec.ravel(), tvec.ravel(), err


def _detect(
    f: BoardFinder, gray: np.ndarray, edge_refine: bool
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Return (object (N, 3), image (N, 2) px, marker ids seen) of the board in `gray`."""
    if f.charuco is not None:
        cc, ci, mc, mi = f.charuco.detectBoard(gray)
        if mi is None or len(mi) == 0:
            return np.zeros((0, 3)), np.zeros((0, 2)), []
        found = {int(i): np.asarray(c, dtype=np.float64).reshape(4, 2)
                 for c, i in zip(mc, mi.ravel(), strict=True)}  # fmt: skip
        if edge_refine:
            found = _refined(f, gray, found)
        obj, img, seen = _marker_points(f, found)
        if ci is not None and len(ci):  # chessboard saddles: unbiased under blur
            if edge_refine:
                cc = _resaddle(f, gray, cc, mc)
            o, i = f.board.matchImagePoints(cc, ci)  # type: ignore[call-overload]
            obj = np.concatenate([np.asarray(o, dtype=np.float64).reshape(-1, 3), obj])
            img = np.concatenate([np.asarray(i, dtype=np.float64).reshape(-1, 2), img])
        return obj, img, seen
    found = marker.detect(f.aruco, gray)
    return _marker_points(f, _refined(f, gray, found) if edge_refine else found)


def _resaddle(
    f: BoardFinder, gray: np.ndarray, saddles: np.ndarray, marker_corners: Any
) -> np.ndarray:
    """Return the saddles re-fitted by cornerSubPix in a window of a tenth of a square.

    CharucoDetector's own window can reach the neighbouring squares' far edges on a small,
    defocused board (0.9 px errors at 20 px squares); a tenth of a square (2 px or more) keeps
    to the saddle: on rendered 4x4 boards the worst saddle error drops from 0.92 to 0.24 px.
    """
    quads = np.asarray(marker_corners, dtype=np.float64).reshape(-1, 4, 2)
    side = float(np.linalg.norm(quads - np.roll(quads, 1, axis=1), axis=2).mean())
    sq = side * f.square_over_marker
    w = int(np.clip(round(0.1 * sq), 2, 8))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    pts = np.ascontiguousarray(saddles, dtype=np.float32).reshape(-1, 1, 2)
    return cv2.cornerSubPix(gray, pts, (w, w), (-1, -1), crit)


def _refined(
    f: BoardFinder, gray: np.ndarray, found: dict[int, np.ndarray]
) -> dict[int, np.ndarray]:
    """Return the markers' corners re-fitted from their edges (window within one cell)."""
    half = 0.8 * 6 / f.cells
    return {i: marker.refine_by_edges(gray, c, half_bits=half) for i, c in found.items()}


def find_board(
    f: BoardFinder,
    image: np.ndarray,
    k: np.ndarray,
    dist: lens.Distortion | None = None,
    *,
    edge_refine: bool = True,
    near: np.ndarray | None = None,
) -> marker.MarkerPose | None:
    """Return the board's pose in `image` (tvec: the reported point), or None when it is not seen.

    marker_id is the lowest board id seen; corners are the image points used (N, 2) px.
    `near`: the previous frame's points; the window around them is searched first.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    obj, img = np.zeros((0, 3)), np.zeros((0, 2))
    seen: list[int] = []
    if near is not None and len(near):
        x0, y0, x1, y1 = marker.search_box(np.asarray(near, dtype=np.float64), gray.shape)
        if x1 - x0 >= 16 and y1 - y0 >= 16:
            obj, img, seen = _detect(f, np.ascontiguousarray(gray[y0:y1, x0:x1]), edge_refine)
            img = img + np.array([x0, y0], dtype=np.float64)
    if not _spread(obj):
        obj, img, seen = _detect(f, gray, edge_refine)
    if not _spread(obj):
        return None
    rvec, tvec, err = solve_board(obj, img, k, dist)
    if not np.all(np.isfinite(tvec)):
        return None
    r, _ = cv2.Rodrigues(rvec)
    point = r @ f.point + tvec
    return marker.MarkerPose(min(seen), img, rvec, point, err)
