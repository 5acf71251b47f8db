"""Train one reach model over every member; return its predictions, member MLPs and histories."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl
import torch

from stages.core.errors import ReachcastError
from stages.core.params import at_least, param
from stages.models import reach as R
from stages.models.loop import History
from stages.models.mlp import MLP, MLPConfig
from stages.models.registry import spec


@dataclass(frozen=True)
class ReachTrainParams:
    """params.yaml train.reach: protocols, gaze features, OOF folds for fusion_mlp_oof, workers."""

    protocols: tuple[str, ...] = param(("seed", "lpo"), choices=("seed", "lpo"))
    gaze: str = param("onset", choices=("onset", "mean"))  # onset: at reach onset; mean: before it
    oof_folds: int = at_least(2, default=2)  # K of the cross-fitted predictions fusion_mlp_oof uses
    workers: int = at_least(0, default=2)  # processes the members are split over on CPU


@dataclass
class ReachResult:
    """What training one reach model produced."""

    predictions: pl.DataFrame  # reach_predictions rows
    models: dict[str, MLP]  # member tag -> MLP (empty for baselines)
    n_in: int
    history: dict[str, Any]


def _hist(h: History, tags: list[str]) -> dict[str, Any]:
    """Return each member's curves, cut at the epoch it stopped (as if it had trained alone)."""
    arr = {k: np.asarray(getattr(h, k)) for k in ("train", "val", "monitor")}
    out: dict[str, Any] = {}
    for i, tag in enumerate(tags):
        ran = h.epochs_each[i] if h.epochs_each else h.epochs_run
        # None: not scored (a member without validation rows)
        out[tag] = {("test" if k == "monitor" else k): [None if np.isnan(v) else float(f"{v:.6g}")
                                                         for v in a[:ran, i]]
                    if a.size else [] for k, a in arr.items()}
    return out


def train_reach(name: str, df: pl.DataFrame, splits: dict[str, Any], rp: ReachTrainParams, cfg: Any,
                *, seed: int, device: torch.device, traj_cfg: MLPConfig | None = None,
                traj_preds: pl.DataFrame | None = None) -> ReachResult:
    """Train (or apply, for baselines) model `name` at every protocol fold and fraction."""
    s = spec(name)
    if rp.gaze not in R.GAZE:
        raise ReachcastError(f"train.reach.gaze must be one of {sorted(R.GAZE)}, got '{rp.gaze}'")
    mems = R.members(df, splits, rp.protocols)
    if not s.torch:
        return ReachResult(_baseline(name, df, mems, cfg), {}, 0, {})
    if s.inputs == "gaze":
        return _train_gaze(name, mems, rp, cfg, seed, device)
    if s.inputs == "traj":
        xs_tr = [R.traj_features(m.train) for m in mems]
        xs_te = [R.traj_features(m.test) for m in mems]
    else:
        if traj_preds is None:
            raise ReachcastError(f"{name} needs data/models/traj_mlp/predictions.parquet")
        aligned = [R.traj_predictions(traj_preds, m) for m in mems]
        first = [a[0] for a in aligned]
        if s.inputs == "fusion_oof":
            if traj_cfg is None:
                raise ReachcastError(f"{name} needs train.models.traj_mlp")
            first = _oof(mems, rp.oof_folds, traj_cfg, seed, device, name, rp.workers)
        xs_tr = [np.hstack([R.gaze_features(m.train, rp.gaze), p]) for m, p in zip(mems, first,
                                                                                  strict=True)]
        xs_te = [np.hstack([R.gaze_features(m.test, rp.gaze), a[1]]) for m, a in zip(mems, aligned,
                                                                                    strict=True)]
    ys_tr = [R.labels(m.train) for m in mems]
    ys_te = [R.labels(m.test) for m in mems]
    anchor, center = anchor_of(s.inputs, xs_tr[0].shape[1])
    mlps, hist = R.fit_mlps(xs_tr, ys_tr, cfg, seed=seed, device=device, label=name,
                            monitor=(xs_te, ys_te), anchor=anchor, center=center,
                            workers=rp.workers)
    p_tr, p_te = R.predict_mlps(mlps, xs_tr), R.predict_mlps(mlps, xs_te)
    preds = pl.concat([R.prediction_rows(m, name, a, b)
                       for m, a, b in zip(mems, p_tr, p_te, strict=True)])
    tags = [m.tag for m in mems]
    return ReachResult(preds, dict(zip(tags, mlps, strict=True)), xs_tr[0].shape[1],
                       _hist(hist, tags))


