"""Model name -> (family, config dataclass, problem): the DVC train/evaluate matrix."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from stages.core.errors import ParamsError
from stages.core.params import from_dict
from stages.models.baselines import ConstantVelocity, MinJerkConfig, NoConfig, ZeroVelocity
from stages.models.forecast import Forecaster
from stages.models.linear import VAR, LinearConfig, StableVAR
from stages.models.mlp import MLP, MLPConfig
from stages.models.rnn import RNNConfig, RNNForecaster
from stages.models.transformer import TransformerConfig, TransformerForecaster


@dataclass(frozen=True)
class ModelSpec:
    """One entry of the model matrix."""

    family: str  # what builds it: mlp, var, stable_var, gru, lstm, transformer, or a baseline
    config: type  # its params dataclass (params.yaml train.models.<name>)
    problem: str  # reach (end-point, metres) or motion (24 joints, 10 fps)
    inputs: str = ""  # reach MLPs: gaze, traj, fusion (train-set predictions), fusion_oof
    torch: bool = True  # False: a closed-form baseline with nothing to train


MODELS: dict[str, ModelSpec] = {
    "gaze_mlp": ModelSpec("mlp", MLPConfig, "reach", "gaze"),
    "traj_mlp": ModelSpec("mlp", MLPConfig, "reach", "traj"),
    "fusion_mlp": ModelSpec("mlp", MLPConfig, "reach", "fusion"),
    "fusion_mlp_oof": ModelSpec("mlp", MLPConfig, "reach", "fusion_oof"),
    "last_point": ModelSpec("last_point", NoConfig, "reach", torch=False),
    "min_jerk": ModelSpec("min_jerk", MinJerkConfig, "reach", torch=False),
    "zero_velocity": ModelSpec("zero_velocity", NoConfig, "motion", torch=False),
    "constant_velocity": ModelSpec("constant_velocity", NoConfig, "motion", torch=False),
    "var": ModelSpec("var", LinearConfig, "motion"),
    "stable_var": ModelSpec("stable_var", LinearConfig, "motion"),
    "gru": ModelSpec("gru", RNNConfig, "motion"),
    "lstm": ModelSpec("lstm", RNNConfig, "motion"),
    "transformer": ModelSpec("transformer", TransformerConfig, "motion"),
}


def spec(name: str) -> ModelSpec:
    """Return the registry entry of `name`, or a ParamsError listing the known names."""
    if name not in MODELS:
        raise ParamsError(f"unknown model '{name}'; known: {', '.join(MODELS)}")
    return MODELS[name]


def model_config(name: str, models_section: dict[str, Any], where: str) -> Any:
    """Load params train.models.<name> into the model's config dataclass."""
    s = spec(name)
    raw = models_section.get(name)
    if raw is None and s.config is not NoConfig:
        raise ParamsError(f"{where}: missing section train.models.{name}")
    return from_dict(s.config, raw or {}, f"{where}:train.models.{name}")


def config_dict(cfg: Any) -> dict[str, Any]:
    """Return a config dataclass as plain JSON/torch-safe types (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def build_mlp(config: dict[str, Any], extra: dict[str, Any]) -> MLP:
    """Rebuild a reach MLP from its checkpoint config and extra (n_in, anchor, center)."""
    return MLP(extra["n_in"], tuple(config["hidden"]), 3, config["activation"],
               extra.get("anchor", -1), extra.get("center", False))


def build_forecaster(family: str, config: dict[str, Any], n_features: int) -> Forecaster:
    """Build a forecaster of `family` from a config dict (as stored in checkpoints)."""
    c = config
    if family == "var":
        return VAR(n_features, c["lag"], c["bias"], c["init_gain"])
    if family == "stable_var":
        return StableVAR(n_features, c["lag"], c["bias"], c["init_gain"], c["rho_max"])
    if family in ("gru", "lstm"):
        return RNNForecaster(family, n_features, c["hidden"], c["layers"], c["dropout"],
                             c["residual"])
    if family == "transformer":
        return TransformerForecaster(n_features, c["context"], c["d_model"], c["heads"],
                                     c["layers"], c["ff"], c["dropout"], c["residual"])
    if family == "zero_velocity":
        return ZeroVelocity()
    if family == "constant_velocity":
        return ConstantVelocity()
    raise ParamsError(f"no forecaster family '{family}'")
