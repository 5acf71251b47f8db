"""Perception benchmarks: the stages against bare loops of the same library calls, same frames.

Each function returns a dict of measured numbers (frames per second, ratios); stages/bench/run.py
runs `bench_vision` in its own process and writes it to reports/bench.json.
"""

from __future__ import annotations

import cProfile
import os
import pickle
import pstats
import resource
import time
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import polars as pl

from stages.camera import frames, stream
from stages.core import geometry
from stages.core.parallel import chunked
from stages.io.reader import open_recording
from stages.io.records import CameraInfo, CompressedImage, TFMessage, Transform
from stages.io.roles import Roles
from stages.io.writer import RecordingWriter
from stages.pipeline import hand_track as ht
from stages.pipeline import head_pose as hp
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
        for topic, jpegs, fid in (
            (roles.hand_image, hand, "camera_b_optical"),
            (roles.face_image, face_jpegs, "camera_a_optical"),
        ):
            for i, data in enumerate(jpegs):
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


def _timed(fn: Any) -> tuple[float, float]:
    """Return (wall s, CPU s of this process) of fn() (in-process work only)."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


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


COMPARED_RUNTIMES = ("cv2", "litert", "openvino")


def bench_face_runtimes(
    pairs: list[tuple[np.ndarray, face.Roi]], repeats: int = 3
) -> dict[str, Any]:
    """The landmark model on cv2.dnn, LiteRT and OpenVINO, same (image, tracked crop) pairs.

    Landmarks per wall second and per CPU-second (this process only: robust to other load; the
    best of `repeats` interleaved rounds), each runtime's largest landmark (px) and face-score
    disagreement with cv2.dnn over the pairs, and which runtime `auto` picks: the fastest that
    agrees within 0.5 px.
    """
    cv2.setNumThreads(1)
    rts = [rt for rt in COMPARED_RUNTIMES if rt == "cv2" or face.runtime_installed(rt)]
    trackers = {rt: face.FaceTracker(runtime=rt) for rt in rts}

    def loop(rt: str) -> Any:
        return lambda: [trackers[rt].landmarks_in(img, roi) for img, roi in pairs]

    wall = dict.fromkeys(rts, float("inf"))
    cpu = dict.fromkeys(rts, float("inf"))
    for _ in range(repeats):
        for rt in rts:
            w, c = _timed(loop(rt))
            wall[rt], cpu[rt] = min(wall[rt], w), min(cpu[rt], c)
    px = dict.fromkeys(rts, 0.0)
    score = dict.fromkeys(rts, 0.0)
    for img, roi in pairs:
        ref, s_ref = trackers["cv2"].landmarks_in(img, roi)
        for rt in rts[1:]:
            lm, s_rt = trackers[rt].landmarks_in(img, roi)
            px[rt] = max(px[rt], float(np.abs(lm[:, :2] - ref[:, :2]).max()))
            score[rt] = max(score[rt], abs(s_rt - s_ref))
    n = len(pairs)
    out: dict[str, Any] = {"crops": n, "compared": rts}
    for rt in rts:
        out[f"{rt}_landmarks_per_s"] = round(n / wall[rt], 1)
        out[f"{rt}_landmarks_per_cpu_second"] = round(n / cpu[rt], 1)
        if rt != "cv2":
            out[f"{rt}_over_cv2_cpu"] = round(cpu["cv2"] / cpu[rt], 3)
            out[f"{rt}_max_landmark_disagreement_px"] = round(px[rt], 6)  # bar: 0.5 px
            out[f"{rt}_max_face_score_disagreement"] = round(score[rt], 6)
    if "litert" in rts and "openvino" in rts:
        out["openvino_over_litert_cpu"] = round(cpu["litert"] / cpu["openvino"], 3)
    agreeing = [rt for rt in rts if px[rt] <= 0.5]
    out["agree_within_0_5_px"] = len(agreeing) == len(rts)
    out["fastest_agreeing"] = min(agreeing, key=lambda rt: cpu[rt])
    out["chosen"] = face.resolve_runtime("auto")
    return out


SAMPLE = Path("data/raw/sample")  # the default sample (`dvc repro sample`)
# the face stage's topics an excerpt keeps, with camera-b's, which share its MCAP chunks (the
# parent decompresses them too); glove and joint messages are left out
_EXCERPT_ROLES = ("face_image", "face_info", "hand_image", "hand_info", "tf_static", "tf", "trials")


def excerpt(src: Path, dst: Path, frames: int, roles: Roles) -> int:
    """Copy src's first `frames` face frames, with the messages logged among them, to dst.

    Returns the face frames copied (fewer when src has fewer).
    """
    want = {getattr(roles, r) for r in _EXCERPT_ROLES}
    n = 0
    with open_recording(src) as rec, RecordingWriter(dst) as w:
        topics = [c.topic for c in rec.channels() if c.topic in want]
        for raw, r, _err in rec.decoded(topics):
            if r is None:
                continue
            if raw.topic == roles.face_image:
                if n == frames:
                    break
                n += 1
            w.write(raw.topic, r, log_time=raw.log_time)
    return n


def sample_face_sources() -> list[tuple[Path, int]]:
    """Return (recording, face frames) for each of the default sample's face recordings."""
    roles, out = Roles(), []
    for src in sorted(SAMPLE.glob("*.mcap")) if SAMPLE.is_dir() else []:
        with open_recording(src) as rec:
            n = sum(c.count or 0 for c in rec.channels() if c.topic == roles.face_image)
        if n:
            out.append((src, n))
    return out


