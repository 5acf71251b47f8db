"""Reach metrics from predictions: thesis eq. 4.1/4.2 per protocol, fraction, participant."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from stages.models.metrics import bootstrap_ci, distances_cm
from stages.models.reach_table import LABEL, PRED, stable_seed


def _fkey(f: float) -> str:
    return f"{f:.1f}"


def _summary(rows: pl.DataFrame, seed: int, n_boot: int, level: float) -> dict[str, Any]:
    d = distances_cm(rows.select(PRED).to_numpy(), rows.select(LABEL).to_numpy())
    if d.size == 0:
        return {"n": 0}
    lo, hi = bootstrap_ci(d, seed=seed, n_boot=n_boot, level=level)
    return {"max_cm": float(d.max()), "mean_cm": float(d.mean()), "mean_cm_ci95": [lo, hi],
            "n": int(d.size)}


def reach_metrics(preds: pl.DataFrame, *, seed: int, n_boot: int, level: float
                  ) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    """Return the metrics dict and plot records of one reach model's predictions.

    Errors pool the rows of every fold of a protocol: each trial is tested once under lpo; train
    rows count once per fold they trained in. The interval is a percentile bootstrap over trials.
    """
    protocols: dict[str, Any] = {}
    curve, per_part = [], []
    for protocol in sorted(preds["protocol"].unique().to_list()):
        pp = preds.filter(pl.col("protocol") == protocol)
        fracs: dict[str, Any] = {}
        for f in sorted(pp["fraction"].unique().to_list()):
            pf = pp.filter(pl.col("fraction") == f)
            entry: dict[str, Any] = {}
            for split in ("train", "test"):
                rows = pf.filter(pl.col("split") == split)
                s = _summary(rows, stable_seed(seed, protocol, f, split), n_boot, level)
                entry[split] = s
                if s["n"]:
                    curve.append({"protocol": protocol, "split": split, "fraction": f,
                                  "mean_cm": s["mean_cm"], "max_cm": s["max_cm"],
                                  "ci_lo": s["mean_cm_ci95"][0], "ci_hi": s["mean_cm_ci95"][1]})
            test = pf.filter(pl.col("split") == "test")
            parts = {}
            for part in sorted(test["participant"].unique().to_list()):
                rows = test.filter(pl.col("participant") == part)
                d = distances_cm(rows.select(PRED).to_numpy(), rows.select(LABEL).to_numpy())
                parts[part] = float(d.mean())
                per_part.append({"protocol": protocol, "fraction": f, "participant": part,
                                 "mean_cm": float(d.mean()), "max_cm": float(d.max()),
                                 "n": int(d.size)})
            entry["test"]["per_participant_mean_cm"] = parts
            fracs[_fkey(f)] = entry
        protocols[protocol] = {"fractions": fracs}
    plots = {"error_vs_fraction.json": curve, "per_participant.json": per_part,
             "endpoints.json": _endpoints(preds)}
    return {"problem": "reach", "protocols": protocols}, plots


def _endpoints(preds: pl.DataFrame) -> list[dict[str, Any]]:
    """Return actual vs predicted end-points (m, base_link) for the seed split, all fractions."""
    sel = preds.filter(pl.col("protocol") == "seed")
    if sel.is_empty():
        sel = preds.filter(pl.col("split") == "test")
    out = sel.select(
        "protocol", "fold", "split", "fraction", "participant", "session", "trial",
        *[pl.col(c).alias(c.replace("label", "actual")) for c in LABEL], *PRED,
    ).sort("protocol", "fold", "fraction", "split", "session", "trial")
    recs = out.to_dicts()
    for r in recs:
        for k, v in r.items():
            if isinstance(v, float):
                r[k] = float(np.round(v, 6))
    return recs


# Difficulty groups of a trial, from the reach dataset's per-trial columns (schemas/reach.yaml).
# They overlap: a trial whose head turned far is also never lost, bridged or lost at the end.
DIFFICULTY = (
    ("never_lost", "never lost"),  # longest marker gap at most gap_free_s, seen at the end
    ("gap_bridged", "gap bridged"),  # a longer gap, bridged; seen at the end
    ("lost_at_end", "lost at the end"),  # no marker near the reach's end
    ("head_turned", "head turned past the limit"),  # |head yaw at onset| > head_turned_deg
)
DIFFICULTY_COLUMNS = ("longest_gap_s", "lost_at_end", "gaze_yaw", "gap_s", "staleness_s")
GAP_BINS_S = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)  # s: left edges of the error-vs-gap bins


def with_difficulty(preds: pl.DataFrame, reach: pl.DataFrame, *, gap_free_s: float,
                    head_turned_deg: float) -> pl.DataFrame:
    """Return the predictions joined to their rows' difficulty (one boolean column per group)."""
    cols = ["session", "trial", "fraction", *DIFFICULTY_COLUMNS]
    d = reach.select(cols).with_columns(
        (~pl.col("lost_at_end") & (pl.col("longest_gap_s") <= gap_free_s)).alias("never_lost"),
        (~pl.col("lost_at_end") & (pl.col("longest_gap_s") > gap_free_s)).alias("gap_bridged"),
        (pl.col("gaze_yaw").abs() > head_turned_deg).alias("head_turned"),
    )
    return preds.join(d, on=["session", "trial", "fraction"], how="left")


def difficulty_metrics(preds: pl.DataFrame, *, seed: int, n_boot: int, level: float
                       ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Return test errors per protocol, fraction and difficulty group, and error vs gap length.

    `preds` comes from with_difficulty. The gap records bin the test rows by their trial's
    longest marker gap (GAP_BINS_S), per protocol and fraction.
    """
    out: dict[str, Any] = {}
    curve: list[dict[str, Any]] = []
    test = preds.filter(pl.col("split") == "test")
    edges = np.array(GAP_BINS_S)
    for protocol in sorted(test["protocol"].unique().to_list()):
        pt = test.filter(pl.col("protocol") == protocol)
        fracs: dict[str, Any] = {}
        for f in sorted(pt["fraction"].unique().to_list()):
            pf = pt.filter(pl.col("fraction") == f)
            groups = {"all": _summary(pf, stable_seed(seed, protocol, f, "all"), n_boot, level)}
            for g, _ in DIFFICULTY:
                rows = pf.filter(pl.col(g).fill_null(False))
                groups[g] = _summary(rows, stable_seed(seed, protocol, f, g), n_boot, level)
            fracs[_fkey(f)] = groups
            gap = pf["longest_gap_s"].fill_null(np.nan).to_numpy()
            k = np.searchsorted(edges, gap, side="right") - 1
            for b in range(len(edges)):
                rows = pf.filter(pl.Series(k == b))
                s = _summary(rows, stable_seed(seed, protocol, f, "gap", b), n_boot, level)
                if s["n"]:
                    hi = float(edges[b + 1]) if b + 1 < len(edges) else None
                    curve.append({"protocol": protocol, "fraction": f, "gap_lo_s": float(edges[b]),
                                  "gap_hi_s": hi, "mean_gap_s": float(np.mean(gap[k == b])),
                                  "mean_cm": s["mean_cm"], "ci_lo": s["mean_cm_ci95"][0],
                                  "ci_hi": s["mean_cm_ci95"][1], "n": s["n"]})
        out[protocol] = {"fractions": fracs}
    return out, curve
