"""Reach end-point models over (protocol, fold, fraction) members: features, fits, predictions."""

from __future__ import annotations

import itertools
import multiprocessing as mp
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl
import torch

from stages.core.errors import ReachcastError
from stages.core.parallel import parallel_map
from stages.models.baselines import MinJerkConfig, last_point, min_jerk
from stages.models.loop import FitSpec, History, setup_torch
from stages.models.mlp import MLP, MLPConfig, StackedMLP
from stages.models.reach_table import LABEL, PRED, stable_seed
from stages.models.stacked import fit_stacked

GAZE = {"onset": ["gaze_roll", "gaze_pitch", "gaze_yaw"],
        "mean": ["gaze_mean_roll", "gaze_mean_pitch", "gaze_mean_yaw"]}


@dataclass(frozen=True)
class Member:
    """One model to fit: a fold of a split protocol at one observed fraction."""

    protocol: str
    fold: str
    fraction: float
    train: pl.DataFrame  # rows of reach.parquet
    test: pl.DataFrame

    @property
    def tag(self) -> str:
        """Return 'protocol/fold/fNNN', the member's path under data/models/<model>/."""
        return f"{self.protocol}/{self.fold}/f{round(self.fraction * 100):03d}"


def with_keys(df: pl.DataFrame) -> pl.DataFrame:
    """Add the split key '{session}/{trial}'."""
    return df.with_columns(key=pl.col("session") + "/" + pl.col("trial").cast(pl.String))


def members(df: pl.DataFrame, splits: dict[str, Any], protocols: tuple[str, ...],
            fractions: list[float] | None = None) -> list[Member]:
    """Return the members for every protocol fold and observed fraction, in a fixed order."""
    df = with_keys(df)
    fracs = sorted(df["fraction"].unique().to_list()) if fractions is None else fractions
    out = []
    for protocol in protocols:
        folds = splits.get("reach", {}).get(protocol)
        if not folds:
            raise ReachcastError(f"splits.json: no reach folds for protocol '{protocol}'")
        for fold in folds:
            train_keys, test_keys = set(fold["train"]), set(fold["test"])
            for f in fracs:
                at = df.filter(pl.col("fraction").round(6) == round(f, 6))
                out.append(Member(protocol, fold["name"], f,
                                  at.filter(pl.col("key").is_in(train_keys)).sort("key"),
                                  at.filter(pl.col("key").is_in(test_keys)).sort("key")))
    return out


def traj_features(rows: pl.DataFrame) -> np.ndarray:
    """Return observed trajectories (n, 3N), metres base_link, point-major."""
    return np.asarray(rows["traj"].to_list(), dtype=np.float64).reshape(len(rows), -1)


def gaze_features(rows: pl.DataFrame, which: str) -> np.ndarray:
    """Return head pose (n, 3) roll, pitch, yaw in degrees, at onset or averaged before it."""
    return rows.select(GAZE[which]).to_numpy().astype(np.float64)


def labels(rows: pl.DataFrame) -> np.ndarray:
    """Return tool0 positions (n, 3), metres base_link."""
    return rows.select(LABEL).to_numpy().astype(np.float64)


