"""Build the hand-motion dataset: the 10 fps glove sequences of each pose repetition, normalized.

Per poses session, every /trial window that carries a pose and a repetition becomes one sequence
of the glove table's rows inside it (schemas/hand_motion.yaml), numbered by step from 0. A
repetition that spans a glove gap (longer than glove.max_gap_s: the glove table starts a new
segment there) is kept; its rows carry the piece of the repetition they belong to (`segment`),
and the forecasting models never train or score a window across a gap (stages.models.motion). The
joint angles are normalized one of two ways (hand_motion.norm.json, degrees = value*std + mean):
- divide360, the report's choice: mean 0, std 360 for every joint;
- zscore: per-joint mean and std fitted on the training repetitions of one fold of split.py's
  motion protocols (motion_dataset.zscore_fold), computed here from the same keys and the same
  `split` params, so it is exactly that fold of splits.json; the statistics of every fold are
  written beside them under "folds" so a model trained on another fold can re-standardize
  without seeing its test data. A joint that never moves in training (LF5) gets std 1.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stages.core.errors import ParamsError, ReachcastError
from stages.core.folds import SplitParams, motion_folds
from stages.core.params import at_least, choice, load_section, pattern
from stages.core.schema import empty, write_json, write_table
from stages.core.trials import pair_events, participant_of, session_matches
from stages.kinematics.rokoko import SHADOW_JOINTS

DEG = [f"{j}_deg" for j in SHADOW_JOINTS]
DROP_REASONS = (
    "no_pose_ids",  # a trial window without pose or repetition
    "duplicate_key",  # a second window with the same pose and repetition in one session
    "no_glove_rows",  # no glove sample inside the window
    "too_short",  # fewer than motion_dataset.min_steps samples
)
STD_FLOOR_DEG = 1e-6  # below this a joint is constant in training: std 1 instead


@dataclass(frozen=True)
class MotionDatasetParams:
    """params.yaml `motion_dataset`."""

    normalization: str = choice("divide360", "zscore")  # divide360 | zscore
    zscore_fold: str = "seed/poses1-5"  # protocol/fold of split.py whose train set fits z-score
    min_steps: int = at_least(1, default=2)
    session_regex: str = pattern("")
    participant_separator: str = "-"
    participants: dict[str, str] = field(default_factory=dict)


class PoseSession(NamedTuple):
    """The inputs of one poses session: trial events and the glove table (ns times)."""

    session: str
    trials: pl.DataFrame  # schemas/trials.yaml, with pose and repetition
    glove: pl.DataFrame  # schemas/glove.yaml


def sequences(s: PoseSession, p: MotionDatasetParams) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Cut one session's glove rows into repetitions (degrees); return them and the books."""
    windows, problems = pair_events(s.trials)
    participant = participant_of(s.session, p.participant_separator, p.participants)
    g = s.glove.sort("time_ns")
    t = g["time_ns"].to_numpy()
    seg = g["segment"].to_numpy()
    dropped: Counter[str] = Counter()
    seen: set[tuple[int, int]] = set()
    parts = []
    gaps = gapped = 0
    for w in windows.iter_rows(named=True):
        pose, rep = w["pose"], w["repetition"]
        if pose is None or rep is None:
            dropped["no_pose_ids"] += 1
            continue
        if (pose, rep) in seen:
            dropped["duplicate_key"] += 1
            continue
        seen.add((pose, rep))
        lo = int(np.searchsorted(t, w["start_ns"], side="left"))
        hi = int(np.searchsorted(t, w["end_ns"], side="right"))
        if hi <= lo:
            dropped["no_glove_rows"] += 1
            continue
        if hi - lo < p.min_steps:
            dropped["too_short"] += 1
            continue
        # piece within the repetition: +1 after each gap of the glove stream
        piece = np.concatenate([[0], np.cumsum(np.diff(seg[lo:hi]) != 0)]).astype(np.int64)
        gaps += int(piece[-1])
        gapped += int(piece[-1] > 0)
        parts.append(
            g.slice(lo, hi - lo)
            .select(["time_ns", *DEG])
            .with_columns(pl.Series("segment", piece, pl.Int64))
            .with_columns(
                pl.lit(s.session).alias("session"),
                pl.lit(participant).alias("participant"),
                pl.lit(pose, pl.Int64).alias("pose"),
                pl.lit(rep, pl.Int64).alias("repetition"),
                pl.int_range(0, hi - lo, dtype=pl.Int64).alias("step"),
            )
        )
    books = {
        "participant": participant,
        "repetitions_in": windows.height,
        "kept": len(parts),
        "dropped": {k: dropped.get(k, 0) for k in DROP_REASONS},
        "repetitions_with_gaps": gapped,  # kept, their windows across a gap masked
        "gaps": gaps,  # glove gaps inside kept repetitions
        "event_problems": problems,
    }
    cols = ["session", "participant", "pose", "repetition", "step", "segment", "time_ns", *DEG]
    df = pl.concat(parts).select(cols) if parts else pl.DataFrame(schema=_deg_schema())
    return df, books


def _deg_schema() -> dict[str, pl.DataType]:
    base = {k: v for k, v in empty("hand_motion").schema.items() if k not in SHADOW_JOINTS}
    return {**base, **{c: pl.Float64() for c in DEG}}


