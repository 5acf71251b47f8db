"""Per-recording stages on a real two-node Ray cluster (127.0.0.1): the bytes of the local executor,
stamps any later run accepts, a killed node's task re-run elsewhere, an unreachable head refused."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent / "faults"))
import inject as inj
from pipeline import params_file

from stages.per_recording import main, run_all

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

RAY = str(Path(sys.executable).parent / "ray")
# the five per-recording stages as dvc.yaml runs them: command, sections, suffix
STAGES = [
    ("ingest", ["roles", "ingest"], ""),
    ("head-pose", ["roles", "head_pose"], ".parquet"),
    ("hand-track", ["roles", "hand_track"], ".parquet"),
    ("ee-labels", ["roles", "ee_labels"], ".parquet"),
    ("glove", ["roles", "glove"], ".parquet"),
]
# a dead node is noticed in about a second instead of the default fifteen or more
FAST_HEALTH = {"RAY_health_check_initial_delay_ms": "0", "RAY_health_check_period_ms": "500",
               "RAY_health_check_timeout_ms": "500", "RAY_health_check_failure_threshold": "2"}


def free_port() -> int:
    """Return a TCP port nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    """A head and a worker node, each `ray start --block` in its own process group."""

    address: str
    head: subprocess.Popen[bytes]
    worker: subprocess.Popen[bytes]
    worker_log: Path


def _node_ports() -> list[str]:
    names = ("--node-manager-port", "--object-manager-port", "--metrics-export-port",
             "--dashboard-agent-grpc-port", "--dashboard-agent-listen-port",
             "--runtime-env-agent-port")
    return [a for n in names for a in (n, str(free_port()))]


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, **FAST_HEALTH, "RAY_USAGE_STATS_ENABLED": "0"}
    with log.open("wb") as fh:
        return subprocess.Popen([RAY, "start", "--block", "--disable-usage-stats",
                                 "--node-ip-address", "127.0.0.1", *args, *_node_ports()],
                                stdout=fh, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)  # fmt: skip


def _stop(p: subprocess.Popen[bytes], sig: signal.Signals = signal.SIGTERM) -> None:
    """End the process group this fixture started and the Ray workers under it.

    Ray puts each worker process in a group of its own, so they are found as descendants first.
    Never `ray stop`: it ends every Ray process on the machine.
    """
    try:
        procs = psutil.Process(p.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        procs = []
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, sig)
    for q in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            q.send_signal(sig)
    _, alive = psutil.wait_procs(procs, timeout=10)
    for q in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            q.kill()
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(10)


def _alive_nodes(address: str) -> int:
    ray.init(address=address, logging_level="ERROR")
    try:
        return sum(bool(n["Alive"]) for n in ray.nodes())
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    """Start a two-node cluster on 127.0.0.1 (1 CPU each) within 120 s; stop it afterwards."""
    tmp = Path(tempfile.mkdtemp(prefix="rc-ray-"))  # short: Ray's socket paths must stay < 108
    port = free_port()
    address = f"127.0.0.1:{port}"
    head = _start(["--head", "--port", str(port), "--num-cpus", "1", "--include-dashboard=false",
                   "--temp-dir", str(tmp / "ray")], tmp / "head.log")
    worker = None
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert head.poll() is None, (tmp / "head.log").read_text()
                assert time.monotonic() < deadline, "the head did not start"
                time.sleep(0.2)
        worker = _start(["--address", address, "--num-cpus", "1",
                         "--resources", json.dumps({"worker_node": 1})], tmp / "worker.log")
        while _alive_nodes(address) < 2:
            assert worker.poll() is None, (tmp / "worker.log").read_text()
            assert time.monotonic() < deadline, "the worker node did not join"
            time.sleep(0.5)
        yield Cluster(address, head, worker, tmp / "worker.log")
    finally:
        for p in (worker, head):
            if p is not None:
                _stop(p, signal.SIGKILL)  # its temp dir goes too: nothing to shut down cleanly
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two small sessions with every role."""
    folder = tmp_path_factory.mktemp("raw")
    for i in range(2):
        inj.write(folder / f"p0{i}-reach.mcap", inj.session_messages(frames=6 + 2 * i))
    return folder


def params(path: Path, raw: Path, **cluster: object) -> str:
    """Write the project's params for `raw` with these `cluster` keys."""
    params_file(path, raw_dir=raw, workers=0)
    data = yaml.safe_load(path.read_text())
    data["cluster"] = {**data["cluster"], **cluster}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def files(out: Path) -> dict[str, bytes]:
    """Return {relative path: bytes} of every file under out, the summary included."""
    return {str(f.relative_to(out)): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}