def _pad(arrays: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    n_max = max(max(len(a) for a in arrays), 1)
    d = arrays[0].shape[1]
    x = torch.zeros(len(arrays), n_max, d)
    m = torch.zeros(len(arrays), n_max, dtype=torch.bool)
    for i, a in enumerate(arrays):
        x[i, : len(a)] = torch.as_tensor(a, dtype=torch.float32)
        m[i, : len(a)] = True
    return x, m


def _masked_mse(z: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    w = m.unsqueeze(-1).to(z.dtype)
    return ((z - y) ** 2 * w).sum(dim=(1, 2)) / (w.sum(dim=(1, 2)) * z.shape[-1]).clamp_min(1.0)


def fit_mlps(xs: list[np.ndarray], ys: list[np.ndarray], cfg: MLPConfig, *, seed: int,
             device: torch.device, label: str, monitor: tuple[list[np.ndarray], list[np.ndarray]]
             | None = None, progress_s: float = 30.0, anchor: int = -1, center: bool = False,
             workers: int = 1, group: int = 0) -> tuple[list[MLP], History]:
    """Train one MLP per (xs[i], ys[i]) (MSE on standardized labels, Adam); return them.

    Members train together as StackedMLPs of `group` members (0: one stack per worker), over
    `workers` processes on CPU. Member i has its own seed, rows, batches, Adam steps and early
    stop (stages.models.stacked), so its weights do not depend on the grouping or the split.
    `monitor` (inputs, labels) per member is scored every epoch for the loss curves only.
    With cfg.relative, the MLP fits label - x[anchor:anchor+3] (inputs relative to it if center).
    With cfg.val_fraction > 0 a seeded share of each member's rows is held out for early stopping.
    """
    seeds = [stable_seed(seed, "member", i) for i in range(len(xs))]
    n = max(1, min(workers if device.type == "cpu" else 1, len(xs)))
    if group > 0:
        bounds = np.array([*range(0, len(xs), group), len(xs)])
    else:
        bounds = np.linspace(0, len(xs), n + 1).round().astype(int)
    jobs = []
    for a, b in itertools.pairwise(bounds):
        mon = None if monitor is None else (monitor[0][a:b], monitor[1][a:b])
        jobs.append((xs[a:b], ys[a:b], cfg, seeds[a:b], str(device), f"{label}[{a}:{b}]", mon,
                     progress_s, anchor, center))
    results = ([_fit_chunk(j) for j in jobs] if n == 1
               else list(parallel_map(_fit_chunk, jobs, workers=n)))
    mlps = [m for r in results for m in r[0]]
    return mlps, _merge([r[1] for r in results])


def _merge(hists: list[History]) -> History:
    """Join chunk histories along the member axis (a chunk that stopped early repeats its last)."""
    out = History(best_epoch=max(h.best_epoch for h in hists),
                  epochs_run=max(h.epochs_run for h in hists),
                  seconds=sum(h.seconds for h in hists),
                  epochs_each=[e for h in hists for e in h.epochs_each],
                  best_each=[b for h in hists for b in h.best_each])
    for part in ("train", "val", "monitor"):
        rows = [getattr(h, part) for h in hists]
        longest = max(len(r) for r in rows)
        if longest == 0:
            continue
        merged = []
        for e in range(longest):
            merged.append([v for r in rows for v in (r[min(e, len(r) - 1)] if r else [])])
        setattr(out, part, merged)
    return out


def validation_rows(n: int, fraction: float) -> int:
    """Return how many of a member's n training rows are held out for early stopping.

    At least one where the share rounds to none, and never all of them: a member with fewer
    than two rows has no validation (it trains every epoch).
    """
    if fraction <= 0 or n < 2:
        return 0
    return min(max(round(fraction * n), 1), n - 1)


def _fit_chunk(job: tuple[Any, ...]) -> tuple[list[MLP], History]:
    """Train one stack of members (runs in a worker process when workers > 1)."""
    xs, ys, cfg, seeds, device_name, label, monitor, progress_s, anchor, center = job
    if mp.parent_process() is not None:  # a CPU worker process: one thread, deterministic
        setup_torch(1)
    device = torch.device(device_name)
    tr_x, tr_y, va_x, va_y = [], [], [], []
    for x, y, s in zip(xs, ys, seeds, strict=True):
        n_val = validation_rows(len(x), cfg.val_fraction)
        perm = np.random.default_rng(s).permutation(len(x))
        va, tr = np.sort(perm[:n_val]), np.sort(perm[n_val:])
        tr_x.append(x[tr])
        tr_y.append(y[tr])
        va_x.append(x[va])
        va_y.append(y[va])
    x, m = _pad(tr_x)
    y, _ = _pad(tr_y)
    model = StackedMLP(len(xs), x.shape[-1], cfg.hidden, 3, cfg.activation, seeds=seeds,
                       anchor=anchor if cfg.relative else -1, center=center and cfg.relative)
    if cfg.standardize:
        model.set_standardization(x, y, m)
    model.to(device)
    x, y, m = x.to(device), y.to(device), m.to(device)
    hz = model.inputs_z(x)  # (M, n, in): fixed during training, so z-scored once
    yz = (model.targets(x, y) - model.y_mean) / model.y_std
    rows = torch.arange(len(xs), device=device)[:, None]  # (M, 1)

    def loss_fn(idx: torch.Tensor | None, valid: torch.Tensor | None,
                live: torch.Tensor | None = None) -> torch.Tensor:
        # live: the members still training (None: all); only they are computed (compact)
        h, t, w, r = ((hz, yz, m, rows) if live is None else
                      (hz[live], yz[live], m[live], rows[: len(live)]))
        if idx is None or valid is None:  # full batch: every member's own rows
            return _masked_mse(model.net_z(h, live), t, w)
        idx, valid = idx.to(device), valid.to(device)  # (L, b) rows of each member
        return _masked_mse(model.net_z(h[r, idx], live), t[r, idx], valid)

    def scorer(sx: list[np.ndarray], sy: list[np.ndarray], *, empty_nan: bool = False
               ) -> Callable[..., torch.Tensor]:
        px, pm = _pad(sx)
        py, _ = _pad(sy)
        px, py, pm = px.to(device), py.to(device), pm.to(device)
        pyz = (model.targets(px, py) - model.y_mean) / model.y_std
        phz = model.inputs_z(px)

        def score(live: torch.Tensor | None = None) -> torch.Tensor:
            h, t, w = (phz, pyz, pm) if live is None else (phz[live], pyz[live], pm[live])
            loss = _masked_mse(model.net_z(h, live), t, w)
            # validation: a member with no rows to score is NaN, so it never stops early
            return torch.where(w.any(dim=1), loss, torch.nan) if empty_nan else loss

        return score

    val_fn = scorer(va_x, va_y, empty_nan=True) if cfg.val_fraction > 0 else None
    mon_fn = scorer(*monitor) if monitor is not None else None
    spec = FitSpec(cfg.epochs, cfg.lr, cfg.batch_size, cfg.patience)
    hist = fit_stacked(model, [len(a) for a in tr_x], loss_fn, spec, seeds=seeds, val_fn=val_fn,
                       monitor_fn=mon_fn, label=label, progress_s=progress_s, compact=True)
    model.cpu()
    return [model.member(i, cfg.activation) for i in range(len(xs))], hist


@torch.no_grad()
def predict_mlps(mlps: list[MLP], xs: list[np.ndarray]) -> list[np.ndarray]:
    """Return member i's predictions (n_i, 3), metres, for each xs[i]."""
    out = []
    for mlp, x in zip(mlps, xs, strict=True):
        mlp.eval()
        out.append(mlp(torch.as_tensor(x, dtype=torch.float32)).double().numpy())
    return out


def prediction_rows(member: Member, model: str, pred_train: np.ndarray, pred_test: np.ndarray
                    ) -> pl.DataFrame:
    """Return the reach_predictions rows of one member, train then test."""
    parts = []
    for split, rows, pred in (("train", member.train, pred_train),
                              ("test", member.test, pred_test)):
        # a fold without trials (few reaches kept) has no rows; stacked members are padded to
        # at least one row, so a prediction can be longer than its rows but never shorter
        pred = np.asarray(pred, dtype=np.float64).reshape(-1, len(PRED))[: len(rows)]
        lab = labels(rows)
        parts.append(pl.DataFrame({
            "model": [model] * len(rows), "protocol": [member.protocol] * len(rows),
            "fold": [member.fold] * len(rows), "fraction": [member.fraction] * len(rows),
            "session": rows["session"], "trial": rows["trial"],
            "participant": rows["participant"], "split": [split] * len(rows),
            **{c: pred[:, i].astype(np.float64) for i, c in enumerate(PRED)},
            **{c: lab[:, i] for i, c in enumerate(LABEL)},
        }, schema_overrides={"fraction": pl.Float64, "trial": pl.Int64}))
    return pl.concat(parts)


def baseline_predict(name: str, rows: pl.DataFrame, cfg: Any) -> np.ndarray:
    """Return a closed-form baseline's end-points (n, 3), metres."""
    traj = traj_features(rows)
    if name == "last_point":
        return last_point(traj)
    if name == "min_jerk":
        assert isinstance(cfg, MinJerkConfig)
        return min_jerk(traj, rows["t_obs_s"].to_numpy(), cfg)
    raise ReachcastError(f"no reach baseline '{name}'")


def oof_folds(n: int, k: int, seed: int) -> np.ndarray:
    """Return a fold id in 0..k-1 per row (n,), balanced and seeded (rows are distinct trials)."""
    perm = np.random.default_rng(seed).permutation(n)
    ids = np.empty(n, dtype=np.int64)
    ids[perm] = np.arange(n) % k
    return ids


def traj_predictions(preds: pl.DataFrame, member: Member) -> tuple[np.ndarray, np.ndarray]:
    """Return traj_mlp's train and test predictions (n, 3) aligned with the member's rows."""
    out = []
    for split, rows in (("train", member.train), ("test", member.test)):
        sel = preds.filter((pl.col("protocol") == member.protocol) & (pl.col("fold") == member.fold)
                           & (pl.col("fraction").round(6) == round(member.fraction, 6))
                           & (pl.col("split") == split))
        joined = rows.select("session", "trial").join(sel, on=["session", "trial"], how="left",
                                                      maintain_order="left")
        if joined["pred_x"].null_count():
            raise ReachcastError(
                f"traj_mlp predictions lack {joined['pred_x'].null_count()} {split} row(s) of "
                f"{member.tag}; re-run train --model traj_mlp")
        out.append(joined.select(PRED).to_numpy().astype(np.float64))
    return out[0], out[1]
