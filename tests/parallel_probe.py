"""Work for the nested-pool tests of stages.core.parallel, at module level for the workers."""

from __future__ import annotations

import os
import time

from stages.core.parallel import parallel_map

NAP_S = 0.25


def nap(item: tuple[str, int]) -> tuple[str, int, int, float, float]:
    """Sleep NAP_S; return (outer, inner, pid, start, end) in wall-clock seconds."""
    start = time.time()
    time.sleep(NAP_S)
    return (*item, os.getpid(), start, time.time())


def recording(job: tuple[str, int]) -> list[tuple[str, int, int, float, float]]:
    """One 'recording': `n` chunks over its own pool of 2 frame workers."""
    name, n = job
    return list(parallel_map(nap, [(name, i) for i in range(n)], workers=2))
