"""Latency of one forecaster roll-out step: batch 1, CPU, one thread (evaluate and make bench)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from stages.models.forecast import Forecaster

N_FEATURES = 24  # the Shadow Hand's joint angles


@torch.inference_mode()
def step_latency_ms(model: Forecaster, *, repeats: int = 2000, warmup: int = 200,
                    history: int = 10, seed: int = 0) -> dict[str, float]:
    """Time model.step on one joint vector (batch 1, CPU, one thread); return p50/p99/mean in ms.

    The state comes from consuming `history` random steps, as after a second of stream at 10 fps.
    """
    model = model.cpu().eval()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(seed)
        seq = torch.rand(history, N_FEATURES, generator=gen) * 0.2
        pred, state = model.start(seq)
        y, st = pred[-1:], _last(state)
        times = np.empty(repeats)
        for i in range(warmup + repeats):
            t0 = time.perf_counter()
            y, st = model.step(y, st)
            if i >= warmup:
                times[i - warmup] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    ms = times * 1e3
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)),
            "mean": float(ms.mean())}


def _last(state: Any) -> Any:
    """Keep the state of the newest origin only (batch 1)."""
    if isinstance(state, tuple):
        return tuple(s[:, -1:].contiguous() for s in state)
    return state[-1:].contiguous()
