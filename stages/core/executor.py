"""Run one unit of work per recording: here, recordings side by side, or as Ray tasks on a cluster.

`run(work, extra, units, params_path, sections, config, version)` runs
`work(recording, out, params_path, *extra)` for every (recording, out) whose stamp
(stages/core/incremental.py) changed, and writes the stamp after the outputs, in the process
that ran the work; so a later run, on any executor, finds the same recordings up to date.
Which executor and how many cores come from the `cluster` section of the params file, which no
stamp includes: outputs do not depend on where they were computed.

- local: one process per pending recording, at most `cores` at a time, largest first, each doing
  its own frames on one core (side_by_side_workers) except the last large one, whose frame
  workers share the cores with the others through `cores` core tokens (stages/core/parallel.py)
  and take them over as the others finish: no core idles while the last recording runs. One
  pending recording: the stage's own `workers`, as before.
- ray: one Ray task per recording on the cluster at `ray_address`, with CPUs
  total // recordings (at most the largest node's), its frame workers set to those CPUs; a task
  whose node dies is retried up to `max_retries` times. Every node must see the raw folder, the
  outputs and the project at the same paths (a shared filesystem).

Per recording, the node, the seconds and the retries go to stderr (one line each) and to an
untracked perf file (reports/perf/), never into the stage's outputs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import logging
import os
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from stages.core.errors import MissingRoleError, ParamsError, ReachcastError
from stages.core.incremental import stamp_of, up_to_date, write_stamp
from stages.core.parallel import core_tokens, holding_core, parallel_map, resolve_workers
from stages.core.params import at_least, choice, from_dict, load_yaml, positive
from stages.core.perf import write_perf
from stages.cpu import ray_env

INSTALL_RAY = "pip install -e '.[ray]' (or `make ray`)"
TAIL_WORKERS = 4  # frame workers of the last large recording side by side (at most the cores)
BIG_SHARE = 0.25  # a recording of at least this share of the largest's bytes counts as large


@dataclass(frozen=True)
class ClusterParams:
    """The `cluster` section: where per-recording work runs (never part of a stamp)."""

    executor: str = choice("local", "ray")  # local: this machine | ray: tasks on a Ray cluster
    ray_address: str = "auto"  # the head's host:port; auto: the cluster `ray start` made here
    max_retries: int = at_least(0, default=3)  # re-runs of a task whose worker or node died
    cores: int = at_least(0, default=0)  # local: cores recordings and their frames share; 0: all
    connect_timeout_s: float = positive(10.0)  # ray: give up on an unreachable head after this


@dataclass
class Outcome:
    """What became of one recording, and where and how long it ran (perf only)."""

    recording: str  # file name
    status: str  # ran | up_to_date | without_role | failed
    reason: str = ""  # without_role: the missing role, as the stage said it
    host: str = ""
    node: str = ""  # Ray node id; local: the process id
    seconds: float = 0.0  # wall clock of the task, stamp check included
    attempts: int = 1
    workers: int | None = None  # frame workers forced on the stage (None: its own `workers`)
    error: BaseException | None = field(default=None, repr=False)
    # ray: epoch seconds the driver submitted the task, the task began and ended, the driver had
    # its result (0: not on Ray); what lies outside `seconds` is Ray's overhead for this task
    times: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def perf(self) -> dict[str, Any]:
        """Return the record for the perf file."""
        record = {"status": self.status, "host": self.host, "node": self.node,
                  "seconds": round(self.seconds, 3), "retries": self.attempts - 1,
                  "workers": self.workers}
        submitted, began, ended, got = self.times
        if submitted:
            record.update({"to_start_s": round(began - submitted, 3),
                           "in_task_s": round(ended - began - self.seconds, 3),
                           "back_s": round(got - ended, 3)})
        return record


@dataclass(frozen=True)
class Task:
    """One recording's work, picklable (the function travels by its module:name)."""

    work: str
    extra: tuple[Any, ...]
    recording: Path
    out: Path
    params: str
    sections: tuple[str, ...]
    config: Any
    version: str
    cwd: str  # the driver's: relative paths resolve the same on every node
    stamp: dict[str, str] | None = None  # computed by the driver (local) or by the task (ray)
    workers: int | None = None
    remote: bool = False  # runs in another process: errors must survive pickling


def load_cluster(params_path: str | Path) -> ClusterParams:
    """Load the `cluster` section (absent: run here)."""
    data = load_yaml(params_path)
    if data.get("cluster") is None:
        return ClusterParams()
    return from_dict(ClusterParams, data["cluster"], f"{params_path}:cluster")


