"""Benchmarks of recording ingest, the simulator, and a no-op `dvc repro`."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

S = 1_000_000_000


def make_big_recording(path: Path, *, target_mb: int, seed: int = 0) -> dict[str, Any]:
    """Write a recording of about target_mb MB at the simulator's rates and frame sizes.

    Frames come from the simulator's renderers (a small pool of rendered JPEG frames, each
    written many times, since rendering 1 GB of unique frames would dominate the benchmark).
    """
    from stages.io.records import CameraInfo, CompressedImage, JointState, Text
    from stages.io.writer import RecordingWriter
    from stages.sim import render

    rng = np.random.default_rng(seed)
    frames_a, frames_b = _frames(render, rng, count=8)
    k = (500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0)
    info = CameraInfo(
        0,
        0,
        "",
        480,
        640,
        "plumb_bob",
        (0.0,) * 5,
        k,
        (1, 0, 0, 0, 1, 0, 0, 0, 1),
        (500.0, 0, 320, 0, 0, 500.0, 240, 0, 0, 0, 1, 0),
    )
    names = (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    from stages.kinematics.rokoko import encode_frame

    glove = encode_frame(np.zeros(24), timestamp_s=0.0)
    n_msgs = 0
    t = 0
    step = S // 1000  # 1 ms ticks: cameras 30 Hz, joints 125 Hz, glove 100 Hz
    with RecordingWriter(path) as w:
        for cam, info_topic in (("/camera_a", "face"), ("/camera_b", "hand")):
            w.write(f"{cam}/camera_info", info._replace(frame_id=f"{cam}_{info_topic}"))
        i = 0
        # chunks reach the disk as they fill, so the file size says how far we are
        while i % 1000 or path.stat().st_size < target_mb * 1_000_000:
            t = 1_000 * S + i * step
            if i % 33 == 0:
                j = (i // 33) % len(frames_a)
                w.write(
                    "/camera_a/image/compressed", CompressedImage(t, t, "a", "jpeg", frames_a[j])
                )
                w.write(
                    "/camera_b/image/compressed", CompressedImage(t, t, "b", "jpeg", frames_b[j])
                )
                n_msgs += 2
            if i % 8 == 0:
                q = tuple(float(x) for x in rng.normal(size=6))
                w.write("/joint_states", JointState(t, t, names, q, (), ()))
                n_msgs += 1
            if i % 10 == 0:
                w.write("/glove/rokoko", Text(t, t, glove))
                n_msgs += 1
            i += 1
    return {"messages": n_msgs, "bytes": path.stat().st_size}


def _frames(render: Any, rng: np.random.Generator, count: int) -> tuple[list[bytes], list[bytes]]:
    """Render `count` face and marker frames as the simulator does, JPEG quality 85."""
    import cv2

    from stages.core.geometry import rx

    faces: list[bytes] = []
    markers: list[bytes] = []
    for i in range(count):
        face = render.face_image(2.0 * i, -5.0 + i, -20.0 + 5.0 * i, distance_m=0.7, rng=rng)
        r = rx(180.0 + 10.0 * (i % 3))  # marker facing the camera, tilted a little
        t = np.array([0.02 * i - 0.08, 0.01 * i, 0.6])
        mark = render.marker_image(r, t, rng=rng)
        for img, out in ((face, faces), (mark, markers)):
            out.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes())
    return faces, markers


def _child(code: str) -> dict[str, Any]:
    """Run python code in a fresh process; it prints JSON; add that process's peak RSS."""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(res.stderr.strip().splitlines()[-1])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    return dict(out)


