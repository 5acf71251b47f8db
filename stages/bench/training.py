"""Training benchmarks: one member alone against its stack (reach MLPs, forecasters), fit times.

Runs on data/datasets when it exists (the default sample), else on a contract-shaped stand-in of
the same size made by tests/models/model_data.py (5 participants, 330 reaches, 10 fractions).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stages.core.schema import write_json

# the DVC matrix's order: fusion models read traj_mlp's predictions
TRAIN_ORDER = ("gaze_mlp", "traj_mlp", "fusion_mlp", "fusion_mlp_oof", "last_point", "min_jerk",
               "zero_velocity", "constant_velocity", "var", "stable_var", "gru", "lstm",
               "transformer")


def datasets_for(work: Path) -> tuple[Path, str]:
    """Return data/datasets if it exists, else a stand-in written under work (and which)."""
    real = Path("data/datasets")
    if (real / "reach.parquet").exists() and (real / "splits.json").exists():
        return real, "data/datasets (default sample)"
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "models"))
    from model_data import make_motion, make_reach, write_datasets

    d = write_datasets(work, make_reach(n_participants=5, trials=66, n_points=20),
                       make_motion(n_participants=5, poses=5, reps=5, steps=40))
    return d, "tests/models/model_data.py stand-in (5 participants x 66 reaches, 10 fractions)"


def _members(datasets: Path, model: str) -> tuple[list[np.ndarray], list[np.ndarray], int, bool]:
    """Return the training inputs and labels of every member of a reach model, with its anchor."""
    import polars as pl

    from stages.models import reach as R
    from stages.models.reach_run import anchor_of

    df = pl.read_parquet(datasets / "reach.parquet")
    mems = R.members(df, json.loads((datasets / "splits.json").read_text()), ("seed", "lpo"))
    if model == "traj_mlp":
        xs = [R.traj_features(m.train) for m in mems]
        anchor, center = anchor_of("traj", xs[0].shape[1])
    else:  # fusion-shaped: gaze and a 3-vector (here the last observed point) per row
        xs = [np.hstack([R.gaze_features(m.train, "onset"), R.traj_features(m.train)[:, -3:]])
              for m in mems]
        anchor, center = anchor_of("fusion", 6)
    return xs, [R.labels(m.train) for m in mems], anchor, center


def step_times(datasets: Path, model: str, *, epochs: int = 20, stack: int = 30,
               repeats: int = 3) -> dict[str, Any]:
    """Time a full-batch step of one member alone and of a stack of `stack`, in the same run.

    A stack of 30 is one worker's share of the 60 members (two workers). The median of
    `repeats` runs; per member-step figures divide by the members in the stack.
    """
    from stages.models.reach import fit_mlps
    from stages.models.registry import model_config
    from stages.pipeline.train import load_train_params

    torch.set_num_threads(1)
    cfg = dataclasses.replace(model_config(model, load_train_params("params.yaml").models,
                                           "params.yaml"), epochs=epochs)
    xs, ys, anchor, center = _members(datasets, model)
    stack = min(stack, len(xs))
    fit_mlps(xs[:1], ys[:1], dataclasses.replace(cfg, epochs=2), seed=0, device=torch.device("cpu"),
             label=model, progress_s=0, anchor=anchor, center=center)  # warm-up: first-use costs
    wall: dict[int, list[float]] = {1: [], stack: []}
    cpu: dict[int, list[float]] = {1: [], stack: []}  # this process's CPU time: robust to load
    for _ in range(repeats):
        for k in (1, stack):
            t0, c0 = time.perf_counter(), time.process_time()
            fit_mlps(xs[:k], ys[:k], cfg, seed=0, device=torch.device("cpu"), label=model,
                     progress_s=0, anchor=anchor, center=center)
            wall[k].append((time.perf_counter() - t0) / epochs * 1e3)
            cpu[k].append((time.process_time() - c0) / epochs * 1e3)
    out: dict[str, Any] = {"stack_members": stack, "epochs_timed": epochs, "repeats": repeats}
    for kind, runs in (("", wall), ("cpu_", cpu)):
        solo, many = float(np.median(runs[1])), float(np.median(runs[stack]))
        out |= {f"solo_step_{kind}ms": round(solo, 3), f"stack_step_{kind}ms": round(many, 3),
                f"stack_step_per_member_{kind}ms": round(many / stack, 3),
                f"per_member_speedup{'_cpu' if kind else ''}": round(solo * stack / many, 2)}
    return out


FORECASTERS = ("var", "stable_var", "gru", "lstm", "transformer")


def forecaster_step_times(datasets: Path, family: str, *, epochs: int = 3) -> dict[str, Any]:
    """Time the motion settings of one forecaster trained each alone and all in one stack.

    Same run, one process, one thread: `alone` is the sum over the settings trained one a stack,
    `stacked` all of them in one stack; per step, the largest setting alone against the stack
    (a stack steps as often as its largest member). Epoch figures are per epoch of every setting.
    """
    import polars as pl

    from stages.models import motion as M
    from stages.models.reach import stable_seed
    from stages.models.registry import model_config
    from stages.pipeline.train import load_train_params

    torch.set_num_threads(1)
    tp = load_train_params("params.yaml")
    cfg = dataclasses.replace(model_config(family, tp.models, "params.yaml"), epochs=epochs,
                              patience=0)
    df = pl.read_parquet(datasets / "hand_motion.parquet")
    sts = M.settings(json.loads((datasets / "splits.json").read_text()), tp.motion.protocols)
    jobs = [(M.sequences(df, st.train), M.sequences(df, st.val), stable_seed(0, family, st.tag),
             st.tag) for st in sts]
    cpu = torch.device("cpu")

    def timed(group: int, which: list[int]) -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        M.train_settings(family, cfg, [jobs[i] for i in which], device=cpu, workers=1,
                         group=group)
        return time.perf_counter() - t0, time.process_time() - c0

    big = max(range(len(jobs)), key=lambda i: len(jobs[i][0]))
    steps = -(-len(jobs[big][0]) // cfg.batch_size) if cfg.batch_size > 0 else 1
    timed(1, [big])  # warm-up: first-use costs
    alone = [timed(1, [i]) for i in range(len(jobs))]
    stacked = timed(len(jobs), list(range(len(jobs))))
    wall_alone = sum(a[0] for a in alone)
    out: dict[str, Any] = {
        "settings": len(jobs), "epochs_timed": epochs, "largest_setting_steps": steps,
        "solo_step_ms": round(alone[big][0] / (epochs * steps) * 1e3, 3),
        "stack_step_ms": round(stacked[0] / (epochs * steps) * 1e3, 3),
        "epoch_alone_ms": round(wall_alone / epochs * 1e3, 2),
        "epoch_stacked_ms": round(stacked[0] / epochs * 1e3, 2),
        "epoch_alone_cpu_ms": round(sum(a[1] for a in alone) / epochs * 1e3, 2),
        "epoch_stacked_cpu_ms": round(stacked[1] / epochs * 1e3, 2),
        "stacked_speedup": round(wall_alone / stacked[0], 2),
        "trains_as": (f"stacks of {M.GROUP[family]}" if family in M.GROUP
                      else "stacks balanced by cost, one per worker"),
    }
    if family not in M.GROUP:  # the stacks of 2 workers: by cost against round-robin
        balanced = M.stack_groups(jobs, 2, batch_size=cfg.batch_size)
        by_size = sorted(range(len(jobs)), key=lambda i: (-len(jobs[i][0]), i))
        round_robin = [by_size[k::2] for k in range(2)]
        plans = {"balanced": balanced, "round_robin": round_robin}
        best = {(k, i): float("inf") for k, gs in plans.items() for i in range(len(gs))}
        for _ in range(3):  # interleaved rounds, each stack's shortest (load hits all alike)
            for (k, i) in best:
                best[k, i] = min(best[k, i], timed(len(plans[k][i]), plans[k][i])[0])
        # each stack on its own core: the slower one is the wall time of 2 workers
        slowest = {k: max(best[k, i] for i in range(len(gs))) / epochs * 1e3
                   for k, gs in plans.items()}
        out.update({"stacks_balanced": balanced, "stacks_round_robin": round_robin,
                    "slowest_stack_epoch_ms_balanced": round(slowest["balanced"], 2),
                    "slowest_stack_epoch_ms_round_robin": round(slowest["round_robin"], 2),
                    "balanced_over_round_robin": round(slowest["balanced"]
                                                       / slowest["round_robin"], 3)})
    return out


def train_times(datasets: Path, out: Path, *, epochs_scale: float = 1.0) -> dict[str, Any]:
    """Train every model of the matrix as `python -m stages.pipeline.train` does; seconds each.

    epochs_scale < 1 trains each model for that share of its epochs (a quick look, not the target).
    """
    from stages.pipeline.train import load_train_params, train_model

    tp = load_train_params("params.yaml")
    if epochs_scale != 1.0:
        models = {k: {**v, "epochs": max(1, round(v["epochs"] * epochs_scale))}
                  if isinstance(v, dict) and "epochs" in v else v for k, v in tp.models.items()}
        tp = dataclasses.replace(tp, models=models)
    seconds: dict[str, float] = {}
    for name in TRAIN_ORDER:
        t0 = time.perf_counter()
        train_model(name, tp, datasets, out, perf_dir=None)
        seconds[name] = round(time.perf_counter() - t0, 2)
        print(f"bench_training: {name} {seconds[name]:.1f} s", file=sys.stderr, flush=True)
    return {"train_s": seconds, "train_total_s": round(sum(seconds.values()), 2),
            "epochs_scale": epochs_scale, "target_total_s": 180.0,
            "target_met": epochs_scale == 1.0 and sum(seconds.values()) <= 180.0}


def bench_training(work: Path, *, epochs_scale: float = 1.0) -> dict[str, Any]:
    """`make bench` entry: per-step solo vs stacked, then every model's training time."""
    datasets, which = datasets_for(work)
    res: dict[str, Any] = {"data": which, "load_avg_1min_start": round(os.getloadavg()[0], 2)}
    for model in ("traj_mlp", "fusion_mlp"):
        res[f"step_{model}"] = step_times(datasets, model)
        print(f"bench_training: {model} step {res[f'step_{model}']}", file=sys.stderr, flush=True)
    for family in FORECASTERS:
        res[f"step_{family}"] = forecaster_step_times(datasets, family)
        print(f"bench_training: {family} step {res[f'step_{family}']}", file=sys.stderr,
              flush=True)
    res.update(train_times(datasets, work / "models", epochs_scale=epochs_scale))
    res["load_avg_1min_end"] = round(os.getloadavg()[0], 2)  # other work on the machine
    return res


def main(argv: list[str] | None = None) -> int:
    """Run the training benchmark and write it as JSON."""
    ap = argparse.ArgumentParser(prog="python -m stages.bench.training", description=__doc__)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench-training"))
    ap.add_argument("--epochs-scale", type=float, default=1.0)
    ap.add_argument("--steps-only", action="store_true", help="skip training the models")
    ap.add_argument("-o", "--out", default="reports/perf/bench_training.json")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    if args.steps_only:
        datasets, which = datasets_for(args.work)
        res = {"data": which, **{f"step_{m}": step_times(datasets, m)
                                 for m in ("traj_mlp", "fusion_mlp")},
               **{f"step_{f}": forecaster_step_times(datasets, f) for f in FORECASTERS}}
    else:
        res = bench_training(args.work, epochs_scale=args.epochs_scale)
    write_json(res, args.out)
    print(json.dumps(res), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