def face_recordings(
    work: Path, frames: int, sources: list[tuple[Path, int]], per: int = 1024
) -> tuple[list[Path], str]:
    """Return excerpts of the sources (`per` face frames each, `frames` in all), and what they are.

    Without sources, one recording of rendered frames (face_frames) stands in.
    """
    if not sources:
        path = write_recording(work / "bench_face.mcap", hand=[], face_jpegs=face_frames(frames))
        return [path], "rendered (no default sample in data/raw/sample)"
    out, left = [], frames
    for src, _n in sources:
        if left <= 0:
            break
        dst = work / f"excerpt_{src.stem}.mcap"
        left -= excerpt(src, dst, min(per, left), Roles())
        out.append(dst)
    names = ", ".join(f"{p.stem.removeprefix('excerpt_')}" for p in out)
    return out, f"{SAMPLE} ({names}: the first {per} face frames of each)"


def _tree_cpu_s() -> float:
    """CPU seconds of this process and of its children and their descendants that have ended."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _stop_forkserver() -> None:
    """End the multiprocessing fork server, so that its workers' CPU time reaches RUSAGE_CHILDREN.

    The stage's worker processes are children of the fork server (stages.core.parallel), which
    reaps them; its own rusage, theirs included, is counted here once it has ended and been
    waited for. The next pool starts a fresh server, whose start is then part of what is timed.
    """
    from multiprocessing import forkserver

    forkserver._forkserver._stop()  # type: ignore[attr-defined]  # the stdlib has no public stop


def _stage_run(
    recs: list[Path], workers: int, **kw: Any
) -> tuple[float, float, list[pl.DataFrame]]:
    """Run head_pose on recs once (kw: other HeadPoseParams): (wall s, CPU s of all, tables)."""
    p, roles = hp.HeadPoseParams(workers=workers, **kw), Roles()
    _stop_forkserver()
    c0, t0 = _tree_cpu_s(), time.perf_counter()
    tables = [hp.head_pose(rec, p, roles)[0] for rec in recs]
    wall = time.perf_counter() - t0
    _stop_forkserver()
    return wall, _tree_cpu_s() - c0, tables


def _start_cost(work: Path, src: Path, repeats: int) -> tuple[float, float]:
    """Return (best wall s, best CPU s) of a 2-worker run on 2 frames of src, one task each.

    What every recording's run pays before its frames: the fork server's start and imports,
    two workers, their model loads (and 2 detections).
    """
    rec = work / "start_cost.mcap"
    excerpt(src, rec, 2, Roles())
    p, roles = hp.HeadPoseParams(workers=2, chunk_frames=1), Roles()
    wall, cpu = float("inf"), float("inf")
    for _ in range(repeats):
        _stop_forkserver()
        c0, t0 = _tree_cpu_s(), time.perf_counter()
        hp.head_pose(rec, p, roles)
        t = time.perf_counter() - t0
        _stop_forkserver()
        wall, cpu = min(wall, t), min(cpu, _tree_cpu_s() - c0)
    return wall, cpu


def _tracked_crops(recs: list[Path]) -> tuple[list[bytes], list[face.Roi | None]]:
    """Return every face frame's JPEG and the crop tracking ran its landmarks in (one pass).

    None: the frame ran the detector (tracking had no face from the frame before).
    """
    roles, tracker = Roles(), face.FaceTracker()
    jpegs: list[bytes] = []
    rois: list[face.Roi | None] = []
    for rec in recs:
        tracker.reset()
        with open_recording(rec) as r:
            for _raw, msg, _err in r.decoded([roles.face_image]):
                if not isinstance(msg, CompressedImage):
                    continue
                img, _ = frames.decode(msg)
                if img is None:
                    continue
                jpegs.append(msg.data)
                rois.append(tracker.roi)
                tracker.step(img)
    return jpegs, rois


# profile parts: (label, module file suffix or "" for a builtin, function names as cProfile has
# them, space-separated; none of them calls another)
_PARTS = (
    ("read MCAP: chunks, zstd, CDR", "camera/stream.py", "image_frames"),
    ("JPEG decode", "camera/frames.py", "decode"),
    ("landmarks: crop + model", "vision/face.py", "landmarks_in landmarks_many"),
    ("detector (chunk starts, lost faces)", "vision/face.py", "detect"),
    ("PnP: SQPnP + LM + reprojection", "vision/face.py", "solve_head_pose"),
    ("table: sort, jumps, neutral", "stages/pipeline/head_pose.py", "head_pose_table"),
)


def profile_head_pose(recs: list[Path], rows: int) -> dict[str, Any]:
    """CPU ms per frame of each part of the stage (1 worker, inline), under cProfile.

    Parts are cumulative times of the functions named in _PARTS (a detection's landmark passes
    count under landmarks); `other` is the profiled run's CPU time less those parts: tracking
    logic, rows, Python, and the profiler's own cost. Pickling: one round trip of the stage's
    tasks (what 2 workers add per frame).
    """
    prof = cProfile.Profile(time.process_time)
    p, roles = hp.HeadPoseParams(workers=1), Roles()
    c0 = time.process_time()
    prof.enable()
    for rec in recs:
        hp.head_pose(rec, p, roles)
    prof.disable()
    profiled = time.process_time() - c0
    stats: dict[tuple[str, int, str], tuple[Any, ...]] = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    out: dict[str, float] = {}
    for label, where, name in _PARTS:
        ct = sum(v[3] for (f, _l, fn), v in stats.items()
                 if fn in name.split() and f.endswith(where))  # fmt: skip
        out[label] = round(1e3 * ct / rows, 3)
    # the runtimes' own calls: LiteRT's Invoke, cv2.dnn's forward, OpenVINO's infer
    invoke = sum(v[2] for (_f, _l, fn), v in stats.items()
                 if "Invoke" in fn or "'forward'" in fn or "_pyopenvino.infer" in fn)
    out["other: tracking, rows, Python"] = round(1e3 * profiled / rows - sum(out.values()), 3)
    tasks: list[list[Any]] = []
    for rec in recs:
        with open_recording(rec) as r:
            frames_in = stream.image_frames(
                r.decoded([roles.face_image]), time_source=roles.time_source, counts=Counter()
            )
            tasks.extend(chunked(frames_in, p.chunk_frames))
    c0 = time.process_time()
    for task in tasks:  # the sending side only: nothing in stages/ unpickles (test_security)
        pickle.dumps(task)
    n = sum(len(t) for t in tasks)
    return {
        "cpu_ms_per_frame": out,
        "model_invoke_ms_per_frame": round(1e3 * invoke / rows, 3),  # both models' runtime calls
        "pickle_dumps_ms_per_frame": round(1e3 * (time.process_time() - c0) / n, 4),
    }


def bench_head_pose(work: Path, n: int = 2048, repeats: int = 2) -> dict[str, Any]:
    """head_pose over the sample's face frames: frames/s on 1 and 2 workers, per CPU-second.

    The reference, same frames, same run: a bare loop of imdecode + the landmark model on each
    frame's tracked crop (no detection, PnP, tables or processes). CPU-seconds count every
    process (fork server and workers too), so they hold under other load on the machine; the
    2-core projection is what two otherwise idle cores would give at that CPU cost.
    """
    load0 = os.getloadavg()[0]
    sources = sample_face_sources()
    recs, source = face_recordings(work, n, sources)
    lengths = [m for _src, m in sources]
    cv2.setNumThreads(1)
    c0 = time.process_time()
    tracker = face.FaceTracker()  # what each worker loads once
    model_load_s = time.process_time() - c0
    jpegs, rois = _tracked_crops(recs)
    pairs = [(data, roi) for data, roi in zip(jpegs, rois, strict=True) if roi is not None]

    def bare() -> None:
        for data, roi in pairs:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if img is not None:
                tracker.landmarks_in(img, roi)

    # interleaved rounds put the three under the same load; each figure is its best round
    t_bare = c_bare = t1 = c1 = t2 = c2 = t2b1 = c2b1 = float("inf")
    for _ in range(repeats):
        w, c = _timed(bare)  # one process: its own CPU time is all of it
        t_bare, c_bare = min(t_bare, w), min(c_bare, c)
        w, c, tables = _stage_run(recs, 1)
        t1, c1 = min(t1, w), min(c1, c)
        w, c, tables2 = _stage_run(recs, 2)
        t2, c2 = min(t2, w), min(c2, c)
        w, c, tables3 = _stage_run(recs, 2, landmark_batch=1)  # one crop a model run
        t2b1, c2b1 = min(t2b1, w), min(c2b1, c)
    same = all(a.equals(b) for a, b in zip(tables, tables2, strict=True))
    same_batch = all(a.equals(b) for a, b in zip(tables2, tables3, strict=True))
    rows = sum(t.height for t in tables)
    start_wall, start_cpu = _start_cost(work, sources[0][0] if sources else recs[0], repeats)
    per_cpu = (c2 - start_cpu) / rows  # a frame's CPU-seconds on 2 workers, start-up aside
    length = float(np.mean(lengths)) if lengths else float(rows)
    crops = []  # every k-th pair, decoded: the runtimes see the same pixels and crops
    for data, roi in pairs[:: max(1, len(pairs) // 96)]:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            crops.append((img, roi))
    return {
        "frames": len(jpegs),
        "frames_source": source,
        "recordings": len(recs),
        "load_average_1min_before_after": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "runtime": tracker.runtime,
        "face_found": int(sum(int(t["face_found"].sum()) for t in tables)),
        "stage_2_workers_fps": round(rows / t2, 1),  # target: 250 on 2 cores
        "stage_2_workers_target_met": rows / t2 >= 250.0,
        "stage_2_workers_frames_per_cpu_second": round(rows / c2, 1),  # every process
        "stage_2_core_fps_projected": round(2 * rows / c2, 1),  # two idle cores at that cost
        "start_cpu_s_2_workers": round(start_cpu, 3),  # per recording: fork server, workers
        "start_wall_s_2_workers": round(start_wall, 3),
        "sample_face_frames_per_recording": round(length),
        # two idle cores on a whole sample recording: its start-up once, then per_cpu a frame
        "stage_2_core_fps_projected_sample_recording": round(
            2 / (per_cpu + start_cpu / length), 1
        ),
        "stage_fps_per_core": round(rows / t1, 1),  # 1 worker (inline), wall clock
        "stage_fps_per_cpu_second": round(rows / c1, 1),  # 1 worker, every process
        "bare_decode_landmarks_fps": round(len(pairs) / t_bare, 1),
        "bare_decode_landmarks_per_cpu_second": round(len(pairs) / c_bare, 1),
        "cpu_throughput_vs_bare_1_worker": round((rows / c1) / (len(pairs) / c_bare), 3),
        "throughput_vs_bare_1_worker": round((rows / t1) / (len(pairs) / t_bare), 3),
        "speedup_2_over_1_workers": round(t1 / t2, 3),
        # landmark_batch chunks side by side, their crops one model run, against one crop a run
        "landmark_batch": hp.HeadPoseParams().landmark_batch,
        "stage_2_workers_fps_landmark_batch_1": round(rows / t2b1, 1),
        "stage_2_workers_frames_per_cpu_second_landmark_batch_1": round(rows / c2b1, 1),
        "landmark_batch_cpu_speedup": round(c2b1 / c2, 3),
        "tables_same_batched_and_one_by_one": same_batch,
        "tables_same_on_1_and_2_workers": same,
        "model_load_cpu_s_per_worker": round(model_load_s, 3),  # both models, once a worker
        "profile_1_worker": profile_head_pose(recs[:1], tables[0].height),  # first excerpt
        "runtimes": bench_face_runtimes(crops),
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
    return {
        "cores_available": len(os.sched_getaffinity(0)),
        "load_average_1min_at_start": round(os.getloadavg()[0], 2),
        "hand_track": bench_hand_track(work),
        "head_pose": bench_head_pose(work),
        "head_pose_yaw_error_deg": yaw_error_curve(),
    }
