"""Camera layers of `reachcast annotate`: stage table, per-frame detections, image overlays.

The stage functions give the tables; the corners and landmarks they do not keep are found again
here from the same frames, chunked as the stage chunks them (tracking restarts per chunk), so
the overlays show exactly the detections the tables count. Pixels are image px.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import polars as pl

from stages.camera import frames, stream
from stages.core import tf
from stages.core.errors import MissingRoleError, RecordingError
from stages.core.parallel import chunked
from stages.io import foxglove as fx
from stages.io.reader import open_recording
from stages.io.records import CompressedImage, Image
from stages.io.roles import Roles, message_time
from stages.pipeline import hand_track, head_pose
from stages.vision import board, face, lens, marker

# MediaPipe FaceMesh's face oval, in order around the face
FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400,
             377, 152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67,
             109)  # fmt: skip
AXIS_CM = 8.0  # head axes drawn this long, centimetres (the face model's unit)
GREEN, ORANGE, WHITE = fx.colour(0.1, 0.9, 0.2), fx.colour(1.0, 0.6, 0.0), fx.colour(1, 1, 1)
AXIS_COLOURS = (fx.colour(1, 0, 0), fx.colour(0, 0.8, 0), fx.colour(0.2, 0.4, 1))


class Msg(NamedTuple):
    """One output message: log time ns, rank (tie-break between channels), topic, message."""

    time_ns: int
    rank: int
    topic: str
    msg: Any  # a foxglove protobuf message, or a dict for a JSON channel


class CameraLayer(NamedTuple):
    """One camera's table, metrics, detections by frame time, drops, overlays and pose."""

    stage: str  # head_pose | hand_track
    table: pl.DataFrame
    metrics: dict[str, Any]
    overlay: dict[int, dict[str, Any]]  # frame ns -> what was found (corners, landmarks, ...)
    drops: list[tuple[int, str]]  # (log time ns, reason) of each frame dropped
    annotations: list[Msg]
    pose: tf.CameraPose | None  # T_base_camera; None without extrinsics
    frame: str  # the camera's optical frame
    source_topic: str
    image_topic: str
    time_source: str


def _frames(rec: Any, topic: str, time_source: str, max_pixels: int,
            drops: list[tuple[int, str]]) -> Iterator[stream.Frame]:  # fmt: skip
    """Yield the frames the stage sees; append (log time, reason) of each header-level drop."""
    counts: Counter[str] = Counter()

    def source() -> Iterator[Any]:
        for item in rec.decoded([topic]):
            snap = counts.copy()
            yield item
            for k in counts - snap:  # the consumer came back: that item is settled
                if k.startswith("dropped:"):
                    drops.append((int(item[0].log_time), k.split(":", 1)[1]))

    yield from stream.image_frames(source(), time_source=time_source, counts=counts,
                                   max_pixels=max_pixels)  # fmt: skip


def _pose(rec: Any, path: Path, roles: Roles, topics: list[str], p: Any,
          section: str) -> tf.CameraPose | None:  # fmt: skip
    """Return the camera's pose in the base frame, or None when the recording has none."""
    try:
        return stream.role_pose(rec, path, topics, roles, p, section)
    except RecordingError:
        return None


def _project(obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, k: np.ndarray,
             d: lens.Distortion) -> np.ndarray:  # fmt: skip
    """Project points (N, 3) to px through the camera model (pinhole or fisheye)."""
    if isinstance(d, lens.Fisheye):
        pts, _ = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, k, d.coeffs)
    else:
        pts, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    return np.asarray(pts).reshape(-1, 2)


Stored = tuple[pl.DataFrame, dict[str, Any]]  # a stage's table and metrics, read up to date


def face_layer(path: Path, p: head_pose.HeadPoseParams, roles: Roles, topics: list[str],
               stored: Stored | None = None) -> CameraLayer | None:  # fmt: skip
    """Take head_pose's table (`stored`, else run the stage) and find each frame's landmarks
    again; None without the face camera."""
    if roles.face_image not in topics:
        return None
    try:
        table, metrics = stored or head_pose.head_pose(path, p, roles)
    except MissingRoleError:
        return None
    tracker = face.FaceTracker(track_score=p.track_score, detect_score=p.detect_score,
                               runtime=face.resolve_runtime(p.runtime))  # fmt: skip
    overlay: dict[int, dict[str, Any]] = {}
    drops: list[tuple[int, str]] = []
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # as the stage's workers: the same floating-point results
    try:
        with open_recording(path) as rec:
            k, d, _src = stream.role_camera(rec, path, topics, roles, "face", p, "head_pose")
            pose = _pose(rec, path, roles, topics, p, "head_pose")
            items = _frames(rec, roles.face_image, roles.time_source, p.max_image_pixels, drops)
            for chunk in chunked(items, p.chunk_frames):
                tracker.reset()
                for t, _i, record in chunk:
                    img, reason = frames.decode(record)
                    if img is None:
                        drops.append((t, str(reason)))
                        continue
                    lm, _score, _re = tracker.step(img)
                    hp = None if lm is None else face.solve_head_pose(lm, k, d)
                    if hp is not None and lm is not None:
                        overlay.setdefault(t, {"lm": lm[:, :2], "r": hp.r_cam_model,
                                               "t": hp.t_cm})  # fmt: skip
    finally:
        cv2.setNumThreads(threads)
    topic = "/face_camera/annotations"
    ann = []
    for t, found, roll, pitch, yaw in table.select(
        "time_ns", "face_found", "roll", "pitch", "yaw"
    ).iter_rows():
        o = overlay.get(int(t)) if found else None
        if o is None:
            ann.append(Msg(int(t), 2, topic, fx.image_annotations()))
            continue
        pts = [fx.polygon(int(t), o["lm"][list(FACE_OVAL)], GREEN)]
        rvec, _ = cv2.Rodrigues(o["r"])
        axes = _project(np.array([[0, 0, 0], [AXIS_CM, 0, 0], [0, AXIS_CM, 0], [0, 0, AXIS_CM]],
                                 dtype=np.float64), rvec, o["t"], k, d)  # fmt: skip
        for j in range(3):
            pts.append(fx.polygon(int(t), axes[[0, j + 1]], AXIS_COLOURS[j],
                                  kind=fx.PointsAnnotation.LINE_LIST, thickness=3.0))  # fmt: skip
        text = (f"roll {roll:.1f} pitch {pitch:.1f} yaw {yaw:.1f}" if roll is not None
                else "face")  # fmt: skip
        ann.append(Msg(int(t), 2, topic, fx.image_annotations(
            pts, [fx.label(int(t), o["lm"][10], text, WHITE)])))  # fmt: skip
    return CameraLayer("head_pose", table, metrics, overlay, sorted(drops), ann, pose,
                       p.camera_frame, roles.face_image, "/face_camera/image",
                       roles.time_source)  # fmt: skip


