"""Benchmark the executors on head pose: recordings one after another vs side by side, and on Ray.

    python -m stages.bench_executor [--merge reports/bench.json]

Local: N recordings with one process (cluster.cores 1, one frame worker), then two side by side
(cores 2), each a `python -m stages.per_recording head-pose` as DVC runs it; the speedup is the
first wall time over the second. Ray: the same recordings on a
two-node cluster started here on 127.0.0.1 (one CPU a node, each node its own process group,
stopped by group afterwards); its overhead per task is the stage's wall time after connecting,
times the task slots, less the tasks' own seconds, per task (and as a share of a task's time).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from stages.bench_vision import face_frames, write_recording
from stages.code_deps import ROOT

SECTIONS = ["roles", "head_pose"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _params(work: Path, raw: Path, name: str, **cluster: Any) -> str:
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    data["dataset"]["raw_dir"] = str(raw)
    data["head_pose"]["workers"] = 1
    data["cluster"] = {**data["cluster"], **cluster}
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def _timed(work: Path, params: str, name: str, again: bool = False) -> tuple[float, dict[str, Any]]:
    """Run head pose as dvc.yaml does (a process of its own); return its wall time and perf."""
    out, perf = work / name, work / f"perf-{name}{'-again' if again else ''}"
    cmd = [sys.executable, "-m", "stages.per_recording", "head-pose", "--out", str(out),
           "--params", params, "--sections", *SECTIONS, "--perf-dir", str(perf)]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"{name}: {res.stderr.strip().splitlines()[-1:]}")
    return wall, json.loads((perf / "head-pose.json").read_text())


@contextlib.contextmanager
def local_ray_cluster(work: Path, nodes: int = 2, timeout_s: float = 120) -> Iterator[str]:
    """Start `nodes` Ray nodes of one CPU on 127.0.0.1, yield the head's address, stop them."""
    ray = str(Path(sys.executable).parent / "ray")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    port = _free_port()
    address = f"127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    temp = tempfile.mkdtemp(prefix="rc-ray-")  # short: Ray's socket paths must stay < 108

    def start(args: list[str], log: str) -> None:
        with (work / log).open("wb") as fh:
            procs.append(subprocess.Popen(
                [ray, "start", "--block", "--disable-usage-stats", "--node-ip-address",
                 "127.0.0.1", "--num-cpus", "1", *args], stdout=fh, stderr=subprocess.STDOUT,
                env=env, start_new_session=True))  # fmt: skip

    try:
        start(["--head", "--port", str(port), "--include-dashboard=false",
               "--temp-dir", temp], "head.log")
        deadline = time.monotonic() + timeout_s
        while not _listening(port):
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError(f"ray head did not start: {(work / 'head.log').read_text()}")
            time.sleep(0.2)
        for i in range(1, nodes):
            start(["--address", address], f"node{i}.log")
        _wait_nodes(address, nodes, deadline)
        yield address
    finally:
        for p in reversed(procs):
            _stop_group(p)
        shutil.rmtree(temp, ignore_errors=True)


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except OSError:
        return False
    return True


def _wait_nodes(address: str, n: int, deadline: float) -> None:
    import ray

    ray.init(address=address, logging_level=logging.ERROR)
    try:
        while sum(bool(x["Alive"]) for x in ray.nodes()) < n:
            if time.monotonic() > deadline:
                raise RuntimeError(f"only some of {n} ray nodes joined")
            time.sleep(0.5)
    finally:
        ray.shutdown()


def _stop_group(p: subprocess.Popen[bytes]) -> None:
    """SIGKILL the node's process group and the Ray workers under it (each in its own group)."""
    try:
        import psutil

        children = psutil.Process(p.pid).children(recursive=True)
    except Exception:  # psutil missing or the node gone: the group is all we can reach
        children = []
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    for c in children:
        with contextlib.suppress(Exception):
            c.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(10)


def bench_executor(work: Path, recordings: int = 6, frames: int = 300) -> dict[str, Any]:
    """Time head pose over `recordings` sessions: 1 process, 2 side by side, two Ray nodes."""
    raw = work / "raw"
    raw.mkdir()
    for i in range(recordings):
        write_recording(raw / f"p{i:02d}-reach.mcap", hand=[], face_jpegs=face_frames(frames, i))
    one, _ = _timed(work, _params(work, raw, "one", cores=1), "one")
    two, perf2 = _timed(work, _params(work, raw, "two", cores=2), "two")
    out: dict[str, Any] = {
        "recordings": recordings, "frames_per_recording": frames,
        "load_average_1min_at_start": round(os.getloadavg()[0], 2),
        "local_1_process_s": round(one, 2), "local_2_processes_s": round(two, 2),
        "speedup_2_over_1_processes": round(one / two, 3),
        "recording_s": round(one / recordings, 3),
    }
    try:
        import ray  # noqa: F401
    except ImportError:
        out["ray"] = "not installed (pip install -e '.[ray]')"
        return out
    with local_ray_cluster(work) as address:
        params = _params(work, raw, "ray", executor="ray", ray_address=address)
        on_ray, perf = _timed(work, params, "ray")
        warm, _ = _timed(work, params, "ray", again=True)  # every stamp matches now
    task_s = [t["seconds"] for t in perf["recordings"].values()]
    slots = int(perf["cluster_cpus"]) // int(perf["task_cpus"])
    # the wall time past connecting, beyond the tasks' own time spread over the slots, per task
    per_task = ((perf["wall_s"] - perf["startup_s"]) * slots - sum(task_s)) / recordings
    out.update({
        "ray_2_nodes_s": round(on_ray, 2),
        "ray_startup_s": perf["startup_s"],
        "ray_task_s_mean": round(sum(task_s) / recordings, 3),
        "ray_nodes_used": len({t["node"] for t in perf["recordings"].values()}),
        "ray_overhead_per_task_s": round(per_task, 3),
        "ray_overhead_share_of_task": round(per_task / (sum(task_s) / recordings), 3),
        "ray_all_up_to_date_s": round(warm, 2),
        "local_2_task_s_mean": round(sum(t["seconds"] for t in perf2["recordings"].values())
                                     / recordings, 3),
    })  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print it, or merge it into a bench.json under benchmarks.executor."""
    ap = argparse.ArgumentParser(prog="python -m stages.bench_executor")
    ap.add_argument("--merge", type=Path, default=None, help="bench.json to add the figures to")
    ap.add_argument("--recordings", type=int, default=6)
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-executor-") as work:
        t0 = time.perf_counter()
        res = bench_executor(Path(work), args.recordings, args.frames)
        res["bench_wall_s"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(res, indent=2, sort_keys=True))
    if args.merge is not None:
        report = json.loads(args.merge.read_text()) if args.merge.exists() else {}
        report.setdefault("benchmarks", {})["executor"] = res
        args.merge.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
