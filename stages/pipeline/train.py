"""Train one model of the matrix (`python -m stages.pipeline.train --model NAME`)."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stages.core.parallel import start_forkserver

if __name__ == "__main__":  # the training workers' imports (torch) run beside this process's
    start_forkserver(["stages.models.motion", "stages.models.reach"])

from stages.core.params import at_least, choice, load_section
from stages.core.perf import PERF_DIR, write_perf
from stages.core.schema import read_json, read_parquet, write_json, write_table
from stages.models import motion as M
from stages.models.loop import resolve_device, save_checkpoint, setup_torch
from stages.models.reach import stable_seed
from stages.models.reach_run import ReachTrainParams, train_reach
from stages.models.registry import build_forecaster, config_dict, model_config, spec


@dataclass(frozen=True)
class TrainParams:
    """params.yaml `train`: shared settings and one subsection per model (train.models.<name>)."""

    seed: int = at_least(0, default=0)
    device: str = choice("auto", "cpu", "cuda")  # auto: cuda when present, else cpu
    threads: int = at_least(1, default=1)  # torch CPU threads; same count, same weights
    reach: ReachTrainParams = field(default_factory=ReachTrainParams)
    motion: M.MotionTrainParams = field(default_factory=M.MotionTrainParams)
    models: dict[str, Any] = field(default_factory=dict)


def load_train_params(path: str | Path) -> TrainParams:
    """Load and check params.yaml `train`."""
    return load_section(TrainParams, "train", path)


def train_model(name: str, tp: TrainParams, datasets: Path, models_dir: Path,
                where: str = "params.yaml", perf_dir: Path | None = None, group: int = 0) -> Path:
    """Train model `name` on datasets/*, write models_dir/name/ and return that folder.

    `group` > 0: a forecaster's settings train `group` to a stack (0: the family's default,
    stages.models.motion); only float rounding depends on it (stages.tools.stack_spread).

    The training time goes to perf_dir/<name>.train.json (None: nowhere), not to the model folder,
    so the same data and params give the same bytes in models_dir/name/.
    """
    t0 = time.perf_counter()
    s = spec(name)
    cfg = model_config(name, tp.models, where)
    setup_torch(tp.threads, tp.device)
    device = resolve_device(tp.device)
    out = models_dir / name
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    splits = read_json(datasets / "splits.json")
    meta = {"model": name, "family": s.family, "problem": s.problem, "config": config_dict(cfg),
            "seed": tp.seed, "device": str(device)}
    seconds: dict[str, float] = {}  # motion: fit time of the stack each setting trained in
    if s.problem == "reach":
        df = read_parquet(datasets / "reach.parquet")
        traj_cfg = traj_preds = None
        if s.inputs in ("fusion", "fusion_oof"):
            traj_preds = read_parquet(models_dir / "traj_mlp" / "predictions.parquet")
            traj_cfg = model_config("traj_mlp", tp.models, where)
        res = train_reach(name, df, splits, tp.reach, cfg, seed=stable_seed(tp.seed, name),
                          device=device, traj_cfg=traj_cfg, traj_preds=traj_preds)
        for tag, mlp in res.models.items():
            save_checkpoint(out / f"{tag}.pt", "mlp", config_dict(cfg), mlp,
                            {"n_in": res.n_in, "inputs": s.inputs, "tag": tag,
                             "anchor": mlp.anchor, "center": mlp.center})
        write_table(res.predictions, "reach_predictions", out / "predictions.parquet")
        meta["reach"] = config_dict(tp.reach)
        history = res.history
    else:
        df = read_parquet(datasets / "hand_motion.parquet")
        history = {}
        sts = M.settings(splits, tp.motion.protocols)
        states: list[Any] = [None] * len(sts)
        if s.torch:
            jobs = [(M.sequences(df, st.train), M.sequences(df, st.val),
                     stable_seed(tp.seed, name, st.tag), f"{name}:{st.tag}") for st in sts]
            results = M.train_settings(s.family, cfg, jobs, device=device,
                                       workers=tp.motion.workers, group=group)
            for i, (st, (state, h)) in enumerate(zip(sts, results, strict=True)):
                states[i] = state
                history[st.tag] = {"train": [float(f"{v[0]:.6g}") for v in h.train],
                                   "val": [float(f"{v[0]:.6g}") for v in h.val],
                                   "best_epoch": h.best_epoch, "epochs_run": h.epochs_run,
                                   # next-step pairs across a glove gap, left out of the loss
                                   "masked_pairs": M.masked_windows(df, st.train, 1, 0)}
                seconds[st.tag] = round(h.seconds, 3)
        for st, state in zip(sts, states, strict=True):
            model = build_forecaster(s.family, config_dict(cfg), len(M.JOINTS))
            if state is not None:
                model.load_state_dict(state)
            save_checkpoint(out / f"{st.tag}.pt", s.family, config_dict(cfg), model,
                            {"n_features": len(M.JOINTS), "setting": st.tag})
        meta["motion"] = config_dict(tp.motion)
    write_json(meta, out / "config.json")
    if history:
        write_json(history, out / "history.json")
    if perf_dir is not None:
        perf: dict[str, Any] = {"model": name, "device": str(device),
                                "train_wall_s": round(time.perf_counter() - t0, 3)}
        if seconds:
            perf["fit_s"] = seconds
        write_perf(perf, perf_dir / f"{name}.train.json")
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the train stage's arguments."""
    parser.add_argument("--model", required=True, help="model name (stages.models.registry)")
    parser.add_argument("--datasets", default="data/datasets", help="folder of the datasets")
    parser.add_argument("--models-dir", default="data/models", help="output root")
    parser.add_argument("--perf-dir", default=str(PERF_DIR),
                        help="where the training time goes (untracked; '' for nowhere)")


def run(args: argparse.Namespace) -> int:
    """Train the model named in args."""
    tp = load_train_params(args.params)
    perf = Path(args.perf_dir) if args.perf_dir else None
    out = train_model(args.model, tp, Path(args.datasets), Path(args.models_dir), args.params, perf)
    print(f"train {args.model}: wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run as `python -m stages.pipeline.train`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.train", argv)


if __name__ == "__main__":
    raise SystemExit(main())
