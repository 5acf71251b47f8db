"""Benchmarks: UR5 FK labelling beside a vectorised numpy DH loop; glove parsing beside json.loads.

Both functions take what `stages.bench.run` passes (a work folder, unused) or their own input (a
configuration count, or a list of frames), and return plain dicts of figures measured in this run.
Everything runs in one thread: fk and the DH loop are numpy element-wise and stacked-matmul code.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import orjson

# UR5 DH parameters (metres, rad) of the reference loop; Rz(pi) maps the DH base to base_link.
_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Return tool0 (N, 3) m in base_link from the UR5 DH chain, vectorised over (N, 4, 4)."""
    n = q.shape[0]
    t = np.broadcast_to(np.eye(4), (n, 4, 4))
    for i in range(6):
        c, s = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = np.cos(_ALPHA[i]), np.sin(_ALPHA[i])
        m = np.zeros((n, 4, 4))
        m[:, 0, 0], m[:, 0, 1], m[:, 0, 2], m[:, 0, 3] = c, -s * ca, s * sa, _A[i] * c
        m[:, 1, 0], m[:, 1, 1], m[:, 1, 2], m[:, 1, 3] = s, c * ca, -c * sa, _A[i] * s
        m[:, 2, 1], m[:, 2, 2], m[:, 2, 3], m[:, 3, 3] = sa, ca, _D[i], 1.0
        t = t @ m
    p = t[:, :3, 3]
    return np.stack([-p[:, 0], -p[:, 1], p[:, 2]], axis=1)


def _best(fns: Sequence[Callable[[], Any]], repeats: int) -> list[float]:
    """Return each function's shortest wall time (s) over `repeats` interleaved rounds."""
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):  # interleaved, so load from other processes hits both alike
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return [float(b) for b in best]


def bench_fk(arg: Path | int | None = None, *, repeats: int = 3) -> dict[str, Any]:
    """Return configs/s of ur5.fk and of the numpy DH loop over the same configurations."""
    from stages.kinematics import ur5
    from stages.pipeline.ee_labels import EeParams, ee_table

    n = arg if isinstance(arg, int) else 1_000_000
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (n, 6))
    times = np.arange(n, dtype=np.int64) * 8_000_000  # 125 Hz joint states
    ur5.fk(q[:10])  # build the model outside the timing
    t_fk, t_dh, t_table = _best(
        [lambda: ur5.fk(q), lambda: dh_fk(q), lambda: ee_table(times, q, EeParams())], repeats
    )
    sample = q[: min(n, 200)]
    data = ur5.model().createData()
    pin_ref = np.stack([ur5.fk_pinocchio(x, data) for x in sample])
    (t_pin,) = _best([lambda: [ur5.fk_pinocchio(x, data) for x in sample]], 1)
    return {
        "configs": n,
        "fk_configs_per_s": round(n / t_fk),
        "numpy_dh_configs_per_s": round(n / t_dh),
        "ee_table_configs_per_s": round(n / t_table),  # checks, sort, FK, table: the stage's core
        "ratio_fk_to_numpy_dh": round(t_dh / t_fk, 3),
        "pinocchio_loop_configs_per_s": round(len(sample) / t_pin),
        "max_abs_diff_fk_vs_dh_m": float(np.abs(ur5.fk(q) - dh_fk(q)).max()),
        "max_abs_diff_fk_vs_pinocchio_m": float(np.abs(ur5.fk(sample) - pin_ref).max()),
        "target_configs_per_s": 500_000,
    }


def sample_frames(count: int = 2000, seed: int = 0) -> list[str]:
    """Return `count` glove frames of a smooth random hand motion within Table 2's ranges."""
    from stages.kinematics import rokoko

    lo = np.array([rokoko.SHADOW_RANGES_DEG[j][0] for j in rokoko.SHADOW_JOINTS], dtype=float)
    hi = np.array([rokoko.SHADOW_RANGES_DEG[j][1] for j in rokoko.SHADOW_JOINTS], dtype=float)
    rng = np.random.default_rng(seed)
    t = np.arange(count) / 100.0
    phase = rng.uniform(0, 2 * np.pi, 24)
    freq = rng.uniform(0.2, 1.0, 24)
    angles = lo + (hi - lo) * 0.5 * (1 + np.sin(2 * np.pi * freq * t[:, None] + phase))
    return rokoko.encode_frames(angles, timestamps_s=t)


def bench_glove(arg: Path | Sequence[str] | None = None, *, repeats: int = 5) -> dict[str, Any]:
    """Return frames/s of parse + convert (glove.parse_frames) beside bare json.loads and
    orjson.loads loops (the parser reads frames with orjson, json.loads being the stdlib's)."""
    from stages.pipeline.glove import GloveParams, parse_frames

    given = isinstance(arg, Sequence) and not isinstance(arg, str)
    frames = list(arg) if given else sample_frames()  # type: ignore[arg-type]
    p = GloveParams()

    def bare() -> None:
        for f in frames:  # parse and discard, as parse_frames does with each document
            json.loads(f)

    def bare_orjson() -> None:  # what rokoko.parse_frame reads frames with
        for f in frames:
            orjson.loads(f)

    kept, _, drops = parse_frames(frames, p)
    t_json, t_orjson, t_parse = _best([bare, bare_orjson, lambda: parse_frames(frames, p)],
                                      repeats)
    return {
        "frames": len(frames),
        "frame_bytes_mean": round(float(np.mean([len(f) for f in frames])), 1),
        "parse_convert_frames_per_s": round(len(frames) / t_parse),
        "json_loads_frames_per_s": round(len(frames) / t_json),
        "orjson_loads_frames_per_s": round(len(frames) / t_orjson),
        "ratio_to_json_loads": round(t_json / t_parse, 3),
        "ratio_to_orjson_loads": round(t_orjson / t_parse, 3),
        "frames_kept": len(kept),
        "frames_dropped": int(sum(drops.values())),
        "target_ratio": 0.5,
    }