def hand_layer(path: Path, p: hand_track.HandTrackParams, roles: Roles, topics: list[str],
               stored: Stored | None = None) -> CameraLayer | None:  # fmt: skip
    """Take hand_track's table (`stored`, else run the stage) and find each frame's marker
    corners again; None without the hand camera."""
    if roles.hand_image not in topics:
        return None
    try:
        table, metrics = stored or hand_track.hand_track(path, p, roles)
    except MissingRoleError:
        return None
    det = marker.make_detector(p.dictionary)
    finder = board.make_finder(_asdict(p.board), p.dictionary) if p.board else None
    overlay: dict[int, dict[str, Any]] = {}
    drops: list[tuple[int, str]] = []
    with open_recording(path) as rec:
        k, d, _src = stream.role_camera(rec, path, topics, roles, "hand", p, "hand_track")
        pose = _pose(rec, path, roles, topics, p, "hand_track")
        items = _frames(rec, roles.hand_image, roles.time_source, p.max_image_pixels, drops)
        for chunk in chunked(items, p.chunk_frames):
            near = None
            for t, _i, record in chunk:
                img, reason = frames.decode(record, gray=True)
                if img is None:
                    drops.append((t, str(reason)))
                    continue
                if finder is not None:
                    m = board.find_board(finder, img, k, d, edge_refine=p.edge_refine, near=near)
                else:
                    m = marker.find_marker(det, img, p.marker_id, p.marker_size_m, k, d,
                                           edge_refine=p.edge_refine, near=near)  # fmt: skip
                near = None if m is None else (m.corners if p.roi_search else None)
                if m is not None:
                    overlay.setdefault(t, {"corners": np.asarray(m.corners).reshape(-1, 2),
                                           "id": int(m.marker_id), "rvec": m.rvec})  # fmt: skip
    topic = "/hand_camera/annotations"
    ann = []
    for t, found, rejected in table.select("time_ns", "detected", "rejected").iter_rows():
        o = overlay.get(int(t)) if found else None
        if o is None:
            ann.append(Msg(int(t), 2, topic, fx.image_annotations()))
            continue
        c = ORANGE if rejected else GREEN
        text = f"id {o['id']}" + (" rejected" if rejected else "")
        ann.append(Msg(int(t), 2, topic, fx.image_annotations(
            [fx.polygon(int(t), o["corners"], c)], [fx.label(int(t), o["corners"][0], text, c)])))
    return CameraLayer("hand_track", table, metrics, overlay, sorted(drops), ann, pose,
                       p.camera_frame, roles.hand_image, "/hand_camera/image",
                       roles.time_source)  # fmt: skip


def _asdict(b: Any) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(b)


def image_messages(recording: Path, layer: CameraLayer) -> Iterator[Msg]:
    """Yield the layer's frames (those its table holds, first of a repeated stamp) as Foxglove."""
    keep = set(layer.table["time_ns"].to_list())
    seen: set[int] = set()
    with open_recording(recording) as rec:
        for _raw, r, _err in rec.decoded([layer.source_topic]):
            if not isinstance(r, CompressedImage | Image):
                continue
            t = message_time(r.stamp, r.log_time, layer.time_source)
            if t not in keep or t in seen:
                continue
            seen.add(t)
            if isinstance(r, CompressedImage):
                msg: Any = fx.CompressedImage(timestamp=fx.stamp(t), frame_id=layer.frame,
                                              data=r.data, format=r.format)  # fmt: skip
            else:
                msg = fx.RawImage(timestamp=fx.stamp(t), frame_id=layer.frame, width=r.width,
                                  height=r.height, encoding=r.encoding, step=r.step,
                                  data=r.data)  # fmt: skip
            yield Msg(t, 1, layer.image_topic, msg)