def run(
    work: Callable[..., None],
    extra: tuple[Any, ...],
    units: Sequence[tuple[Path, Path]],
    params_path: str,
    sections: Sequence[str],
    config: Any,
    version: str,
    *,
    label: str = "",
    perf: Path | None = None,
) -> list[Outcome]:
    """Run `work` for every (recording, out) not up to date; return outcomes in `units` order."""
    cp = load_cluster(params_path)
    tasks = [Task(_ref(work), extra, rec, out, params_path, tuple(sections), config, version,
                  os.getcwd()) for rec, out in units]  # fmt: skip
    t0 = time.perf_counter()
    say = _Progress(label or _ref(work), len(tasks))
    stats: dict[str, float] = {}
    if cp.executor == "ray":
        outcomes = _run_ray(tasks, cp, say, stats)
    else:
        outcomes = _run_local(tasks, cp, say)
    if perf is not None:
        _write_perf(perf, label, cp, outcomes, time.perf_counter() - t0, stats)
    return outcomes


def run_one(task: Task) -> Outcome:
    """Check the stamp, run the work, then write the stamp (in whichever process runs it)."""
    t0 = time.perf_counter()
    here = os.getcwd()
    os.chdir(task.cwd)
    try:
        name = task.recording.name
        stamp = task.stamp or stamp_of(task.recording, task.config, task.version)
        if up_to_date(task.out, stamp):
            return Outcome(name, "up_to_date", seconds=time.perf_counter() - t0)
        module, _, fn_name = task.work.partition(":")
        fn = getattr(importlib.import_module(module), fn_name)
        with _params_with_workers(task.params, task.sections, task.workers) as params:
            try:
                fn(task.recording, task.out, params, *task.extra)
            except MissingRoleError as err:
                return Outcome(name, "without_role", reason=str(err), workers=task.workers,
                               seconds=time.perf_counter() - t0)
            except ReachcastError as err:
                if not task.remote and params == task.params:
                    raise
                return Outcome(name, "failed", error=_portable(err, params, task.params))
        write_stamp(task.out, stamp)
        return Outcome(name, "ran", workers=task.workers, seconds=time.perf_counter() - t0)
    finally:
        os.chdir(here)


# --- local ---------------------------------------------------------------------------------------


def _run_local(tasks: list[Task], cp: ClusterParams, say: _Progress) -> list[Outcome]:
    # the driver hashes (as before): only pending recordings count against the cores
    tasks = [dataclasses.replace(t, stamp=stamp_of(t.recording, t.config, t.version))
             for t in tasks]
    outcomes: dict[int, Outcome] = {}
    pending: list[int] = []
    for i, t in enumerate(tasks):
        if up_to_date(t.out, t.stamp or {}):
            outcomes[i] = say(Outcome(t.recording.name, "up_to_date", host=_HOST,
                                         node=str(os.getpid())))
        else:
            pending.append(i)
    cores = resolve_workers(cp.cores or None)
    procs = min(len(pending), cores)
    # Longest first, all submitted at once: with results in order and only `procs` in flight, a
    # recording without the role (done at once) held its slot until the long one before it was
    # yielded, so a folder of reach and pose sessions ran its reach sessions one at a time.
    size = {i: _size(tasks[i].recording) for i in pending}
    order = sorted(pending, key=lambda i: (-size[i], i))
    plan = side_by_side_workers([size[i] for i in order], cores, procs)
    todo = [dataclasses.replace(tasks[i], workers=w, remote=procs > 1)
            for i, w in zip(order, plan, strict=True)]
    tokens = core_tokens(cores) if procs > 1 else None
    results = parallel_map(_local_one, todo, workers=max(procs, 1), max_pending=len(todo),
                           hand_down=tokens)
    with contextlib.closing(results):  # type: ignore[type-var]  # a generator: it has close()
        for i, o in zip(order, results, strict=True):
            _raise_failed(o)
            outcomes[i] = say(o)
    return [outcomes[i] for i in range(len(tasks))]


