"""Forecast metrics: roll-out MAE in degrees per horizon, setting and joint; fingertips; rho."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from stages.models.baselines import ZeroVelocity
from stages.models.forecast import Forecaster
from stages.models.linear import VAR, spectral_radius
from stages.models.metrics import fingertip_error_mm, mae_deg, mae_deg_per_joint
from stages.models.motion import JOINTS, Setting, forecast

STEP_MS = 100  # 10 fps


def _hkey(h: int) -> str:
    return str((h + 1) * STEP_MS)


def setting_metrics(model: Forecaster, st: Setting, test: list[np.ndarray], *, horizon: int,
                    first_origin: int, mean: np.ndarray, std: np.ndarray,
                    fingertips: Callable[[np.ndarray], np.ndarray] | None
                    ) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Score one setting's model on its test repetitions.

    Returns the metrics entry, per-horizon records and per-joint records (degrees, mm, ms).
    """
    pred, truth = forecast(model, test, horizon, first_origin)
    if len(pred) == 0:
        print(f"warning: {st.tag}: no test origins (sequences shorter than "
              f"{first_origin + horizon + 1} steps)", file=sys.stderr)
        return {"n_origins": 0}, [], []
    zv, _ = forecast(ZeroVelocity(), test, horizon, first_origin)
    mae = mae_deg(pred, truth, std)
    mae_zv = mae_deg(zv, truth, std)
    entry: dict[str, Any] = {
        "mae_deg": {_hkey(h): float(v) for h, v in enumerate(mae)},
        "mae_vs_zero_velocity": {_hkey(h): float(v / z) if z > 0 else None
                                 for h, (v, z) in enumerate(zip(mae, mae_zv, strict=True))},
        "n_origins": len(pred),
        "n_sequences": len(test),
    }
    tips = None
    if fingertips is not None:
        tips = fingertip_error_mm(pred * std + mean, truth * std + mean, fingertips)
        entry["fingertip_mm"] = {_hkey(h): float(v) for h, v in enumerate(tips)}
    if isinstance(model, VAR):
        entry["spectral_radius"] = spectral_radius(model)
    curve = [{"protocol": st.protocol, "setting": st.name, "horizon_ms": (h + 1) * STEP_MS,
              "mae_deg": float(mae[h]), "zero_velocity_mae_deg": float(mae_zv[h]),
              **({"fingertip_mm": float(tips[h])} if tips is not None else {})}
             for h in range(horizon)]
    per_joint = mae_deg_per_joint(pred, truth, std)
    joints = [{"protocol": st.protocol, "setting": st.name, "joint": j,
               "horizon_ms": (h + 1) * STEP_MS, "mae_deg": float(per_joint[h, i])}
              for h in range(horizon) for i, j in enumerate(JOINTS)]
    return entry, curve, joints


def example_records(model: Forecaster, seq: np.ndarray, *, horizon: int, first_origin: int,
                    mean: np.ndarray, std: np.ndarray) -> list[dict[str, Any]]:
    """Return actual vs forecast angles (deg) along one test sequence, at 100 ms and the horizon.

    Each record is one (step, joint): the actual angle and the forecasts of that step made
    1 and `horizon` steps earlier.
    """
    pred, truth = forecast(model, [seq], horizon, first_origin)
    deg_p = pred * std + mean
    out = []
    for k in range(len(pred)):
        t_first = first_origin + k + 1
        for i, j in enumerate(JOINTS):
            rec: dict[str, Any] = {"step": t_first, "joint": j,
                                   "actual_deg": round(float(truth[k, 0, i] * std[i] + mean[i]), 4),
                                   "pred_100ms_deg": round(float(deg_p[k, 0, i]), 4)}
            if k >= horizon - 1:
                rec[f"pred_{horizon * STEP_MS}ms_deg"] = round(
                    float(deg_p[k - horizon + 1, horizon - 1, i]), 4)
            out.append(rec)
    return out
