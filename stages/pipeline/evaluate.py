"""Evaluate one model (`python -m stages.pipeline.evaluate --model NAME`): metrics and plots."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stages.core.errors import ReachcastError
from stages.core.params import at_least, load_section, param
from stages.core.perf import PERF_DIR, write_perf
from stages.core.schema import read_json, read_parquet, write_json
from stages.models.reach_eval import (
    DIFFICULTY_COLUMNS,
    difficulty_metrics,
    reach_metrics,
    with_difficulty,
)
from stages.models.registry import spec

# torch is imported by evaluate_motion only: a reach model is scored from its predictions table,
# and torch's import is about half of such a stage's time


@dataclass(frozen=True)
class EvalParams:
    """params.yaml `evaluate`."""

    seed: int = at_least(0, default=0)  # bootstrap seed
    bootstrap: int = at_least(1, default=1000)  # resamples
    ci: float = param(0.95, gt=0, lt=1)  # interval level
    horizon: int = at_least(1, default=5)  # roll-out steps (10 fps: 100 .. 500 ms)
    first_origin: int = at_least(0, default=9)  # first forecast origin (index)
    latency_repeats: int = at_least(0, default=2000)  # timed steps -> reports/perf; 0: skip
    fingertips: bool = True  # fingertip error through Shadow Hand forward kinematics
    gap_free_s: float = at_least(0, default=0.07)  # longest marker gap up to this: never lost
    head_turned_deg: float = at_least(0, default=45.0)  # |head yaw at onset| past this: turned


def _fingertips(enabled: bool) -> Any:
    if not enabled:
        return None
    from stages.kinematics.shadow import fingertips

    return fingertips


def _loss_records(history: dict[str, Any], member: str) -> list[dict[str, Any]]:
    h = history.get(member) or {}
    train, val, test = h.get("train", []), h.get("val", []), h.get("test", h.get("monitor", []))
    out = []
    for e, tr in enumerate(train):
        rec: dict[str, Any] = {"epoch": e + 1, "train": tr}
        if e < len(val):
            rec["val"] = val[e]
        if e < len(test):
            rec["test"] = test[e]
        out.append(rec)
    return out


def evaluate_reach(name: str, model_dir: Path, ep: EvalParams, datasets: Path | None = None
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Return the metrics and plots of a reach model from its predictions table.

    With the reach dataset in `datasets`, the test errors are also broken down by the trials'
    difficulty (stages.models.reach_eval.DIFFICULTY) and binned by marker gap length.
    """
    preds = read_parquet(model_dir / "predictions.parquet")
    metrics, plots = reach_metrics(preds, seed=ep.seed, n_boot=ep.bootstrap, level=ep.ci)
    reach_path = datasets / "reach.parquet" if datasets is not None else None
    if reach_path is not None and reach_path.exists():
        reach = read_parquet(reach_path)
        if set(DIFFICULTY_COLUMNS) <= set(reach.columns):
            joined = with_difficulty(preds, reach, gap_free_s=ep.gap_free_s,
                                     head_turned_deg=ep.head_turned_deg)
            groups, curve = difficulty_metrics(joined, seed=ep.seed, n_boot=ep.bootstrap,
                                               level=ep.ci)
            for protocol, entry in groups.items():
                metrics["protocols"].setdefault(protocol, {})["difficulty"] = entry["fractions"]
            plots["error_vs_gap.json"] = curve
    hist_path = model_dir / "history.json"
    if hist_path.exists():
        history = read_json(hist_path)
        member = next((k for k in ("seed/seed/f100", "seed/seed/gaze") if k in history), None)
        if member:
            plots["loss.json"] = _loss_records(history, member)
    return metrics, plots