def side_by_side_workers(sizes: list[int], cores: int, procs: int) -> list[int | None]:
    """Frame workers per recording (sizes in start order, largest first) when `procs` run at once.

    One recording: None (the stage's own `workers`). Several: cores // procs each (one core: the
    recording's process does its frames itself, holding a core token), except the last large one
    (at least BIG_SHARE of the largest), the one that would otherwise run alone at the end: it gets
    up to TAIL_WORKERS frame workers, which hold a token per chunk, so they share the cores the
    others still hold and take them as they finish (no idle core at the end). Measured on the
    sample, frame workers for every recording cost more than they gave (hand_track 50 -> 68 s:
    each frame crossed processes), so only the last large one has them.
    """
    if procs <= 1:
        return [None] * len(sizes)
    each = max(1, cores // procs)
    out: list[int | None] = [each] * len(sizes)
    big = [i for i, n in enumerate(sizes) if n >= BIG_SHARE * max(sizes)]
    if big and len(sizes) > procs:
        out[big[-1]] = max(each, min(cores, TAIL_WORKERS))
    return out


def _size(recording: Path) -> int:
    """Bytes of a recording file, or of every file of a bag folder."""
    if recording.is_dir():
        return sum(f.stat().st_size for f in recording.rglob("*") if f.is_file())
    return recording.stat().st_size


def _local_one(task: Task) -> Outcome:
    # its frames in this process: it holds a core while it runs
    with holding_core() if task.workers == 1 else contextlib.nullcontext():
        o = run_one(task)
    o.host, o.node = _HOST, str(os.getpid())
    return o


# --- ray -----------------------------------------------------------------------------------------


def _run_ray(tasks: list[Task], cp: ClusterParams, say: _Progress,
             stats: dict[str, float]) -> list[Outcome]:
    t0 = time.perf_counter()
    ray = _import_ray()
    address = _reachable(ray, cp.ray_address, cp.connect_timeout_s)
    ray.init(address=address, logging_level=logging.WARNING, configure_logging=True,
             runtime_env={"env_vars": ray_env()})  # workers as pinned as here (stages.cpu)
    try:
        return _submit(ray, tasks, cp, say, stats, t0)
    finally:
        ray.shutdown()


def _submit(ray: Any, tasks: list[Task], cp: ClusterParams, say: _Progress,
            stats: dict[str, float], t0: float) -> list[Outcome]:
    if not tasks:
        return []
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    per_node = [int(n.get("Resources", {}).get("CPU", 0)) for n in nodes]
    if not per_node or max(per_node) < 1:
        raise ReachcastError(f"ray cluster at {cp.ray_address}: no node with a CPU")
    cpus = max(1, min(max(per_node), sum(per_node) // len(tasks)))
    stats["startup_s"] = round(time.perf_counter() - t0, 3)  # import Ray, connect, list nodes
    stats["task_cpus"] = cpus
    stats["cluster_cpus"] = sum(per_node)
    remote = ray.remote(_ray_one).options(num_cpus=cpus, max_retries=cp.max_retries,
                                          retry_exceptions=False)
    submitted: dict[int, float] = {}
    refs = {}
    for i, t in enumerate(tasks):
        submitted[i] = time.time()
        refs[remote.remote(dataclasses.replace(t, workers=cpus, remote=True))] = i
    outcomes: dict[int, Outcome] = {}
    try:
        while len(outcomes) < len(tasks):
            ready, _ = ray.wait([r for r, i in refs.items() if i not in outcomes], num_returns=1)
            i = refs[ready[0]]
            try:
                o = ray.get(ready[0])
            except ray.exceptions.RayTaskError:
                raise  # a bug in the task: its traceback
            except ray.exceptions.RayError as err:
                tries = cp.max_retries + 1
                raise ReachcastError(
                    f"{tasks[i].recording}: the Ray task failed {tries} time(s) "
                    f"({type(err).__name__}); see `ray status` and the node logs") from None
            o.times = (submitted[i], o.times[1], o.times[2], time.time())
            _raise_failed(o)
            outcomes[i] = say(o)
    finally:
        for r, i in refs.items():
            if i not in outcomes:
                with contextlib.suppress(Exception):
                    ray.cancel(r, force=True)
    return [outcomes[i] for i in range(len(tasks))]


def _ray_one(task: Task) -> Outcome:
    import ray

    began = time.time()
    o = run_one(task)
    o.host, o.node = _HOST, ray.get_runtime_context().get_node_id()
    # Ray counts the attempts itself (0 first; a retry after a dead worker or node adds one);
    # RuntimeContext has no public getter for it in the pinned Ray
    worker: Any = ray._private.worker.global_worker
    o.attempts = 1 + int(worker.core_worker.get_current_task_attempt_number())
    o.times = (0.0, began, time.time(), 0.0)
    return o


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ReachcastError(f"cluster.executor is ray but Ray is not installed: "
                             f"{INSTALL_RAY}") from None
    return ray


_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"  # every gRPC (HTTP/2) client opens so
_H2_SETTINGS = b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"  # an empty SETTINGS frame


def _reachable(ray: Any, address: str, timeout_s: float) -> str:
    """Return the head's host:port once it answers as a gRPC server within timeout_s.

    ray.init itself waits for an unreachable head for minutes, and for a port where some other
    server listens, for ever, deaf to SIGINT and SIGTERM; this answers in at most timeout_s:
    a TCP connection, then the HTTP/2 opening that Ray's GCS (a gRPC server) must answer with
    a SETTINGS frame. Errors name the address as the user gave it (Ray rewrites 127.0.0.1 to
    the machine's address) and why.
    """
    from ray._private import services

    where = f"cluster.ray_address {address!r}"
    try:
        canon = services.canonicalize_bootstrap_address_or_die(address)
    except (ConnectionError, ValueError) as err:
        raise ReachcastError(f"{where}: no Ray cluster found ({err}); "
                             "start one with `ray start --head` or set the address") from None
    given = address.removeprefix("ray://")
    # the address as the user gave it where it names a port: the one they can check
    host, _, port = (given if given.rpartition(":")[2].isdigit() else canon).rpartition(":")
    shown = where
    resolved = f"; Ray resolved it to {canon}" if canon not in address else ""
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout_s)
    except (OSError, ValueError) as err:
        raise ReachcastError(f"{shown}: cannot reach the Ray head within {timeout_s:g} s "
                             f"({err}{resolved})") from None
    with sock:
        try:
            sock.sendall(_H2_PREFACE + _H2_SETTINGS)
            reply = b""
            while len(reply) < 9:
                sock.settimeout(max(0.01, deadline - time.monotonic()))
                block = sock.recv(9 - len(reply))
                if not block:
                    raise ReachcastError(f"{shown}: the server there closed the connection "
                                         f"without answering: not a Ray head{resolved}")
                reply += block
        except TimeoutError:
            raise ReachcastError(f"{shown}: a server listens there but gave no gRPC answer "
                                 f"within {timeout_s:g} s: not a Ray head "
                                 f"(cluster.connect_timeout_s sets the wait{resolved})") from None
        except OSError as err:
            raise ReachcastError(f"{shown}: the connection failed ({err}{resolved})") from None
    if reply[3] != 0x04:  # frame type SETTINGS
        raise ReachcastError(f"{shown}: the server there does not speak gRPC: not a Ray "
                             f"head{resolved}")
    return canon


# --- shared --------------------------------------------------------------------------------------

_HOST = socket.gethostname()


def _ref(fn: Callable[..., Any]) -> str:
    """Return fn as module:name, the module's real name when it runs as `python -m`."""
    module = fn.__module__
    if module == "__main__":
        spec = getattr(sys.modules["__main__"], "__spec__", None)
        if spec is None:
            raise ValueError(f"{fn.__qualname__}: defined in a script, cannot be sent elsewhere")
        module = spec.name
    return f"{module}:{fn.__qualname__}"


@contextlib.contextmanager
def _params_with_workers(params: str, sections: Sequence[str],
                         workers: int | None) -> Iterator[str]:
    """Yield a params file whose sections' `workers` is `workers` (None: the file as it is)."""
    data = load_yaml(params) if workers is not None else {}
    touched = [s for s in sections if isinstance(data.get(s), dict) and "workers" in data[s]]
    if not touched:
        yield params
        return
    for s in touched:
        data[s]["workers"] = workers
    with tempfile.TemporaryDirectory(prefix="reachcast-") as tmp:
        path = Path(tmp) / Path(params).name
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        yield str(path)


def _portable(err: ReachcastError, used: str, given: str) -> BaseException:
    """Return err as it can cross a process boundary, naming the params file the user gave."""
    text = str(err)
    if used != given:
        text = text.replace(used, given)
        return (ParamsError if isinstance(err, ParamsError) else ReachcastError)(text)
    try:  # what unpickling does: the class called with the error's args
        type(err)(*err.args)
    except TypeError:  # an error class whose __init__ takes other arguments than its message
        return ReachcastError(text)
    return err


def _raise_failed(o: Outcome) -> None:
    if o.status == "failed":
        raise o.error or ReachcastError(f"{o.recording}: failed")


class _Progress:
    """Print one stderr line per finished recording: where, how long, how many retries."""

    def __init__(self, label: str, total: int) -> None:
        self.label, self.total, self.done = label, total, 0

    def __call__(self, o: Outcome) -> Outcome:
        self.done += 1
        where = f" on {o.host} ({o.node[:12]})" if o.status != "up_to_date" else ""
        retries = f", {o.attempts - 1} retries" if o.attempts > 1 else ""
        took = f" in {o.seconds:.2f} s" if o.status != "up_to_date" else ""
        print(f"{self.label}: [{self.done}/{self.total}] {o.recording} "
              f"{o.status.replace('_', ' ')}{where}{took}{retries}", file=sys.stderr)
        return o


def _write_perf(path: Path, label: str, cp: ClusterParams, outcomes: list[Outcome],
                wall_s: float, stats: dict[str, float]) -> None:
    record = {**stats, "stage": label, "executor": cp.executor, "wall_s": round(wall_s, 3),
              "task_s": round(sum(o.seconds for o in outcomes), 3),
              "recordings": {o.recording: o.perf() for o in outcomes}}
    write_perf(record, path)  # timings are extra: a failure only warns
