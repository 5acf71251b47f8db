"""Hand-motion forecasting: sequences per repetition, training per setting, roll-outs."""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from stages.core.errors import ReachcastError
from stages.core.parallel import parallel_map
from stages.core.params import at_least, param
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.models.forecast import Forecaster, next_step_l1, pad_sequences, rollout
from stages.models.loop import FitSpec, History, fit

JOINTS: tuple[str, ...] = SHADOW_JOINTS  # the 24 Shadow joints, report Table 2 order


@dataclass(frozen=True)
class MotionParams:
    """params.yaml train.motion: which split protocols to train (seed: the report's 5 settings)."""

    protocols: tuple[str, ...] = param(("seed",), choices=("seed", "lpo"))
    workers: int = at_least(0, default=2)  # processes the settings are trained in on CPU


@dataclass(frozen=True)
class Setting:
    """One data setting of a protocol: poses 1..k at 60/20/20, or one participant left out."""

    protocol: str
    name: str
    train: list[str]
    val: list[str]
    test: list[str]

    @property
    def tag(self) -> str:
        """Return 'protocol/name', the setting's path under data/models/<model>/."""
        return f"{self.protocol}/{self.name}"


def settings(splits: dict[str, Any], protocols: tuple[str, ...]) -> list[Setting]:
    """Return the motion settings of splits.json for the given protocols, in file order."""
    out = []
    for p in protocols:
        folds = splits.get("motion", {}).get(p)
        if not folds:
            raise ReachcastError(f"splits.json: no motion folds for protocol '{p}'")
        out += [Setting(p, f["name"], f["train"], f.get("val", []), f["test"]) for f in folds]
    return out


def load_norm(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read hand_motion.norm.json; return mean and std (24,) so that degrees = value*std + mean."""
    try:
        norm = json.loads(Path(path).read_text())
        mean = np.array([float(norm["mean"][j]) for j in JOINTS])
        std = np.array([float(norm["std"][j]) for j in JOINTS])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReachcastError(f"{path}: not a usable normalization file ({err})") from err
    return mean, std


def sequences(df: pl.DataFrame, keys: list[str]) -> list[np.ndarray]:
    """Return one (T, 24) normalized array per key '{session}/{pose}/{repetition}', keys sorted."""
    df = df.with_columns(key=pl.col("session") + "/" + pl.col("pose").cast(pl.String) + "/"
                         + pl.col("repetition").cast(pl.String))
    wanted = sorted(set(keys))
    parts = df.filter(pl.col("key").is_in(wanted)).sort("key", "step").partition_by(
        "key", as_dict=True, maintain_order=True)
    missing = [k for k in wanted if (k,) not in parts]
    if missing:
        raise ReachcastError(f"hand_motion.parquet lacks {len(missing)} split key(s), e.g. "
                             f"{missing[0]}")
    return [parts[(k,)].select(JOINTS).to_numpy().astype(np.float32) for k in wanted]


def train_forecaster(model: Forecaster, cfg: Any, train: list[np.ndarray], val: list[np.ndarray],
                     *, seed: int, device: torch.device, label: str,
                     progress_s: float = 30.0) -> History:
    """Fit `model` in place: next-step L1 (report eq. 3), Adam, cfg.batch_size sequences a step."""
    x, m = pad_sequences(train)
    x, m = x.to(device), m.to(device)
    model.to(device)

    def loss_fn(mod: torch.nn.Module, idx: torch.Tensor) -> torch.Tensor:
        idx = idx.to(device)
        return next_step_l1(mod, x[idx], m[idx])  # type: ignore[arg-type]

    val_fn = None
    if val:
        vx, vm = pad_sequences(val)
        vx, vm = vx.to(device), vm.to(device)
        val_fn = lambda mod: next_step_l1(mod, vx, vm)  # noqa: E731
    spec = FitSpec(cfg.epochs, cfg.lr, cfg.batch_size, cfg.patience)
    hist = fit(model, len(train), loss_fn, spec, seed=seed, val_fn=val_fn, label=label,
               progress_s=progress_s)
    model.cpu()
    return hist


def forecast(model: Forecaster, seqs: list[np.ndarray], horizon: int, first_origin: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Roll `model` out from every origin of every sequence; return preds, truths (n, H, F)."""
    preds, truths = [], []
    for s in seqs:
        p, t = rollout(model, torch.as_tensor(s), horizon, first_origin)
        preds.append(p.double().numpy())
        truths.append(t.double().numpy())
    return np.concatenate(preds), np.concatenate(truths)


def _fit_job(job: tuple[Any, ...]) -> tuple[dict[str, torch.Tensor], History]:
    """Build and train one setting's forecaster (runs in a worker process when workers > 1)."""
    from stages.models.registry import build_forecaster, config_dict

    family, cfg, train, val, seed, device_name, label = job
    if mp.parent_process() is not None:  # a CPU worker process: set it up as setup_torch does
        torch.use_deterministic_algorithms(True)
        torch.set_num_threads(1)
    torch.manual_seed(seed)
    model = build_forecaster(family, config_dict(cfg), len(JOINTS))
    hist = train_forecaster(model, cfg, train, val, seed=seed, device=torch.device(device_name),
                            label=label)
    return model.state_dict(), hist


def train_settings(family: str, cfg: Any, jobs: list[tuple[list[np.ndarray], list[np.ndarray],
                                                            int, str]], *, device: torch.device,
                   workers: int) -> list[tuple[dict[str, torch.Tensor], History]]:
    """Train one forecaster per (train, val, seed, label) job, over `workers` processes on CPU."""
    full = [(family, cfg, tr, va, seed, str(device), label) for tr, va, seed, label in jobs]
    n = max(1, min(workers if device.type == "cpu" else 1, len(full)))
    if n == 1:
        return [_fit_job(j) for j in full]
    # the longest settings first, so two workers finish together
    order = sorted(range(len(full)), key=lambda i: -sum(len(s) for s in full[i][2]))
    done = dict(zip(order, parallel_map(_fit_job, [full[i] for i in order], workers=n),
                    strict=True))
    return [done[i] for i in range(len(full))]
