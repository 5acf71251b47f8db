"""Ordered, bounded-memory parallel map over an iterator, across worker processes."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def resolve_workers(workers: int | None) -> int:
    """Return the worker count: `workers` if positive, else every core this process may use."""
    if workers is not None and workers > 0:
        return workers
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _context(preload: list[str]) -> multiprocessing.context.BaseContext:
    # fork after OpenCV/polars threads have started can deadlock; forkserver forks clean children
    # from a server that imported `preload` once, so later pools start in milliseconds.
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(preload)  # takes effect only before the server's first start
    return ctx


def parallel_map(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    max_pending: int | None = None,
) -> Iterator[R]:
    """Yield fn(item) for each item, in input order, using `workers` processes (None/0: all cores).

    At most `max_pending` items (default 2 x workers) are read ahead of the consumer, so memory
    stays bounded however long the input is. With one worker everything runs in this process.
    `fn` and `initializer` must be picklable (module-level functions); the initializer runs once
    per worker process (e.g. to load a model). Results do not depend on the worker count as long
    as `fn` is a pure function of its item and the initializer's arguments.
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
    pool = ProcessPoolExecutor(
        max_workers=n, mp_context=_context(preload), initializer=_worker_init,
        initargs=(initializer, initargs),
    )  # fmt: skip
    finished = False
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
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


def _worker_init(initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]) -> None:
    """Run in each worker: leave Ctrl-C to the main process (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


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
