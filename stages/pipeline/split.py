"""Split the datasets into folds: the seeds' own random protocols and leave-one-participant-out.

Reach keys are "{session}/{trial}" and motion keys "{session}/{pose}/{repetition}", so a trial
and a repetition (all its fractions, all its time steps) always fall in one split of a fold.
Protocols (splits.json):
- reach "seed": the thesis's 300 train / 30 test at random, scaled to the number of trials;
- reach "lpo": one fold per participant, whose trials are the test set;
- motion "seed": the report's 60/20/20 at random over repetitions, for poses {1}, {1,2}, ...;
- motion "lpo": one fold per participant (all poses), validation drawn from the others.
Every fold draws from its own generator seeded by (split.seed, protocol, fold), over sorted keys
(stages/core/folds.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import polars as pl

from stages.core.errors import ReachcastError
from stages.core.folds import SplitParams, check, motion_folds, reach_folds
from stages.core.params import load_section
from stages.core.schema import write_json


def build_splits(reach: pl.DataFrame, motion: pl.DataFrame, p: SplitParams) -> dict[str, Any]:
    """Return splits.json's content for the reach and hand-motion tables."""
    check(p)
    return {"reach": reach_folds(reach, p), "motion": motion_folds(motion, p)}


def _read(path: Path, cols: list[str]) -> pl.DataFrame:
    try:
        return pl.read_parquet(path, columns=cols)
    except FileNotFoundError as err:
        raise ReachcastError(f"{path}: dataset is missing") from err
    except (OSError, pl.exceptions.PolarsError) as err:
        raise ReachcastError(f"{path}: cannot read dataset ({err})") from err


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the split arguments (the two datasets and the output)."""
    parser.add_argument("--reach", type=Path, default=Path("data/datasets/reach.parquet"))
    parser.add_argument("--motion", type=Path, default=Path("data/datasets/hand_motion.parquet"))
    parser.add_argument("-o", "--output", type=Path, default=Path("data/datasets/splits.json"))


def run(args: argparse.Namespace) -> int:
    """Write data/datasets/splits.json."""
    p = load_section(SplitParams, "split", args.params)
    reach = _read(args.reach, ["session", "participant", "trial"])
    motion = _read(args.motion, ["session", "participant", "pose", "repetition"])
    for path, df, what in ((args.reach, reach, "trials"), (args.motion, motion, "repetitions")):
        if df.height == 0:  # the folds are written (empty); training then names the fold
            print(f"warning: {path} holds no {what}: its folds are empty and its models "
                  "cannot train (its dataset stage's metrics say what was dropped)",
                  file=sys.stderr)
    splits = build_splits(reach, motion, p)
    write_json(splits, args.output)
    s = splits["reach"]["seed"][0]
    print(
        f"split: reach {len(s['train'])} train / {len(s['test'])} test, "
        f"{len(splits['reach']['lpo'])} lpo folds; motion {len(splits['motion']['seed'])} seed, "
        f"{len(splits['motion']['lpo'])} lpo folds"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """DVC entry: `python -m stages.pipeline.split --params params.yaml ...`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.split", argv)


if __name__ == "__main__":
    raise SystemExit(main())
