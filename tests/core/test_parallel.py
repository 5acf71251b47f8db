"""parallel_map: order, bounded read-ahead, same results for any worker count, errors propagate."""

from __future__ import annotations

import math
import operator

import pytest

from stages.core.parallel import chunked, parallel_map, resolve_workers


def test_order_and_values_match_serial_for_1_and_2_workers() -> None:
    items = list(range(200))
    serial = [math.sqrt(i) for i in items]
    assert list(parallel_map(math.sqrt, items, workers=1)) == serial
    assert list(parallel_map(math.sqrt, items, workers=2)) == serial


def test_read_ahead_is_bounded() -> None:
    consumed = 0

    def gen():
        nonlocal consumed
        for i in range(1000):
            consumed += 1
            yield i

    it = parallel_map(operator.neg, gen(), workers=2, max_pending=4)
    first = [next(it) for _ in range(3)]
    assert first == [0, -1, -2]
    assert consumed <= 3 + 4  # never more than max_pending ahead of what was yielded
    it.close()


def test_worker_error_propagates() -> None:
    with pytest.raises(ValueError):
        list(parallel_map(math.sqrt, [4.0, -1.0, 9.0], workers=2))


def test_chunked_and_workers() -> None:
    assert list(chunked(range(7), 3)) == [[0, 1, 2], [3, 4, 5], [6]]
    assert resolve_workers(3) == 3
    assert resolve_workers(None) >= 1
    with pytest.raises(ValueError):
        list(chunked([1], 0))