def test_the_five_stages_on_ray_give_the_local_bytes_and_stamps(cluster: Cluster, raw: Path,
                                                                 tmp_path: Path) -> None:
    local = params(tmp_path / "local.yaml", raw, cores=1)
    on_ray = params(tmp_path / "ray.yaml", raw, executor="ray", ray_address=cluster.address)
    nodes: set[str] = set()
    for command, sections, suffix in STAGES:
        ref, out, perf = tmp_path / f"ref-{command}", tmp_path / command, tmp_path / "perf"
        run_all(command, ref, local, sections, suffix=suffix)
        s = run_all(command, out, on_ray, sections, suffix=suffix, perf_dir=perf)
        assert s["ran"] == ["p00-reach.mcap", "p01-reach.mcap"], command
        assert files(out) == files(ref), command
        again = run_all(command, out, local, sections, suffix=suffix)  # the dvc repro after
        assert again["ran"] == [] and len(again["up_to_date"]) == 2, command
        record = json.loads((perf / f"{command}.json").read_text())
        assert record["executor"] == "ray"
        for r in record["recordings"].values():
            assert r["status"] == "ran" and r["retries"] == 0 and r["workers"] == 1
            assert r["seconds"] > 0 and len(r["node"]) == 56  # a Ray node id
            # Ray's share: submitted -> began, around the work inside the task, ended -> back
            assert r["to_start_s"] > 0 and 0 <= r["in_task_s"] < 1 and r["back_s"] >= 0, r
            assert r["to_start_s"] + r["in_task_s"] + r["back_s"] <= record["wall_s"] - r["seconds"]
            nodes.add(r["node"])
        assert record["startup_s"] < record["wall_s"] and record["task_cpus"] == 1
    assert len(nodes) == 2  # both nodes ran recordings