_REFERENCE = """
import json, resource, time
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
t0 = time.perf_counter(); n = 0
with open({path!r}, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _s, _c, _m, _d in reader.iter_decoded_messages():
        n += 1
dt = time.perf_counter() - t0
print(json.dumps({{"seconds": dt, "messages": n,
      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""

_INGEST = """
import json, resource, time
from pathlib import Path
from stages.pipeline.ingest import IngestParams, ingest_to
from stages.io.roles import Roles
t0 = time.perf_counter()
m = ingest_to(Path({path!r}), Path({out!r}), Roles(), IngestParams())
dt = time.perf_counter() - t0
n = sum(r["messages"] for r in m["roles"].values())
print(json.dumps({{"seconds": dt, "messages": n,
      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def bench_ingest(work: Path, target_mb: int = 1000) -> dict[str, Any]:
    """Ingest a ~1 GB recording beside mcap's own iter_decoded_messages loop over the same file."""
    path = work / "big.mcap"
    made = make_big_recording(path, target_mb=target_mb)
    ref = _child(_REFERENCE.format(path=str(path)))
    ours = _child(_INGEST.format(path=str(path), out=str(work / "out")))
    mb = made["bytes"] / 1e6
    return {
        "file_mb": round(mb, 1),
        "messages": made["messages"],
        "reference_mcap_iter_decoded_s": round(ref["seconds"], 3),
        "ingest_s": round(ours["seconds"], 3),
        "reference_mb_per_s": round(mb / ref["seconds"], 1),
        "ingest_mb_per_s": round(mb / ours["seconds"], 1),
        "throughput_ratio": round(ref["seconds"] / ours["seconds"], 3),
        "throughput_ratio_target": 0.8,
        "ingest_peak_rss_mb": round(ours["peak_rss_mb"], 1),
        "reference_peak_rss_mb": round(ref["peak_rss_mb"], 1),
        "peak_rss_target_mb": 500,
    }


SIM_TRIALS = 8  # the short run: one reach session of this many trials (about 30 s of recording)
FULL_SAMPLE_ENV = "REACHCAST_BENCH_FULL_SAMPLE"  # =1: also time `reachcast simulate` of the sample


def _cpu_wall() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _since(start: tuple[float, float]) -> dict[str, float]:
    """Return the CPU and wall seconds since start (a _cpu_wall())."""
    cpu, wall = _cpu_wall()
    return {"cpu_ms": 1e3 * (cpu - start[0]), "wall_ms": 1e3 * (wall - start[1])}


def bench_simulate(work: Path, trials: int = SIM_TRIALS) -> dict[str, Any]:
    """The simulator's time per camera image against its floor, cv2.imencode, in the same run.

    One reach session of `trials` trials with params.yaml `sample` (its preset), in this process
    with OpenCV on one thread, so every figure is one core's. The session writes two camera
    images per frame step (camera-a and camera-b), so the floor counts per image: the mean time
    of cv2.imencode at sample.jpeg_quality over the session's own images (decoded from its JPEGs,
    re-encoded; timed before and after the simulator). ratio = floor / simulator per image (the
    issue's target: >= 0.5), for the whole session (render, effects, encode, the glove and joint
    streams, MCAP writing) and for the camera streams alone (render, effects, encode). CPU time is
    the headline (robust to other processes on a shared machine); wall time is beside it.
    With REACHCAST_BENCH_FULL_SAMPLE=1 it also runs `reachcast simulate` of the default sample.
    """
    import os

    import cv2

    from stages.core.params import from_dict, load_section, load_yaml
    from stages.io.records import CompressedImage
    from stages.io.roles import Roles
    from stages.pipeline.sample import SampleParams, config
    from stages.sim.portable import portable_opencv
    from stages.sim.session import SessionSpec, session_streams, simulate_session

    params = Path("params.yaml")
    p = load_section(SampleParams, "sample", params)
    raw_roles = load_yaml(params).get("roles")
    cfg = config(p, from_dict(Roles, raw_roles, "params.yaml:roles") if raw_roles else Roles())
    spec = SessionSpec("p01-reach", "reach", 1, trials=trials)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        simulate_session(SessionSpec("p02-reach", "reach", 2, trials=1), cfg, work / "warm-up")
        ss = session_streams(spec, cfg)
        streams: dict[str, dict[str, float]] = {}  # each stream's messages made alone
        jpegs: list[bytes] = []
        with portable_opencv():  # as simulate_session draws (the floor below is the plain one)
            for name, items in ss.streams.items():
                start = _cpu_wall()
                for _log, _topic, rec in items:
                    if isinstance(rec, CompressedImage):
                        jpegs.append(rec.data)
                streams[name] = _since(start)
        flag = [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality]

        def floor() -> dict[str, float]:
            """cv2.imencode of each of the session's images (decoded one at a time), timed."""
            cpu = wall = 0.0
            for j in jpegs:
                img = cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    raise RuntimeError("the simulator wrote an image cv2.imdecode cannot read")
                c, w = _cpu_wall()
                cv2.imencode(".jpg", img, flag)
                c2, w2 = _cpu_wall()
                cpu, wall = cpu + c2 - c, wall + w2 - w
            return {"cpu_ms": 1e3 * cpu, "wall_ms": 1e3 * wall}

        before = floor()
        start = _cpu_wall()
        # one core: the camera threads (for a session with a core idle beside it) add CPU time
        summary = simulate_session(spec, cfg, work / "short", threads=False)
        cameras = (cfg.roles.face_image, cfg.roles.hand_image)
        images = sum(c for t, c in summary["messages"].items() if t in cameras)
        session = _since(start)
        after = floor()
    finally:
        cv2.setNumThreads(threads)
    n = len(jpegs)
    if images != n:
        raise RuntimeError(f"the session wrote {images} images, its camera streams {n}")

    def per_image(x: dict[str, float], key: str = "cpu_ms") -> float:
        return round(x[key] / n, 3)

    fl = {k: (before[k] + after[k]) / 2 for k in before}
    cam = {k: streams["face"][k] + streams["hand"][k] for k in fl}
    out: dict[str, Any] = {
        "what": "simulator CPU ms per camera image vs cv2.imencode of the same images, one core",
        "session": f"{spec.name}, {trials} trials, preset {p.preset}, {summary['duration_s']} s",
        "images": n,
        "jpeg_quality": cfg.jpeg_quality,
        "floor_imencode_ms_per_image": per_image(fl),
        "floor_before_after_ms": [per_image(before), per_image(after)],
        "session_ms_per_image": per_image(session),
        "camera_streams_ms_per_image": per_image(cam),
        "stream_ms_per_image": {k: per_image(v) for k, v in streams.items()},
        # the rest of the session: planning, truth rows and table, merging, MCAP writing
        "rest_ms_per_image": per_image(
            {"cpu_ms": session["cpu_ms"] - sum(v["cpu_ms"] for v in streams.values())}
        ),
        "ratio": round(fl["cpu_ms"] / session["cpu_ms"], 3),
        "ratio_camera_streams": round(fl["cpu_ms"] / cam["cpu_ms"], 3),
        "ratio_target": 0.5,
        "ratio_wall": round(fl["wall_ms"] / session["wall_ms"], 3),
        "session_wall_ms_per_image": per_image(session, "wall_ms"),
        "floor_wall_ms_per_image": per_image(fl, "wall_ms"),
        "load_1min": round(os.getloadavg()[0], 2),
    }
    if os.environ.get(FULL_SAMPLE_ENV) == "1":
        out["full_sample"] = _time_full_sample(work)
    return out


def _time_full_sample(work: Path) -> dict[str, Any]:
    """Time `reachcast simulate` of the default sample (params.yaml `sample`, every core)."""
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "stages.cli", "simulate", str(work / "raw")],
        capture_output=True,
        text=True,
        check=False,
    )
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(res.stderr.strip().splitlines()[-1])
    files = [p for p in (work / "raw").rglob("*") if p.is_file()]
    return {
        "seconds": round(dt, 1),
        "files": len(files),
        "mb": round(sum(p.stat().st_size for p in files) / 1e6, 1),
        "children_peak_rss_mb": round(
            resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1
        ),
    }


def bench_dvc_noop(work: Path) -> dict[str, Any]:
    """Time `dvc repro` in this repository when everything is up to date (run after make repro)."""
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "dvc", "repro"], capture_output=True, text=True, check=False
    )
    dt = time.perf_counter() - t0
    ran = [ln for ln in res.stdout.splitlines() if ln.startswith("Running stage")]
    return {"seconds": round(dt, 2), "returncode": res.returncode, "stages_run": len(ran)}
