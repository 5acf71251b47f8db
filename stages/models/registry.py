"""Model name -> (family, config dataclass, problem): the DVC train/evaluate matrix.

The table names each config class by "module:Class" and the builders import the model code when
called, so reading the matrix imports no torch (evaluating a reach model needs none).
"""

from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from stages.core.errors import ParamsError
from stages.core.params import from_dict

if TYPE_CHECKING:
    from stages.models.forecast import Forecaster
    from stages.models.mlp import MLP

NO_CONFIG = "stages.models.baselines:NoConfig"
MLP_CONFIG = "stages.models.mlp:MLPConfig"
LINEAR_CONFIG = "stages.models.linear:LinearConfig"
RNN_CONFIG = "stages.models.rnn:RNNConfig"
MIN_JERK_CONFIG = "stages.models.baselines:MinJerkConfig"
TRANSFORMER_CONFIG = "stages.models.transformer:TransformerConfig"


@dataclass(frozen=True)
class ModelSpec:
    """One entry of the model matrix."""

    family: str  # what builds it: mlp, var, stable_var, gru, lstm, transformer, or a baseline
    config_ref: str  # "module:Class" of its params dataclass (params.yaml train.models.<name>)
    problem: str  # reach (end-point, metres) or motion (24 joints, 10 fps)
    inputs: str = ""  # reach MLPs: gaze, traj, fusion (train-set predictions), fusion_oof
    torch: bool = True  # False: a closed-form baseline with nothing to train

    @property
    def config(self) -> type:
        """The params dataclass, imported on first use."""
        module, _, name = self.config_ref.partition(":")
        cls: type = getattr(importlib.import_module(module), name)
        return cls


MODELS: dict[str, ModelSpec] = {
    "gaze_mlp": ModelSpec("mlp", MLP_CONFIG, "reach", "gaze"),
    "traj_mlp": ModelSpec("mlp", MLP_CONFIG, "reach", "traj"),
    "fusion_mlp": ModelSpec("mlp", MLP_CONFIG, "reach", "fusion"),
    "fusion_mlp_oof": ModelSpec("mlp", MLP_CONFIG, "reach", "fusion_oof"),
    "last_point": ModelSpec("last_point", NO_CONFIG, "reach", torch=False),
    "min_jerk": ModelSpec("min_jerk", MIN_JERK_CONFIG, "reach", torch=False),
    "zero_velocity": ModelSpec("zero_velocity", NO_CONFIG, "motion", torch=False),
    "constant_velocity": ModelSpec("constant_velocity", NO_CONFIG, "motion", torch=False),
    "var": ModelSpec("var", LINEAR_CONFIG, "motion"),
    "stable_var": ModelSpec("stable_var", LINEAR_CONFIG, "motion"),
    "gru": ModelSpec("gru", RNN_CONFIG, "motion"),
    "lstm": ModelSpec("lstm", RNN_CONFIG, "motion"),
    "transformer": ModelSpec("transformer", TRANSFORMER_CONFIG, "motion"),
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
    if raw is None and s.config_ref != NO_CONFIG:
        raise ParamsError(f"{where}: missing section train.models.{name}")
    return from_dict(s.config, raw or {}, f"{where}:train.models.{name}")


def config_dict(cfg: Any) -> dict[str, Any]:
    """Return a config dataclass as plain JSON/torch-safe types (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def build_mlp(config: dict[str, Any], extra: dict[str, Any]) -> MLP:
    """Rebuild a reach MLP from its checkpoint config and extra (n_in, anchor, center)."""
    from stages.models.mlp import MLP

    return MLP(extra["n_in"], tuple(config["hidden"]), 3, config["activation"],
               extra.get("anchor", -1), extra.get("center", False))


def build_forecaster(family: str, config: dict[str, Any], n_features: int) -> Forecaster:
    """Build a forecaster of `family` from a config dict (as stored in checkpoints)."""
    from stages.models.baselines import ConstantVelocity, ZeroVelocity
    from stages.models.linear import VAR, StableVAR
    from stages.models.rnn import RNNForecaster
    from stages.models.transformer import TransformerForecaster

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