def zscore_stats(deg: pl.DataFrame, keys: list[str]) -> dict[str, dict[str, float]]:
    """Return per-joint mean and std (degrees, ddof 0) over the rows of the given motion keys."""
    key = pl.format("{}/{}/{}", "session", "pose", "repetition")
    rows = deg.filter(key.is_in(keys))
    if rows.height == 0:
        raise ReachcastError("z-score: the training split has no glove rows to fit on")
    mean = {j: float(rows[f"{j}_deg"].mean()) for j in SHADOW_JOINTS}  # type: ignore[arg-type]
    std = {}
    for j in SHADOW_JOINTS:
        sd = float(rows[f"{j}_deg"].std(ddof=0))  # type: ignore[arg-type]
        std[j] = sd if sd > STD_FLOOR_DEG else 1.0
    return {"mean": mean, "std": std}


def normalize(
    deg: pl.DataFrame, p: MotionDatasetParams, split: SplitParams
) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Return the normalized table (schemas/hand_motion.yaml) and hand_motion.norm.json."""
    if p.normalization == "divide360":
        norm: dict[str, Any] = {
            "method": "divide360",
            "mean": {j: 0.0 for j in SHADOW_JOINTS},
            "std": {j: 360.0 for j in SHADOW_JOINTS},
        }
    elif p.normalization == "zscore":
        folds = motion_folds(deg, split)
        fitted = {
            f"{proto}/{f['name']}": zscore_stats(deg, f["train"])
            for proto, fs in folds.items()
            for f in fs
            if f["train"]
        }
        if p.zscore_fold not in fitted:
            raise ParamsError(
                f"motion_dataset.zscore_fold '{p.zscore_fold}' is not a fold with training data "
                f"(folds: {', '.join(sorted(fitted)) or 'none'})"
            )
        norm = {"method": "zscore", **fitted[p.zscore_fold], "fold": p.zscore_fold}
        norm["folds"] = fitted
    else:
        raise ParamsError(
            f"motion_dataset.normalization must be divide360 or zscore, got '{p.normalization}'"
        )
    out = deg.with_columns(
        ((pl.col(f"{j}_deg") - norm["mean"][j]) / norm["std"][j]).alias(j) for j in SHADOW_JOINTS
    ).drop(DEG)
    return out, norm


def build_motion(
    sessions: list[PoseSession], p: MotionDatasetParams, split: SplitParams
) -> tuple[pl.DataFrame, dict[str, Any], dict[str, Any]]:
    """Build hand_motion (normalized), its norm.json and the metrics of repetitions kept."""
    if p.min_steps < 1:
        raise ParamsError(f"motion_dataset.min_steps must be >= 1, got {p.min_steps}")
    frames, per = [], {}
    for s in sorted(sessions, key=lambda x: x.session):
        df, books = sequences(s, p)
        frames.append(df)
        per[s.session] = books
    deg = pl.concat(frames) if frames else pl.DataFrame(schema=_deg_schema())
    deg = deg.sort(["session", "pose", "repetition", "step"])
    out, norm = normalize(deg, p, split)
    metrics = {
        "sessions": per,
        "repetitions_in": sum(b["repetitions_in"] for b in per.values()),
        "kept": sum(b["kept"] for b in per.values()),
        "dropped": {k: sum(b["dropped"][k] for b in per.values()) for k in DROP_REASONS},
        "repetitions_with_gaps": sum(b["repetitions_with_gaps"] for b in per.values()),
        "gaps": sum(b["gaps"] for b in per.values()),
        "rows": out.height,
        "normalization": norm["method"],
    }
    return out, norm, metrics


def _read(path: Path, what: str) -> pl.DataFrame:
    try:
        return pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as err:
        raise ReachcastError(f"{path}: cannot read {what} ({err})") from err


def load_sessions(args: argparse.Namespace,
                  p: MotionDatasetParams) -> tuple[list[PoseSession], list[str]]:
    """Read every session with a glove table and trial events that carry pose ids."""
    sessions, skipped = [], []
    for gp in sorted(Path(args.glove).glob("*.parquet")):
        name = gp.stem
        tp = Path(args.interim) / name / "trials.parquet"
        if not session_matches(name, p.session_regex) or not tp.exists():
            skipped.append(name)
            continue
        trials = _read(tp, "trial events")
        if "pose" not in trials.columns or trials["pose"].null_count() == trials.height:
            skipped.append(name)
            continue
        sessions.append(PoseSession(name, trials, _read(gp, "glove table")))
    return sessions, skipped


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the motion_dataset arguments (input folders and outputs)."""
    parser.add_argument("--interim", type=Path, default=Path("data/interim"))
    parser.add_argument("--glove", type=Path, default=Path("data/features/glove"))
    out = Path("data/datasets")
    parser.add_argument("-o", "--output", type=Path, default=out / "hand_motion.parquet")
    parser.add_argument("--norm", type=Path, default=out / "hand_motion.norm.json")
    parser.add_argument("--metrics", type=Path, default=Path("reports/metrics/motion_dataset.json"))


def run(args: argparse.Namespace) -> int:
    """Build data/datasets/hand_motion.parquet, its norm.json and metrics."""
    p = load_section(MotionDatasetParams, "motion_dataset", args.params)
    split = load_section(SplitParams, "split", args.params)
    sessions, skipped = load_sessions(args, p)
    df, norm, metrics = build_motion(sessions, p, split)
    metrics["skipped_sessions"] = skipped
    write_table(df, "hand_motion", args.output)
    write_json(norm, args.norm)
    write_json(metrics, args.metrics)
    d = {k: v for k, v in metrics["dropped"].items() if v}
    print(
        f"motion_dataset: {len(sessions)} sessions, {metrics['kept']} of "
        f"{metrics['repetitions_in']} repetitions, dropped {d or 'none'}, {df.height} rows"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """DVC entry: `python -m stages.pipeline.motion_dataset --params params.yaml ...`."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.motion_dataset", argv)


if __name__ == "__main__":
    raise SystemExit(main())