def evaluate_motion(name: str, model_dir: Path, datasets: Path, ep: EvalParams,
                    perf_dir: Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Return the metrics and plots of a forecaster from its checkpoints and the test splits.

    The step latency (wall clock) goes to perf_dir/<name>.latency.json, never into the metrics.
    """
    from stages.models import motion as M
    from stages.models.latency import step_latency_ms
    from stages.models.loop import load_checkpoint, setup_torch
    from stages.models.motion_eval import example_records, setting_metrics
    from stages.models.registry import build_forecaster

    setup_torch(1)

    df = read_parquet(datasets / "hand_motion.parquet")
    splits = read_json(datasets / "splits.json")
    mean, std = M.load_norm(datasets / "hand_motion.norm.json")
    config = read_json(model_dir / "config.json")
    tips = _fingertips(ep.fingertips)
    protocols: dict[str, Any] = {}
    rho: dict[str, float] = {}
    curve: list[dict[str, Any]] = []
    joints: list[dict[str, Any]] = []
    model = None
    example: list[dict[str, Any]] = []
    hist_path = model_dir / "history.json"
    history = read_json(hist_path) if hist_path.exists() else {}
    for st in M.settings(splits, tuple(config["motion"]["protocols"])):
        ck = load_checkpoint(model_dir / f"{st.tag}.pt")
        model = build_forecaster(ck["family"], ck["config"], ck["extra"]["n_features"])
        model.load_state_dict(ck["state_dict"])
        model.eval()
        test = M.sequences(df, st.test)
        entry, c, j = setting_metrics(model, st, test, horizon=ep.horizon,
                                      first_origin=ep.first_origin, mean=mean, std=std,
                                      fingertips=tips)
        # forecast windows across a glove gap: not scored (their pieces are scored apart)
        entry["masked_windows"] = M.masked_windows(df, st.test, ep.horizon, ep.first_origin)
        val = (history.get(st.tag) or {}).get("val") or []
        if val:
            entry["val_l1_best"] = float(min(val))  # what the report's search selects on
        protocols.setdefault(st.protocol, {"settings": {}})["settings"][st.name] = entry
        if "spectral_radius" in entry:
            rho[st.name if st.protocol == "seed" else st.tag] = entry["spectral_radius"]
        curve += c
        joints += j
        if test:
            example = example_records(model, test[0], horizon=ep.horizon,
                                      first_origin=ep.first_origin, mean=mean, std=std)
    metrics: dict[str, Any] = {"problem": "forecast", "protocols": protocols}
    if rho:
        metrics["spectral_radius"] = rho
    if model is not None and ep.latency_repeats > 0 and perf_dir is not None:
        lat = step_latency_ms(model, repeats=ep.latency_repeats)
        write_perf({"model": name, "latency_ms": lat, "repeats": ep.latency_repeats},
                   perf_dir / f"{name}.latency.json")
    plots: dict[str, Any] = {"mae_vs_horizon.json": curve, "mae_per_joint.json": joints,
                             "forecast_example.json": example}
    last = next(reversed(history), None) if history else None
    if last:
        plots["loss.json"] = _loss_records(history, last)
    return metrics, plots


def evaluate_model(name: str, ep: EvalParams, datasets: Path, models_dir: Path,
                   metrics_dir: Path, plots_dir: Path, perf_dir: Path | None = None) -> Path:
    """Evaluate model `name`; write metrics_dir/name.json, plots_dir/name/*.json and timings."""
    s = spec(name)
    model_dir = models_dir / name
    if not (model_dir / "config.json").exists():
        raise ReachcastError(f"{model_dir}: no trained model (run train --model {name} first)")
    if s.problem == "reach":
        metrics, plots = evaluate_reach(name, model_dir, ep, datasets)
    else:
        metrics, plots = evaluate_motion(name, model_dir, datasets, ep, perf_dir)
    metrics = {"model": name, "baseline": not s.torch, **metrics}
    out = write_json(metrics, metrics_dir / f"{name}.json")
    pdir = plots_dir / name
    pdir.mkdir(parents=True, exist_ok=True)
    for old in pdir.glob("*.json"):
        if old.name not in plots:
            old.unlink()
    for fname, records in plots.items():
        write_json(records, pdir / fname)
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the evaluate stage's arguments."""
    parser.add_argument("--model", required=True, help="model name (stages.models.registry)")
    parser.add_argument("--datasets", default="data/datasets")
    parser.add_argument("--models-dir", default="data/models")
    parser.add_argument("--metrics-dir", default="reports/metrics")
    parser.add_argument("--plots-dir", default="reports/plots")
    parser.add_argument("--perf-dir", default=str(PERF_DIR),
                        help="where step latencies go (untracked; '' for nowhere)")


def run(args: argparse.Namespace) -> int:
    """Evaluate the model named in args."""
    ep = load_section(EvalParams, "evaluate", args.params)
    out = evaluate_model(args.model, ep, Path(args.datasets), Path(args.models_dir),
                         Path(args.metrics_dir), Path(args.plots_dir),
                         Path(args.perf_dir) if args.perf_dir else None)
    print(f"evaluate {args.model}: wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run as `python -m stages.pipeline.evaluate`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.evaluate", argv)


if __name__ == "__main__":
    raise SystemExit(main())
