"""Run a stream's frame generator in a background thread, so one session uses two cores.

The camera streams render and encode in OpenCV and NumPy, which release the GIL: with each
camera stream in its own thread, a session that runs alone (the last one of the sample, or a
`--workers 1` run) keeps both cores busy instead of one. Each stream draws from its own
numpy Generator and its own caches, so its bytes do not depend on the threads. The thread draws
under stages.sim.portable's settings: OpenCV keeps its IPP switch per thread, and a new thread
starts with IPP on, which rounds differently (26 % of a session's face frames changed).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Generator, Iterator
from typing import TypeVar

from stages.sim.portable import portable_opencv

T = TypeVar("T")

DEPTH = 16  # items buffered ahead of the consumer (a 640x480 JPEG is about 30 kB)
_END = object()


def prefetch(items: Iterator[T], depth: int = DEPTH) -> Generator[T, None, None]:
    """Yield `items` in order, produced by a daemon thread up to `depth` ahead.

    An exception in the producer is raised here, at the item it failed on. Closing this
    generator early (or the consumer failing) stops the producer at its next item.
    """
    q: queue.Queue[object] = queue.Queue(depth)
    stop = threading.Event()

    def put(x: object) -> bool:
        while not stop.is_set():
            try:
                q.put(x, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            with portable_opencv():
                for x in items:
                    if not put(x):
                        return
        except BaseException as err:  # handed to the consumer, raised there
            put(err)
            return
        put(_END)

    thread = threading.Thread(target=produce, name="reachcast-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            x = q.get()
            if x is _END:
                return
            if isinstance(x, BaseException):
                raise x
            yield x  # type: ignore[misc]
    finally:
        stop.set()
        thread.join()
