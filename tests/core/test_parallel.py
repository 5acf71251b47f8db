"""parallel_map: order, bounded read-ahead, same results for any worker count, errors propagate."""

from __future__ import annotations

import math
import operator
import subprocess
import sys
from pathlib import Path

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


def most_at_once(spans: list[tuple[float, float]]) -> int:
    """Return how many of the (start, end) spans overlap at the busiest moment."""
    edges = sorted([(s, 1) for s, _ in spans] + [(e, -1) for _, e in spans])
    now = peak = 0
    for _, step in edges:
        now += step
        peak = max(peak, now)
    return peak


def test_core_tokens_bound_nested_pools_and_pass_to_whoever_still_works() -> None:
    """Two 'recordings' side by side, each with 2 frame workers, share 2 core tokens: never more
    than 2 chunks at once, and once the short one is done the long one runs 2 chunks at a time."""
    from parallel_probe import recording

    from stages.core.parallel import core_tokens

    jobs = [("long", 6), ("short", 1)]
    got = list(parallel_map(recording, jobs, workers=2, hand_down=core_tokens(2)))
    rows = [r for rec in got for r in rec]
    assert [(r[0], r[1]) for r in rows] == [("long", i) for i in range(6)] + [("short", 0)]
    assert most_at_once([(r[3], r[4]) for r in rows]) <= 2  # 4 frame workers, 2 tokens
    short_end = max(r[4] for r in rows if r[0] == "short")
    after = [(r[3], r[4]) for r in rows if r[0] == "long" and r[3] >= short_end - 0.01]
    assert most_at_once(after) == 2, rows  # the long one's two workers both ran: no idle core
    assert len({r[2] for r in rows if r[0] == "long"}) == 2


def test_without_tokens_nested_pools_are_not_bounded() -> None:
    """The control: the same nesting with no tokens runs all 4 frame workers at once."""
    from parallel_probe import recording

    got = list(parallel_map(recording, [("a", 2), ("b", 2)], workers=2))
    rows = [r for rec in got for r in rec]
    assert most_at_once([(r[3], r[4]) for r in rows]) > 2


def test_start_forkserver_preloads_the_named_modules_for_later_pools(tmp_path: Path) -> None:
    """The workers of a later pool fork from a server that already imported the modules."""
    (tmp_path / "probe.py").write_text(
        "import sys\n\ndef loaded(name):\n    return name in sys.modules\n")
    driver = tmp_path / "driver.py"
    driver.write_text(
        "import sys\n"
        "from stages.core.parallel import parallel_map, start_forkserver\n"
        "if __name__ == '__main__':\n"
        "    if sys.argv[1] == 'early':\n"
        "        start_forkserver(['wave'])\n"
        "    import probe\n"
        "    print(list(parallel_map(probe.loaded, ['wave', 'wave'], workers=2)))\n")
    root = Path(__file__).resolve().parents[2]
    env = {"PYTHONPATH": f"{tmp_path}:{root}", "PATH": "/usr/bin:/bin"}
    got = {how: subprocess.run([sys.executable, str(driver), how], capture_output=True,
                               text=True, env=env, timeout=120, check=True).stdout.strip()
           for how in ("early", "late")}
    assert got == {"early": "[True, True]", "late": "[False, False]"}
