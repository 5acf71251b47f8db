"""stages.sim.prefetch: a generator run in a background thread, under portable OpenCV."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import cv2
import pytest

from stages.sim.prefetch import prefetch


def _threads() -> set[str]:
    return {t.name for t in threading.enumerate() if t.name == "reachcast-prefetch"}


def test_items_come_in_order_from_another_thread() -> None:
    seen: list[tuple[int, int]] = []

    def items() -> Iterator[int]:
        for i in range(100):
            seen.append((i, threading.get_ident()))
            yield i * i

    assert list(prefetch(items(), depth=3)) == [i * i for i in range(100)]
    assert {ident for _, ident in seen} != {threading.get_ident()}  # not this thread
    assert not _threads()  # the producer has ended


def test_a_producer_error_is_raised_at_its_item() -> None:
    def items() -> Iterator[int]:
        yield 1
        yield 2
        raise ValueError("frame 3 failed")

    got: list[int] = []
    with pytest.raises(ValueError, match="frame 3 failed"):
        for x in prefetch(items()):
            got.append(x)
    assert got == [1, 2]


def test_closing_early_stops_the_producer() -> None:
    made: list[int] = []

    def items() -> Iterator[int]:
        for i in range(10_000):
            made.append(i)
            yield i

    gen = prefetch(items(), depth=4)
    assert [next(gen) for _ in range(3)] == [0, 1, 2]
    gen.close()
    assert not _threads()
    n = len(made)
    time.sleep(0.2)
    assert len(made) == n and n <= 3 + 4 + 2  # read + buffered + in hand, not the 10,000


def test_the_producer_draws_with_ipp_and_simd_off() -> None:
    """OpenCV's IPP switch is per thread and a new thread starts with it on (it rounds the
    face renderer's warps differently): the producer must switch it off itself."""
    if not cv2.ipp.useIPP():
        pytest.skip("this OpenCV build has no IPP on")

    def items() -> Iterator[tuple[bool, bool, int]]:
        yield cv2.ipp.useIPP(), cv2.useOptimized(), cv2.getNumThreads()

    assert list(prefetch(items())) == [(False, False, 1)]
    assert cv2.ipp.useIPP()  # this thread's switch is as it was
