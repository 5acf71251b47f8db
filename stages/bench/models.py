"""Forecaster benchmarks: latency of one roll-out step, batch 1, CPU (target p99 <= 1 ms)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch

from stages.core.schema import write_json
from stages.models.latency import N_FEATURES, step_latency_ms
from stages.models.registry import build_forecaster, config_dict, model_config

BENCH_MODELS = ("var", "stable_var", "gru", "lstm", "transformer")


def bench_forecasters(params: str | Path = "params.yaml", repeats: int = 2000) -> dict[str, Any]:
    """Return step latency of every trained forecaster family at its params.yaml config."""
    from stages.pipeline.train import load_train_params

    tp = load_train_params(params)
    out: dict[str, Any] = {}
    for name in BENCH_MODELS:
        cfg = model_config(name, tp.models, str(params))
        torch.manual_seed(0)
        model = build_forecaster(name, config_dict(cfg), N_FEATURES)
        out[name] = {**step_latency_ms(model, repeats=repeats), "target_p99_ms": 1.0}
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and write them as JSON."""
    parser = argparse.ArgumentParser(prog="python -m stages.bench.models", description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("-o", "--out", default="reports/bench_models.json")
    args = parser.parse_args(argv)
    res = bench_forecasters(args.params, args.repeats)
    write_json(res, args.out)
    for name, r in res.items():
        print(f"{name}: p50 {r['p50']:.3f} ms, p99 {r['p99']:.3f} ms", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def bench_latency(work: Path) -> dict[str, Any]:
    """`make bench` entry: latency of the forecasters configured in params.yaml (work unused)."""
    del work
    return bench_forecasters()
