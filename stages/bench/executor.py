"""Benchmark the executors on head pose over the sample's reach sessions: 1 vs 2 processes, Ray.

    python -m stages.bench.executor [--recordings 2] [--merge reports/bench.json]

The recordings are the default sample's reach sessions (params.yaml `sample`): the `--recordings`
of them with the most even planned lengths (so that two side by side measure the executor, not how
unequal lengths pack onto two cores), read from dataset.raw_dir when there, else simulated here
exactly as the sample stage would. Local: one process (cluster.cores 1, one frame worker), then two
side by side (cores 2), each a `python -m stages.per_recording head-pose` as DVC runs it; the
speedup is the first wall time over the second. Ray: the same recordings on a two-node cluster
started here on 127.0.0.1 (one CPU a node, each node its own process group, stopped by group
afterwards). Ray's overhead per task is what the driver waited for a task beyond the task's own
seconds (the executor's perf record: submitted -> started -> ended -> result back), as a share of
a recording's seconds in the same run; connecting (once per stage) is reported beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import resource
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

import pyarrow.parquet as pq
import yaml

from stages.cli import guarded
from stages.core.code_deps import ROOT
from stages.core.errors import ReachcastError
from stages.core.params import from_dict, load_section, load_yaml
from stages.cpu import ray_env
from stages.io.roles import Roles
from stages.pipeline.sample import SampleParams, config, sessions
from stages.sim.session import SessionSpec, plan_of, simulate_session

SECTIONS = ["roles", "head_pose"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _params(base: Path, work: Path, raw: Path, name: str, **cluster: Any) -> str:
    data = yaml.safe_load(base.read_text())
    data["dataset"]["raw_dir"] = str(raw)
    data["head_pose"]["workers"] = 1
    data["cluster"] = {**data["cluster"], **cluster}
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def _timed(work: Path, params: str, name: str, again: bool = False) -> tuple[float, dict[str, Any]]:
    """Run head pose as dvc.yaml does (a process of its own); return its wall time and perf.

    The perf record gets `cpu_s`: the CPU seconds of that process and the processes it waited
    for (its frame workers; not Ray's workers, which are the nodes' children).
    """
    out, perf = work / name, work / f"perf-{name}{'-again' if again else ''}"
    cmd = [sys.executable, "-m", "stages.per_recording", "head-pose", "--out", str(out),
           "--params", params, "--sections", *SECTIONS, "--perf-dir", str(perf)]
    cpu0 = _children_cpu_s()
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["failed"])[-1]
        raise ReachcastError(f"bench_executor {name}: {last}")
    record: dict[str, Any] = json.loads((perf / "head-pose.json").read_text())
    record["cpu_s"] = _children_cpu_s() - cpu0
    return wall, record


def _children_cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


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
                raise ReachcastError(f"ray head did not start: {(work / 'head.log').read_text()}")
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

    ray.init(address=address, logging_level=logging.ERROR,
             runtime_env={"env_vars": ray_env()})  # workers as pinned as here (stages.cpu)
    try:
        while sum(bool(x["Alive"]) for x in ray.nodes()) < n:
            if time.monotonic() > deadline:
                raise ReachcastError(f"only some of {n} ray nodes joined")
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


def most_even(lengths: dict[str, float], count: int) -> list[str]:
    """Return the `count` names of the closest lengths (longest over shortest), sorted."""
    if not 1 <= count <= len(lengths):
        raise ReachcastError(f"--recordings {count}: the sample has {len(lengths)} reach sessions")
    order = sorted(lengths, key=lambda n: (lengths[n], n))
    windows = [order[i:i + count] for i in range(len(order) - count + 1)]
    best: list[str] = min(windows, key=lambda w: lengths[w[-1]] / lengths[w[0]])
    return sorted(best)


def reach_sessions(work: Path, params: Path, count: int) -> tuple[Path, dict[str, float], float]:
    """Put `count` of the sample's reach sessions in work/raw (linked, or simulated if absent).

    Return the folder, each chosen session's planned length and the whole sample's, in seconds.
    """
    p = load_section(SampleParams, "sample", params)
    data = load_yaml(params)
    roles = from_dict(Roles, data["roles"], f"{params}:roles") if data.get("roles") else Roles()
    cfg = config(p, roles)
    planned = {s.name: (s, plan_of(s, cfg).t_end) for s in sessions(p)}
    specs: dict[str, SessionSpec] = {n: s for n, (s, _) in planned.items() if s.kind == "reach"}
    lengths = {n: planned[n][1] for n in specs}
    chosen = most_even(lengths, count)
    raw, have = work / "raw", ROOT / data["dataset"]["raw_dir"]
    raw.mkdir()
    for name in chosen:
        if (have / f"{name}.mcap").is_file():
            (raw / f"{name}.mcap").symlink_to((have / f"{name}.mcap").resolve())
        else:  # the sample is not here: the same session, simulated (minutes)
            print(f"bench_executor: simulating {name} ({lengths[name]:.0f} s)", file=sys.stderr)
            simulate_session(specs[name], cfg, raw)
    total = sum(t for _, t in planned.values())
    return raw, {n: round(lengths[n], 1) for n in chosen}, round(total, 1)


def _task_overheads(perf: dict[str, Any]) -> list[float]:
    """Return, per task, the seconds the driver waited beyond the task's own."""
    return [r["to_start_s"] + r["in_task_s"] + r["back_s"] for r in perf["recordings"].values()]


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs)