def _baseline(name: str, df: pl.DataFrame, mems: list[R.Member], cfg: Any) -> pl.DataFrame:
    """Apply a closed-form baseline once per (trial, fraction) row, then lay it out per member."""
    rows = df.select("session", "trial", "fraction", "traj", "t_obs_s")
    pred = R.baseline_predict(name, rows, cfg)
    table = rows.select("session", "trial", "fraction").with_columns(
        **{c: pl.Series(pred[:, i]) for i, c in enumerate(R.PRED)})
    out = []
    for m in mems:
        got = []
        for part in (m.train, m.test):
            j = part.select("session", "trial", "fraction").join(
                table, on=["session", "trial", "fraction"], how="left", maintain_order="left")
            got.append(j.select(R.PRED).to_numpy())
        out.append(R.prediction_rows(m, name, got[0], got[1]))
    return pl.concat(out)


def anchor_of(inputs: str, n_in: int) -> tuple[int, bool]:
    """Return the anchor column and centring a relative MLP uses for its inputs.

    traj: the last observed point, every point re-expressed relative to it (translation
    invariance); fusion: the trajectory MLP's prediction (columns 3..5), inputs unchanged.
    """
    if inputs == "traj":
        return n_in - 3, True
    if inputs in ("fusion", "fusion_oof"):
        return 3, False
    return -1, False


def _train_gaze(name: str, mems: list[R.Member], rp: ReachTrainParams, cfg: MLPConfig, seed: int,
                device: torch.device) -> ReachResult:
    """Fit the gaze MLP once per fold (its input does not depend on the fraction), apply to all."""
    folds: dict[tuple[str, str], R.Member] = {}
    for m in mems:
        folds.setdefault((m.protocol, m.fold), m)
    firsts = list(folds.values())
    xs_tr = [R.gaze_features(m.train, rp.gaze) for m in firsts]
    ys_tr = [R.labels(m.train) for m in firsts]
    xs_te = [R.gaze_features(m.test, rp.gaze) for m in firsts]
    ys_te = [R.labels(m.test) for m in firsts]
    members, hist = R.fit_mlps(xs_tr, ys_tr, cfg, seed=seed, device=device, label=name,
                               monitor=(xs_te, ys_te), workers=rp.workers)
    mlps = {f"{p}/{f}/gaze": mlp for (p, f), mlp in zip(folds, members, strict=True)}
    rows = []
    for m in mems:
        mlp = mlps[f"{m.protocol}/{m.fold}/gaze"]
        with torch.no_grad():
            a, b = (mlp(torch.as_tensor(R.gaze_features(r, rp.gaze), dtype=torch.float32))
                    .double().numpy() for r in (m.train, m.test))
        rows.append(R.prediction_rows(m, name, a, b))
    tags = [f"{p}/{f}/gaze" for p, f in folds]
    return ReachResult(pl.concat(rows), mlps, 3, _hist(hist, tags))


def _oof(mems: list[R.Member], k: int, traj_cfg: MLPConfig, seed: int, device: torch.device,
         name: str, workers: int) -> list[np.ndarray]:
    """Return out-of-fold trajectory-MLP predictions for each member's training rows.

    Each member's training trials are cut into k seeded folds; a trajectory MLP trained on the
    other k-1 predicts each fold, so no training input has seen its own label.
    """
    if k < 2:
        raise ReachcastError(f"train.reach.oof_folds must be >= 2, got {k}")
    xs, ys, where = [], [], []
    ids_all = []
    for i, m in enumerate(mems):
        x, y = R.traj_features(m.train), R.labels(m.train)
        ids = R.oof_folds(len(x), k, R.stable_seed(seed, "oof", m.tag))
        ids_all.append(ids)
        for j in range(k):
            xs.append(x[ids != j])
            ys.append(y[ids != j])
            where.append((i, j))
    anchor, center = anchor_of("traj", xs[0].shape[1])
    mlps, _ = R.fit_mlps(xs, ys, traj_cfg, seed=R.stable_seed(seed, name, "oof"), device=device,
                         label=f"{name}:oof-traj", anchor=anchor, center=center,
                         workers=workers)
    held = [R.traj_features(mems[i].train)[ids_all[i] == j] for i, j in where]
    preds = R.predict_mlps(mlps, held)
    out = [np.zeros((len(m.train), 3)) for m in mems]
    for (i, j), p in zip(where, preds, strict=True):
        out[i][ids_all[i] == j] = p
    return out
