"""Folds over reach trials and hand-motion repetitions: the seeds' random protocols and
leave-one-participant-out (the split stage writes them; motion_dataset fits its z-score on them).

Reach keys are "{session}/{trial}" and motion keys "{session}/{pose}/{repetition}", so a trial
and a repetition (all its fractions, all its time steps) always fall in one split of a fold.
Every fold draws from its own generator seeded by (split.seed, protocol, fold), over sorted keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from stages.core.errors import ParamsError
from stages.core.params import at_least, fraction, param

_PROTOCOL_IDS = {"reach/seed": 0, "reach/lpo": 1, "motion/seed": 2, "motion/lpo": 3}


@dataclass(frozen=True)
class SplitParams:
    """params.yaml `split`."""

    seed: int = at_least(0, default=0)
    reach_seed_train: int = at_least(0, default=300)  # thesis 5: 300 trials train ...
    reach_seed_test: int = at_least(1, default=30)  # ... and 30 test, scaled by their ratio
    motion_fractions: tuple[float, float, float] = fraction((0.6, 0.2, 0.2))  # train/val/test
    motion_poses: tuple[int, ...] = param((1, 2, 3, 4, 5), ge=1, le=5)  # seed folds: {1}, {1,2}..
    motion_lpo_val_fraction: float = fraction(0.2, lt=1)  # lpo: share of the others' repetitions


def _rng(p: SplitParams, protocol: str, fold: int) -> np.random.Generator:
    return np.random.default_rng([p.seed, _PROTOCOL_IDS[protocol], fold])


def _cut(keys: list[str], counts: list[int], rng: np.random.Generator) -> list[list[str]]:
    """Shuffle sorted `keys` and cut them into consecutive parts of the given sizes."""
    order = rng.permutation(len(keys))
    shuffled = [keys[i] for i in order]
    parts, at = [], 0
    for c in counts:
        parts.append(sorted(shuffled[at : at + c]))
        at += c
    return parts


def _sizes(n: int, fractions: tuple[float, ...]) -> list[int]:
    """Split n into parts by fractions (the last part takes the rounding), each as asked."""
    sizes = [round(n * f) for f in fractions[:-1]]
    return [*sizes, n - sum(sizes)]


def _participants(df: pl.DataFrame, key_cols: list[str]) -> dict[str, list[tuple]]:
    """Return participant -> sorted distinct key tuples."""
    keys = df.select(["participant", *key_cols]).unique().sort(["participant", *key_cols])
    out: dict[str, list[tuple]] = {}
    for row in keys.iter_rows():
        out.setdefault(row[0], []).append(tuple(row[1:]))
    return out


def _fmt(key: tuple) -> str:
    return "/".join(str(k) for k in key)


def reach_folds(reach: pl.DataFrame, p: SplitParams) -> dict[str, list[dict[str, Any]]]:
    """Return the reach folds: {"seed": [one fold], "lpo": [one per participant]}."""
    by_part = _participants(reach, ["session", "trial"])
    keys = sorted(k for ks in by_part.values() for k in ks)
    names = [_fmt(k) for k in keys]
    n = len(names)
    n_test = round(n * p.reach_seed_test / (p.reach_seed_train + p.reach_seed_test))
    n_test = min(max(n_test, 1), n - 1) if n >= 2 else 0
    train, test = _cut(names, [n - n_test, n_test], _rng(p, "reach/seed", 0))
    seed = [{"name": "seed", "train": train, "val": [], "test": test}]
    lpo = []
    for part in sorted(by_part):
        held = {_fmt(k) for k in by_part[part]}
        lpo.append(
            {
                "name": f"lpo-{part}",
                "train": sorted(k for k in names if k not in held),
                "val": [],
                "test": sorted(held),
            }
        )
    return {"seed": seed, "lpo": lpo}


def _pose_set_name(poses: tuple[int, ...]) -> str:
    return f"poses{poses[0]}" if len(poses) == 1 else f"poses{poses[0]}-{poses[-1]}"


def motion_folds(motion: pl.DataFrame, p: SplitParams) -> dict[str, list[dict[str, Any]]]:
    """Return the motion folds: {"seed": one per pose prefix, "lpo": one per participant}."""
    by_part = _participants(motion, ["session", "pose", "repetition"])
    keys = sorted(k for ks in by_part.values() for k in ks)
    seed = []
    for i in range(len(p.motion_poses)):
        poses = tuple(p.motion_poses[: i + 1])
        names = [_fmt(k) for k in keys if k[1] in poses]
        parts = _cut(names, _sizes(len(names), p.motion_fractions), _rng(p, "motion/seed", i))
        seed.append(
            {
                "name": _pose_set_name(poses),
                "poses": list(poses),
                "train": parts[0],
                "val": parts[1],
                "test": parts[2],
            }
        )
    lpo = []
    all_poses = list(p.motion_poses)
    for j, part in enumerate(sorted(by_part)):
        held = sorted(_fmt(k) for k in by_part[part] if k[1] in all_poses)
        held_set = set(held)
        rest = [_fmt(k) for k in keys if k[1] in all_poses and _fmt(k) not in held_set]
        n_val = round(len(rest) * p.motion_lpo_val_fraction)
        train, val = _cut(rest, [len(rest) - n_val, n_val], _rng(p, "motion/lpo", j))
        lpo.append(
            {"name": f"lpo-{part}", "poses": all_poses, "train": train, "val": val, "test": held}
        )
    return {"seed": seed, "lpo": lpo}


def check(p: SplitParams) -> None:
    """Raise ParamsError when the split params cannot give folds."""
    if p.reach_seed_train < 0 or p.reach_seed_test <= 0:
        raise ParamsError("split.reach_seed_train must be >= 0 and split.reach_seed_test > 0")
    if len(p.motion_fractions) != 3 or any(f < 0 for f in p.motion_fractions):
        raise ParamsError(f"split.motion_fractions must be 3 shares >= 0: {p.motion_fractions}")
    if abs(sum(p.motion_fractions) - 1.0) > 1e-9:
        raise ParamsError(f"split.motion_fractions must sum to 1, got {sum(p.motion_fractions)}")
    if not p.motion_poses or len(set(p.motion_poses)) != len(p.motion_poses):
        raise ParamsError(f"split.motion_poses must be distinct pose ids: {p.motion_poses}")
    if not 0.0 <= p.motion_lpo_val_fraction < 1.0:
        raise ParamsError("split.motion_lpo_val_fraction must lie in [0, 1)")