def bench_executor(work: Path, recordings: int = 2,
                   params: Path = ROOT / "params.yaml") -> dict[str, Any]:
    """Time head pose over reach sessions: 1 process, 2 side by side, two Ray nodes."""
    raw, lengths, sample_s = reach_sessions(work, params, recordings)
    load0 = os.getloadavg()[0]
    one, perf1 = _timed(work, _params(params, work, raw, "one", cores=1), "one")
    two, perf2 = _timed(work, _params(params, work, raw, "two", cores=2), "two")
    rows = [pq.read_metadata(f).num_rows for f in sorted((work / "one").glob("*.parquet"))]
    own1 = [t["seconds"] for t in perf1["recordings"].values()]
    out: dict[str, Any] = {
        "recordings": recordings, "sessions": lengths,
        "recording_length_s_mean": round(_mean(list(lengths.values())), 1),
        # both cameras, joints and glove as the sample records them: bytes per recorded hour
        "recording_mb_per_hour": round(sum(f.stat().st_size for f in raw.glob("*.mcap"))
                                       / sum(lengths.values()) * 3600 / 1e6, 1),
        "sample_recorded_s": sample_s,  # every session of the sample, as planned
        "head_pose_frames_per_recording_mean": round(_mean(rows)),
        "head_pose_fps_per_cpu_second": round(sum(rows) / perf1["cpu_s"], 2),
        "load_average_1min_at_start": round(load0, 2),
        "local_1_process_s": round(one, 2), "local_2_processes_s": round(two, 2),
        "speedup_2_over_1_processes": round(one / two, 3),
        "recording_s": round(_mean(own1), 3),
        # CPU seconds of one recording in one process (the stage's start included): the
        # core-seconds a recording costs, whatever else the machine was running
        "recording_cpu_s": round(perf1["cpu_s"] / recordings, 3),
        "local_2_task_s_mean": round(_mean([t["seconds"] for t in perf2["recordings"].values()]),
                                     3),
    }  # fmt: skip
    try:
        import ray  # noqa: F401
    except ImportError:
        out["ray"] = "not installed (pip install -e '.[ray]')"
        return out
    with local_ray_cluster(work) as address:
        ray_params = _params(params, work, raw, "ray", executor="ray", ray_address=address)
        on_ray, perf = _timed(work, ray_params, "ray")
        warm, again = _timed(work, ray_params, "ray", again=True)  # every stamp matches now
    # unless the code changed in between (a shared working tree): then it timed a re-run
    reran = sum(r["status"] == "ran" for r in again["recordings"].values())
    own = [t["seconds"] for t in perf["recordings"].values()]
    over = _task_overheads(perf)
    per_task = _mean(over)
    out.update({
        "ray_2_nodes_s": round(on_ray, 2),
        "ray_startup_s": perf["startup_s"],  # import Ray, connect: once per stage
        "ray_task_s_mean": round(_mean(own), 3),
        "ray_nodes_used": len({t["node"] for t in perf["recordings"].values()}),
        "ray_overhead_per_task_s": round(per_task, 3),
        "ray_overhead_per_task_s_max": round(max(over), 3),
        "ray_to_start_s_mean": round(_mean([r["to_start_s"]
                                            for r in perf["recordings"].values()]), 3),
        "ray_overhead_share_of_task": round(per_task / _mean(own), 4),
        "ray_over_local_2_processes_s": round(on_ray - two, 2),
        "ray_all_up_to_date_s": round(warm, 2) if not reran else None,
        "ray_repeat_reran": reran,
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
    })  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print it, or merge it into a bench.json under benchmarks.executor."""
    ap = argparse.ArgumentParser(prog="python -m stages.bench.executor")
    ap.add_argument("--merge", type=Path, default=None, help="bench.json to add the figures to")
    ap.add_argument("--recordings", type=int, default=2, help="reach sessions of the sample")
    ap.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    args = ap.parse_args(argv)

    def go() -> int:
        with tempfile.TemporaryDirectory(prefix="bench-executor-") as work:
            t0 = time.perf_counter()
            res = bench_executor(Path(work), args.recordings, args.params)
            res["bench_wall_s"] = round(time.perf_counter() - t0, 3)
        print(json.dumps(res, indent=2, sort_keys=True))
        if args.merge is not None:
            report = json.loads(args.merge.read_text()) if args.merge.exists() else {}
            report.setdefault("benchmarks", {})["executor"] = res
            args.merge.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
        return 0

    return guarded(go)


if __name__ == "__main__":
    raise SystemExit(main())