def test_an_unreachable_head_is_one_error_line_and_nothing_written(
        raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    dead = f"127.0.0.1:{free_port()}"
    p = params(tmp_path / "p.yaml", raw, executor="ray", ray_address=dead, connect_timeout_s=2.0)
    out, perf = tmp_path / "out", tmp_path / "perf"
    t0 = time.monotonic()
    rc = main(["head-pose", "--out", str(out), "--params", p, "--sections", "roles", "head_pose",
               "--perf-dir", str(perf)])
    took = time.monotonic() - t0
    err = capsys.readouterr().err.splitlines()
    # a deadline for a hang (ray.init alone waits minutes for a dead head), not a speed
    assert rc == 1 and len(err) == 1 and took < 120, (took, err)
    assert err[0].startswith(f"error: cluster.ray_address '{dead}': cannot reach the Ray head")
    assert not out.exists() and not perf.exists()


@contextlib.contextmanager
def _listener(behaviour: str) -> Iterator[str]:
    """Yield the address of a plain TCP server (not Ray) that stays silent, closes each
    connection at once, or answers HTTP/1; its thread ends with the block."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(0.2)
    stop = threading.Event()
    held: list[socket.socket] = []

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            if behaviour == "close":
                conn.close()
            elif behaviour == "http":
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                held.append(conn)
            else:
                held.append(conn)  # accepted, never answered

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join(timeout=10)
        for c in held:
            c.close()
        srv.close()


@pytest.mark.parametrize(("behaviour", "why"), [
    ("silent", r"a server listens there but gave no gRPC answer within 2 s: not a Ray head"),
    # a server that closes at once: a clean close, or a reset if our opening reached it first
    ("close", r"(the server there closed the connection without answering: not a Ray head|"
              r"the connection failed \(\[Errno 104\] Connection reset by peer)"),
    ("http", r"the server there does not speak gRPC: not a Ray head"),
])  # fmt: skip
def test_a_port_where_another_server_listens_is_one_error_within_the_timeout(
        raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], behaviour: str,
        why: str) -> None:  # fmt: skip
    """Issue 27, case 19: ray.init waited for ever there, deaf to signals; now the connect
    honours connect_timeout_s and names the address as given, and why."""
    with _listener(behaviour) as address:
        p = params(tmp_path / "p.yaml", raw, executor="ray", ray_address=address,
                   connect_timeout_s=2.0)  # fmt: skip
        out = tmp_path / "out"
        t0 = time.monotonic()
        rc = main(["head-pose", "--out", str(out), "--params", p, "--sections", "roles",
                   "head_pose", "--perf-dir", str(tmp_path / "perf")])  # fmt: skip
        took = time.monotonic() - t0
    err = capsys.readouterr().err.splitlines()
    assert rc == 1 and len(err) == 1 and took < 120, (took, err)  # a hang's deadline, no speed
    assert re.match(f"error: cluster.ray_address '{re.escape(address)}': {why}", err[0]), err
    assert not out.exists()


def _ray_task_pids(node: subprocess.Popen[bytes]) -> list[int]:
    """Return the processes under this node that run a recording's task now (`ray::_ray_one`)."""
    try:
        procs = psutil.Process(node.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    found = []
    for q in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            if " ".join(q.cmdline()).startswith("ray::_ray_one"):
                found.append(q.pid)
    return found


def test_a_killed_worker_node_s_task_reruns_elsewhere_with_the_same_bytes(
        cluster: Cluster, tmp_path: Path) -> None:  # fmt: skip
    """SIGKILL the worker node's group while it runs a recording (last: it ends the node)."""
    raw = tmp_path / "raw"
    raw.mkdir()
    for i in range(3):  # about 2 s of head pose each on this machine
        inj.write(raw / f"p0{i}-reach.mcap", inj.session_messages(frames=100 + i))
    local = params(tmp_path / "local.yaml", raw, cores=1)
    on_ray = params(tmp_path / "ray.yaml", raw, executor="ray", ray_address=cluster.address)
    command, sections, _ = STAGES[1]
    ref, out, perf = tmp_path / "ref", tmp_path / "out", tmp_path / "perf"
    run_all(command, ref, local, sections)
    killed: list[float] = []

    def kill_when_running() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _ray_task_pids(cluster.worker):
            time.sleep(0.05)
        time.sleep(0.5)  # inside the recording, past the model load
        if _ray_task_pids(cluster.worker):
            killed.append(time.monotonic())
        _stop(cluster.worker, signal.SIGKILL)  # the node dies: its group and its workers

    killer = threading.Thread(target=kill_when_running, daemon=True)
    killer.start()
    s = run_all(command, out, on_ray, sections, perf_dir=perf)
    killer.join(5)
    assert killed, "the worker node never ran a task"
    assert cluster.worker.returncode == -signal.SIGKILL
    assert s["ran"] == ["p00-reach.mcap", "p01-reach.mcap", "p02-reach.mcap"]
    assert files(out) == files(ref)
    record = json.loads((perf / "head-pose.json").read_text())["recordings"]
    assert sum(r["retries"] for r in record.values()) >= 1, record  # the killed one ran again
    assert len({r["node"] for r in record.values()}) == 1  # all finished on the head
