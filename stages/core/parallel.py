"""Ordered, bounded-memory parallel map over an iterator, across worker processes."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager, nullcontext
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

# Core tokens (a semaphore with one permit per core) shared by pools nested in other pools: a
# worker of a pool made with `hand_down=tokens` keeps them here without holding one, and any pool
# it makes itself has its workers hold a token while they run fn. So recordings side by side, each
# with its own frame workers, keep every core busy to the end: when one recording is done, the
# frame workers of those still running take its tokens (stages/core/executor.py).
_TOKENS: Any = None
_HOLD = False


def core_tokens(cores: int) -> Any:
    """Return a semaphore of `cores` permits that worker processes of any depth can share."""
    return _start_method().BoundedSemaphore(cores)


def resolve_workers(workers: int | None) -> int:
    """Return the worker count: `workers` if positive, else every core this process may use."""
    if workers is not None and workers > 0:
        return workers
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _start_method() -> multiprocessing.context.BaseContext:
    # fork after OpenCV/polars threads have started can deadlock; forkserver forks clean children
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    return multiprocessing.get_context("forkserver")


def _context(preload: list[str]) -> multiprocessing.context.BaseContext:
    # the forkserver imports `preload` once, so later pools start in milliseconds
    ctx = _start_method()
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(preload)  # takes effect only before its first start
    return ctx


def start_forkserver(preload: list[str]) -> None:
    """Start the worker processes' forkserver now, importing `preload` (module names) there.

    A stage that will make a pool calls this before its own heavy imports: the forkserver then
    imports torch beside this process rather than after it, when the first pool starts (about
    1.5 s a stage on this machine). Later pools of any preload use the running server; with
    spawn (no forkserver) this does nothing.
    """
    ctx = _context([*preload, __name__])
    if ctx.get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()


def parallel_map(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    max_pending: int | None = None,
    hand_down: Any = None,
) -> Iterator[R]:
    """Yield fn(item) for each item, in input order, using `workers` processes (None/0: all cores).

    At most `max_pending` items (default 2 x workers) are read ahead of the consumer, so memory
    stays bounded however long the input is. With one worker everything runs in this process.
    `fn` and `initializer` must be picklable (module-level functions); the initializer runs once
    per worker process (e.g. to load a model). Results do not depend on the worker count as long
    as `fn` is a pure function of its item and the initializer's arguments.

    `hand_down` (core_tokens): the workers keep these tokens for the pools they make, whose
    workers then hold one while they run fn; in a process that has tokens, this pool's do.
    """
    n = resolve_workers(workers)
    if n == 1:
        if initializer is not None:
            initializer(*initargs)
        for item in items:
            yield fn(item)
        return
    limit = max(n, max_pending if max_pending is not None else 2 * n)
    pending: deque[Future[R]] = deque()
    preload = sorted({f.__module__ for f in (fn, initializer) if f is not None} - {"__main__"})
    preload.append(__name__)
    tokens, hold = (hand_down, False) if hand_down is not None else (_TOKENS, _TOKENS is not None)
    pool = ProcessPoolExecutor(
        max_workers=n, mp_context=_context(preload), initializer=_worker_init,
        initargs=(initializer, initargs, tokens, hold),
    )  # fmt: skip
    finished = False
    try:
        for item in items:
            pending.append(pool.submit(_call, fn, item))
            if len(pending) >= limit:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # an error, Ctrl-C, SIGTERM or a consumer that stopped early: stop now, not later
            stop_pool(pool)


def stop_pool(pool: ProcessPoolExecutor, grace_s: float = 2.0) -> None:
    """Cancel what is queued, terminate the workers (SIGTERM, then SIGKILL) and reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + grace_s
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


def _worker_init(initializer: Callable[..., Any] | None, initargs: tuple[Any, ...],
                 tokens: Any = None, hold: bool = False) -> None:
    """Run in each worker: leave Ctrl-C to the main process (it stops the workers)."""
    global _TOKENS, _HOLD
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _TOKENS, _HOLD = tokens, hold
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def holding_core() -> Iterator[None]:
    """Hold one of this process's core tokens for the body (a process without tokens: nothing)."""
    if _TOKENS is None:
        yield
        return
    with _TOKENS:
        yield


def _call(fn: Callable[[T], R], item: T) -> R:
    """Run fn(item) in a worker, holding a core token while it runs if this worker must."""
    with holding_core() if _HOLD else nullcontext():
        return fn(item)


def chunked(items: Iterable[T], size: int) -> Iterator[list[T]]:
    """Yield consecutive lists of `size` items (the last may be shorter)."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    buf: list[T] = []
    for item in items:
        buf.append(item)
        if len(buf) == size:
            yield buf
            buf = []
    if buf:
        yield buf
