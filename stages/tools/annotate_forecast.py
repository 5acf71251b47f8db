"""Forecast layer of `reachcast annotate`: a trained forecaster's 500 ms prediction per glove step.

The model is rebuilt from data/models/<model>/<protocol>/<setting>.pt as evaluate rebuilds it
(load_checkpoint with weights_only, build_forecaster) and fed as it was trained: the glove table's
<J>_deg columns normalized with data/datasets/hand_motion.norm.json (the statistics every motion
model is trained on), one sequence per glove segment (motion_dataset never crosses a gap), rolled
out recursively for 5 steps (100 .. 500 ms at 10 fps) from every origin that has seen
`evaluate.first_origin + 1` steps and a full model window. A recurrent model's state starts at the
segment's first step, where in training it starts at a repetition's. The trained float32 weights
run in float64, so a step's forecast does not depend on the segment's length through float32
rounding (a float32 GRU's 500 ms forecast moved by up to 6e-5 deg with it in the tests).
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np
import polars as pl
import torch

from stages.core.errors import ReachcastError
from stages.core.schema import read_json
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.models import motion as M
from stages.models.forecast import Forecaster, rollout
from stages.models.loop import load_checkpoint
from stages.models.registry import build_forecaster, spec

DEFAULT_ORDER = ("gru", "lstm", "stable_var", "var", "transformer")  # --forecaster default
HORIZON = 5  # steps: 500 ms at 10 fps
STEP_NS = 100_000_000  # the glove table's 10 fps period
DEG = [f"{j}_deg" for j in SHADOW_JOINTS]


class Forecast(NamedTuple):
    """One forecaster's predictions of a session: what made them and the table."""

    model: str
    setting: str  # protocol/setting of the checkpoint
    table: pl.DataFrame  # origin_ns, time_ns (origin + 500 ms), <J>_deg: the prediction, degrees


def pick_model(models: Path, name: str | None) -> str | None:
    """Return `name`, else the first of DEFAULT_ORDER trained under `models`; None if none."""
    if name is not None:
        if spec(name).problem != "motion":
            raise ReachcastError(f"--forecaster {name}: not a hand-motion forecaster")
        if not (models / name / "config.json").is_file():
            raise ReachcastError(f"{models / name}: no trained model (run train --model {name})")
        return name
    return next((m for m in DEFAULT_ORDER if (models / m / "config.json").is_file()), None)


def pick_setting(model_dir: Path, splits: dict[str, object], session: str) -> M.Setting:
    """Return the first setting whose test split holds this session, else the first setting."""
    config = read_json(model_dir / "config.json")
    sts = M.settings(splits, tuple(config["motion"]["protocols"]))
    own = [st for st in sts if any(k.startswith(f"{session}/") for k in st.test)]
    return (own or sts)[0]


_PLAIN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")  # a fold or protocol name: one path part


def checkpoint_path(model_dir: Path, st: M.Setting) -> Path:
    """Return the setting's checkpoint under model_dir; ReachcastError for a name that is not a
    plain name (a fold named `../../x` in splits.json must not reach a file outside --models)."""
    for part in (st.protocol, st.name):
        if not _PLAIN.fullmatch(part) or part.strip(".") == "":
            raise ReachcastError(f"splits.json: fold {part!r} is not a plain name (letters, "
                                 "digits, '_', '-', '.', '+'): refusing to load a model by it")
    return model_dir / f"{st.tag}.pt"


def load_model(path: Path) -> Forecaster:
    """Rebuild a forecaster from its checkpoint (weights_only), in eval mode."""
    ck = load_checkpoint(path)
    model = build_forecaster(ck["family"], ck["config"], ck["extra"]["n_features"])
    model.load_state_dict(ck["state_dict"])
    return model.eval()


def first_origin(model: Forecaster, evaluate_first: int) -> int:
    """Return the first origin index with evaluate's history and the model's full window."""
    window = int(getattr(model, "window", 1))
    return max(evaluate_first, window - 1, model.min_history - 1)


def predict(model: Forecaster, glove: pl.DataFrame, mean: np.ndarray, std: np.ndarray,
            origin0: int) -> pl.DataFrame:  # fmt: skip
    """Return the 500 ms forecast (degrees) from every origin >= origin0 of every segment."""
    parts = []
    for (_,), seg in glove.sort("time_ns").partition_by("segment", as_dict=True,
                                                         maintain_order=True).items():  # fmt: skip
        if seg.height <= origin0:
            continue
        deg = seg.select(DEG).to_numpy()
        x = (deg - mean) / std  # (T, 24) float64: motion_dataset's normalization
        # the roll-out needs `HORIZON` steps after the last origin; a causal model never reads them
        padded = np.concatenate([x, np.repeat(x[-1:], HORIZON, axis=0)])
        pred, _ = rollout(model, torch.as_tensor(padded), HORIZON, origin0)  # (n, H, 24)
        out = pred[:, -1].double().numpy() * std + mean
        t = seg["time_ns"].to_numpy()[origin0:]
        parts.append(pl.DataFrame({"origin_ns": t, "time_ns": t + HORIZON * STEP_NS,
                                   **{c: out[:, i] for i, c in enumerate(DEG)}}))  # fmt: skip
    schema = {"origin_ns": pl.Int64, "time_ns": pl.Int64, **dict.fromkeys(DEG, pl.Float64)}
    return pl.concat(parts) if parts else pl.DataFrame(schema=schema)


def forecast_layer(glove: pl.DataFrame | None, session: str, *, models: Path, datasets: Path,
                   name: str | None, evaluate_first: int) -> Forecast | None:  # fmt: skip
    """Run the chosen forecaster on the session's glove table; None without glove or model."""
    model_name = pick_model(models, name) if models.is_dir() or name else None
    if model_name is None or glove is None:
        return None
    model_dir = models / model_name
    try:
        splits = read_json(datasets / "splits.json")
        if not isinstance(splits, dict):
            raise ReachcastError(f"{datasets / 'splits.json'}: not a mapping of folds")
        st = pick_setting(model_dir, splits, session)
        model = load_model(checkpoint_path(model_dir, st)).double()
        mean, std = M.load_norm(datasets / "hand_motion.norm.json")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise ReachcastError(f"{datasets / 'hand_motion.norm.json'}: every mean must be "
                                 "finite and every std finite and above 0")
        with torch.no_grad():
            table = predict(model, glove, mean, std, first_origin(model, evaluate_first))
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, RuntimeError,
            MemoryError, EOFError, OSError, pickle.UnpicklingError) as err:
        # a damaged or foreign checkpoint, config or splits file: one line, never a traceback
        raise ReachcastError(f"{model_dir}: cannot rebuild the trained model to forecast "
                             f"({type(err).__name__}: {str(err)[:200]})") from err
    return Forecast(model_name, st.tag, table)
