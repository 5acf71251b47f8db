"""Perception benchmarks: the stages against bare loops of the same library calls, same frames.

Each function returns a dict of measured numbers (frames per second, ratios); stages/bench.py
runs `bench_vision` in its own process and writes it to reports/bench.json.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stages import hand_track as ht
from stages import head_pose as hp
from stages.core import geometry
from stages.io.records import CameraInfo, CompressedImage, TFMessage, Transform
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.sim import render
from stages.vision import face, marker

T0 = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333


def _info(k: np.ndarray, frame: str) -> CameraInfo:
    p = (*k[0], 0.0, *k[1], 0.0, *k[2], 0.0)
    return CameraInfo(
        T0,
        T0,
        frame,
        render.HEIGHT,
        render.WIDTH,
        "plumb_bob",
        (0.0,) * 5,
        tuple(k.ravel()),
        (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),
        p,
    )


def marker_frames(n: int, seed: int = 0) -> list[bytes]:
    """Return n JPEG frames of the glove marker moving 0.4 -> 0.9 m from the camera."""
    rng = np.random.default_rng(seed)
    k = render.camera_matrix()
    out = []
    for s in np.linspace(0.0, 1.0, n):
        t = np.array([-0.1 + 0.2 * s, 0.05 * np.sin(6 * s), 0.4 + 0.5 * s])
        r = geometry.rx(180.0 + 20.0 * np.sin(4 * s)) @ geometry.ry(15.0 * np.cos(3 * s))
        img = render.marker_image(r, t, k=k, rng=rng, blur_px=(3.0 * s, 0.0))
        out.append(render.encode_jpeg(img, 85))
    return out


def face_frames(n: int, seed: int = 0) -> list[bytes]:
    """Return n JPEG frames of the face turning smoothly (yaw +-25, pitch +-10 degrees)."""
    rng = np.random.default_rng(seed)
    k = render.camera_matrix()
    out = []
    for s in np.linspace(0.0, 2 * np.pi, n):
        img = render.face_image(
            3.0 * np.sin(s), 10.0 * np.sin(2 * s), 25.0 * np.sin(s), k=k, rng=rng
        )
        out.append(render.encode_jpeg(img, 85))
    return out


def write_recording(path: Path, *, hand: list[bytes], face_jpegs: list[bytes]) -> Path:
    """Write a recording with both cameras, their CameraInfo and /tf_static (base -> camera_b)."""
    k = render.camera_matrix()
    roles = Roles()
    with RecordingWriter(path) as w:
        w.write(roles.hand_info, _info(k, "camera_b_optical"))
        w.write(roles.face_info, _info(k, "camera_a_optical"))
        tf = Transform(T0, "base_link", "camera_b_optical", (0.5, 0.0, 0.8), (1.0, 0.0, 0.0, 0.0))
        w.write(roles.tf_static, TFMessage(T0, T0, (tf,)))
        for topic, frames, fid in (
            (roles.hand_image, hand, "camera_b_optical"),
            (roles.face_image, face_jpegs, "camera_a_optical"),
        ):
            for i, data in enumerate(frames):
                t = T0 + i * FRAME_NS
                w.write(topic, CompressedImage(t, t, fid, "jpeg", data))
    return path


def _best(fns: list[Any], repeats: int, clock: Any = time.perf_counter) -> list[float]:
    """Return each function's best time (s, `clock`) over `repeats` interleaved rounds.

    Interleaving puts every contender under the same background load; the minimum is the run
    least disturbed by other processes. time.process_time counts this process's CPU only (valid
    for in-process work: the bare loops and one-worker stages, which run inline).
    """
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for j, fn in enumerate(fns):
            t0 = clock()
            fn()
            best[j] = min(best[j], clock() - t0)
    return best


def bench_hand_track(work: Path, n: int = 600, repeats: int = 3) -> dict[str, Any]:
    """hand_track (1 and 2 workers) beside a bare loop of imdecode (grey) + detectMarkers."""
    jpegs = marker_frames(n)
    rec = write_recording(work / "bench_hand.mcap", hand=jpegs, face_jpegs=[])
    cv2.setNumThreads(1)
    det = marker.make_detector("DICT_4X4_50")

    def bare() -> None:  # the same decode the stage does: straight to grey
        for data in jpegs:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                det.detectMarkers(img)

    roles = Roles()
    t_bare, t1, t2 = _best(
        [bare,
         lambda: ht.hand_track(rec, ht.HandTrackParams(workers=1), roles),
         lambda: ht.hand_track(rec, ht.HandTrackParams(workers=2), roles)],
        repeats,
    )  # fmt: skip
    c_bare, c1 = _best(
        [bare, lambda: ht.hand_track(rec, ht.HandTrackParams(workers=1), roles)],
        repeats,
        time.process_time,
    )
    df, _ = ht.hand_track(rec, ht.HandTrackParams(workers=1), roles)
    return {
        "cpu_throughput_vs_bare_1_worker": round(c_bare / c1, 3),
        "frames": n,
        "bare_decode_detect_fps": round(n / t_bare, 1),
        "stage_1_worker_fps": round(n / t1, 1),
        "stage_2_workers_fps": round(n / t2, 1),
        "throughput_vs_bare_1_worker": round(t_bare / t1, 3),
        "speedup_2_over_1_workers": round(t1 / t2, 3),
        "detected_fraction": round(float(df["detected"].to_numpy().mean()), 4),
    }


def bench_face_runtimes(jpegs: list[bytes], repeats: int = 3) -> dict[str, Any]:
    """The landmark model on cv2.dnn and on LiteRT, same tracked crops: landmarks/s, agreement."""
    cv2.setNumThreads(1)
    decoded = (cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_COLOR) for d in jpegs)
    imgs = [im for im in decoded if im is not None]
    trackers = {rt: face.FaceTracker(runtime=rt) for rt in ("cv2", "litert")}
    rois = []  # the crops tracking gives (cv2.dnn), so both runtimes see the same pixels
    for img in imgs:
        trackers["cv2"].step(img)
        if trackers["cv2"]._roi is not None:
            rois.append((img, trackers["cv2"]._roi))

    def loop(rt: str) -> Any:
        return lambda: [trackers[rt].landmarks_in(img, roi) for img, roi in rois]

    wall = _best([loop("cv2"), loop("litert")], repeats)
    cpu = _best([loop("cv2"), loop("litert")], repeats, time.process_time)
    px, score = 0.0, 0.0
    for img, roi in rois:
        (a, sa), (b, sb) = (trackers[rt].landmarks_in(img, roi) for rt in ("cv2", "litert"))
        px = max(px, float(np.abs(a[:, :2] - b[:, :2]).max()))
        score = max(score, abs(sa - sb))
    n = len(rois)
    return {
        "crops": n,
        "cv2_landmarks_per_s": round(n / wall[0], 1),
        "litert_landmarks_per_s": round(n / wall[1], 1),
        "cv2_landmarks_per_cpu_second": round(n / cpu[0], 1),
        "litert_landmarks_per_cpu_second": round(n / cpu[1], 1),
        "litert_over_cv2_cpu": round(cpu[0] / cpu[1], 3),
        "max_landmark_disagreement_px": round(px, 6),  # bar: 0.5 px
        "max_face_score_disagreement": round(score, 6),
        "agree_within_0_5_px": px <= 0.5,
        "chosen": face.resolve_runtime("auto"),
    }


def bench_head_pose(work: Path, n: int = 512, repeats: int = 2) -> dict[str, Any]:
    """head_pose frames/s (1 and 2 workers, each runtime) beside imdecode + landmark inference.

    n is a multiple of chunk_frames (64) so that 2 workers get equal shares of the chunks.
    """
    jpegs = face_frames(n)
    rec = write_recording(work / "bench_face.mcap", hand=[], face_jpegs=jpegs)
    cv2.setNumThreads(1)
    tracker = face.FaceTracker()
    first = cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), cv2.IMREAD_COLOR)
    assert first is not None
    tracker.step(first)
    roi = tracker._roi  # a fixed crop: the bare loop does no tracking or detection
    assert roi is not None

    def bare() -> None:
        for data in jpegs:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if img is not None:
                tracker.landmarks_in(img, roi)

    def stage(workers: int, runtime: str = "auto") -> Any:
        p = hp.HeadPoseParams(workers=workers, runtime=runtime)
        return lambda: hp.head_pose(rec, p, Roles())

    t_bare, t1, t2, t1_cv, t2_cv = _best(
        [bare, stage(1), stage(2), stage(1, "cv2"), stage(2, "cv2")], repeats
    )
    c_bare, c1, c1_cv = _best([bare, stage(1), stage(1, "cv2")], repeats, time.process_time)
    return {
        "runtime": tracker.runtime,
        "cpu_throughput_vs_bare_1_worker": round(c_bare / c1, 3),
        "stage_fps_per_cpu_second": round(n / c1, 1),
        "frames": n,
        "bare_decode_landmarks_fps": round(n / t_bare, 1),
        "stage_fps_per_core": round(n / t1, 1),
        "stage_2_workers_fps": round(n / t2, 1),  # target: 250 on 2 cores
        "stage_2_workers_target_met": n / t2 >= 250.0,
        "throughput_vs_bare_1_worker": round(t_bare / t1, 3),
        "speedup_2_over_1_workers": round(t1 / t2, 3),
        "cv2_stage_fps_per_cpu_second": round(n / c1_cv, 1),
        "cv2_stage_fps_per_core": round(n / t1_cv, 1),
        "cv2_stage_2_workers_fps": round(n / t2_cv, 1),
        "speedup_over_cv2_2_workers": round(t2_cv / t2, 3),
        "runtimes": bench_face_runtimes(jpegs[:: max(1, n // 128)]),
    }


def yaw_error_curve(step_deg: int = 10, pitch_deg: float = 5.0) -> dict[str, float | None]:
    """Return {yaw: estimated - true yaw, degrees (None: no face)} from -60 to +60 degrees."""
    rng = np.random.default_rng(7)
    k = render.camera_matrix()
    out: dict[str, float | None] = {}
    for yaw in range(-60, 61, step_deg):
        lm = face.landmarks(render.face_image(0.0, pitch_deg, float(yaw), k=k, rng=rng))
        pose = None if lm is None else face.solve_head_pose(lm, k)
        out[str(yaw)] = round(pose.yaw - yaw, 2) if pose is not None else None
    return out


def bench_vision(work: Path) -> dict[str, Any]:
    """Run every perception benchmark; return one dict of figures."""
    import os

    return {
        "cores_available": len(os.sched_getaffinity(0)),
        "load_average_1min_at_start": round(os.getloadavg()[0], 2),
        "hand_track": bench_hand_track(work),
        "head_pose": bench_head_pose(work),
        "head_pose_yaw_error_deg": yaw_error_curve(),
    }
