"""Rokoko glove frames -> the 24 Shadow Hand joint angles at 10 fps, in degrees and normalized.

Each JSON frame is parsed and mapped to Table 2's joints (stages/kinematics/rokoko.py); frames
that cannot be used are dropped and counted by reason, never guessed. The kept series is split
at gaps longer than max_gap_s; each segment is unwrapped (period 360 degrees), interpolated onto
the input-rate grid, low-pass filtered and decimated by scipy's resample_poly (zero-phase Kaiser
FIR, cutoff at the output Nyquist rate) onto the output grid, whose times are multiples of the
output period in integer ns. The table holds both the degrees and degrees / scale_deg (the
report's normalization). Z-scoring needs statistics of the training split, so it belongs to the
dataset stage (motion_dataset.normalization), which works from the _deg columns.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from scipy.signal import resample_poly

from stages.core.errors import MissingRoleError, ParamsError
from stages.core.params import choice, positive
from stages.io.base import salvage_seen
from stages.io.reader import open_recording
from stages.io.records import Text
from stages.io.roles import Roles, message_time
from stages.kinematics import rokoko
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.runner import RecordingStage

DUPLICATE = "duplicate_time"
SHORT = "short_segment"  # a segment too short to hold one output sample
_NS = 1_000_000_000


@dataclass(frozen=True)
class GloveParams:
    """params.yaml `glove` (see the comments there)."""

    hand: str = choice("right", "left")
    actor: str = ""
    norm_tol: float = positive(1e-3)
    input_rate_hz: float = positive(100.0)
    output_rate_hz: float = positive(10.0)
    max_gap_s: float = positive(0.05)
    scale_deg: float = positive(360.0)

    def periods_ns(self) -> tuple[int, int]:
        """Return (input, output) periods in integer ns; raise ParamsError if they do not nest."""
        step_in, step_out = _NS / self.input_rate_hz, _NS / self.output_rate_hz
        if self.hand not in ("right", "left"):
            raise ParamsError(f"glove.hand must be right or left, got {self.hand!r}")
        if step_in != round(step_in) or step_out != round(step_out) or step_out % step_in:
            raise ParamsError(
                "glove: input_rate_hz / output_rate_hz must be an integer and both periods "
                f"whole nanoseconds (got {self.input_rate_hz} and {self.output_rate_hz} Hz)"
            )
        return int(step_in), int(step_out)


_BLOCK = 4096  # frames converted to angles at a time


def parse_frames(
    frames: Iterable[str | bytes], p: GloveParams
) -> tuple[np.ndarray, np.ndarray, Counter[str]]:
    """Return (indices of usable frames, their (K, 24) angles in degrees, {reason: dropped})."""
    drops: Counter[str] = Counter()
    kept: list[int] = []
    quats: list[np.ndarray] = []
    blocks: list[np.ndarray] = []  # angles of converted blocks: memory stays bounded per block
    hand: Any = p.hand
    for i, text in enumerate(frames):
        got = rokoko.parse_frame(text, hand=hand, actor=p.actor or None, norm_tol=p.norm_tol)
        if isinstance(got, str):
            drops[got] += 1
            continue
        kept.append(i)
        quats.append(got)
        if len(quats) == _BLOCK:
            blocks.append(rokoko.to_shadow(np.stack(quats), hand=hand))
            quats = []
    if quats:
        blocks.append(rokoko.to_shadow(np.stack(quats), hand=hand))
    if not blocks:
        return np.zeros(0, dtype=np.int64), np.zeros((0, len(SHADOW_JOINTS))), drops
    return np.array(kept), np.concatenate(blocks), drops


def segments(times_ns: np.ndarray, max_gap_ns: int) -> list[slice]:
    """Return slices of sorted times, split where neighbours are more than max_gap_ns apart."""
    cuts = np.flatnonzero(np.diff(times_ns) > max_gap_ns) + 1
    bounds = [0, *cuts.tolist(), len(times_ns)]
    return [slice(a, b) for a, b in pairwise(bounds) if b > a]


def resample_segment(
    times_ns: np.ndarray, deg: np.ndarray, step_in: int, step_out: int
) -> tuple[np.ndarray, np.ndarray]:
    """Return (grid ns, (M, 24) deg) of one gap-free segment: unwrap, interpolate, decimate.

    The grid starts at the first multiple of step_out at or after the first frame and ends at or
    before the last frame; M is 0 when the segment holds no output time.
    """
    first = -(-int(times_ns[0]) // step_out) * step_out
    last = int(times_ns[-1]) // step_in * step_in
    if last < first:
        return np.zeros(0, dtype=np.int64), np.zeros((0, deg.shape[1]))
    fine = np.arange(first, last + 1, step_in, dtype=np.int64)
    rel_t = (times_ns - times_ns[0]).astype(np.float64)  # exact below 2**53 ns (104 days)
    rel_g = (fine - times_ns[0]).astype(np.float64)
    unwrapped = np.unwrap(deg, period=360.0, axis=0)
    x = np.stack([np.interp(rel_g, rel_t, unwrapped[:, j]) for j in range(deg.shape[1])], 1)
    factor = step_out // step_in
    filtered = factor > 1 and len(x) > 1  # one sample: nothing to filter, a line fit undefined
    y = resample_poly(x, 1, factor, axis=0, padtype="line") if filtered else x
    return first + np.arange(len(y), dtype=np.int64) * step_out, np.asarray(y)


def glove_table(
    times_ns: np.ndarray, frames: Sequence[str | bytes], p: GloveParams
) -> tuple[pl.DataFrame, dict[str, int]]:
    """Return the glove table (schemas/glove.yaml) of frames at times (N,) ns, and drop counts.

    Books balance: len(frames) = frames used + sum(drops.values()).
    """
    t_all = np.asarray(times_ns, dtype=np.int64)
    if len(t_all) != len(frames):
        raise ParamsError(f"glove_table: {len(t_all)} times for {len(frames)} frames")
    idx, deg, drops = parse_frames(frames, p)
    return angles_table(t_all, idx, deg, drops, p)


def angles_table(
    t_all: np.ndarray, idx: np.ndarray, deg: np.ndarray, drops: Counter[str], p: GloveParams
) -> tuple[pl.DataFrame, dict[str, int]]:
    """Return the glove table from parsed frames: times (N,) ns, kept indices, (K, 24) degrees."""
    step_in, step_out = p.periods_ns()
    t = t_all[idx]
    order = np.argsort(t, kind="stable")
    t, deg = t[order], deg[order]
    unique = np.ones(len(t), dtype=bool)
    unique[1:] = t[1:] != t[:-1]
    drops[DUPLICATE] += int((~unique).sum())
    t, deg = t[unique], deg[unique]
    grids: list[np.ndarray] = []
    values: list[np.ndarray] = []
    seg_ids: list[np.ndarray] = []
    for s in segments(t, round(p.max_gap_s * _NS)):
        g, v = resample_segment(t[s], deg[s], step_in, step_out)
        if len(g) == 0:
            drops[SHORT] += s.stop - s.start
            continue
        seg_ids.append(np.full(len(g), len(grids), dtype=np.int32))
        grids.append(g)
        values.append(v)
    grid = np.concatenate(grids) if grids else np.zeros(0, dtype=np.int64)
    val = np.concatenate(values) if values else np.zeros((0, len(SHADOW_JOINTS)))
    cols: dict[str, Any] = {
        "time_ns": pl.Series(grid, dtype=pl.Int64),
        "segment": pl.Series(np.concatenate(seg_ids) if seg_ids else [], dtype=pl.Int32),
    }
    cols.update({f"{j}_deg": val[:, k] for k, j in enumerate(SHADOW_JOINTS)})
    cols.update({j: val[:, k] / p.scale_deg for k, j in enumerate(SHADOW_JOINTS)})
    df = pl.DataFrame(cols, schema={**{c: pl.Float64 for c in cols}, "time_ns": pl.Int64,
                                    "segment": pl.Int32})  # fmt: skip
    return df, {k: v for k, v in sorted(drops.items()) if v}


def read_glove(path: Path, roles: Roles) -> tuple[np.ndarray, list[str], Counter[str]]:
    """Return (times ns, JSON frames, drop counts) of the glove role of a recording."""
    drops: Counter[str] = Counter()
    times: list[int] = []
    frames: list[str] = []
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
        if roles.glove not in topics:
            raise MissingRoleError(path, "glove", roles.glove, topics)
        for raw, record, error in rec.decoded([roles.glove]):
            if not isinstance(record, Text):
                drops[error or f"unexpected type {raw.msgtype}"] += 1
                continue
            times.append(message_time(record.stamp, raw.log_time, roles.time_source))
            frames.append(record.data)
    return np.array(times, dtype=np.int64), frames, drops


def read_parsed(
    path: Path, roles: Roles, p: GloveParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Counter[str], Counter[str]]:
    """Parse the glove role while it streams (only the bone rotations are kept, not the JSON).

    Return (times ns of every String frame, indices of usable frames, their (K, 24) degrees,
    parse drops, read drops).
    """
    read_drops: Counter[str] = Counter()
    times: list[int] = []
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
        if roles.glove not in topics:
            raise MissingRoleError(path, "glove", roles.glove, topics)

        def texts() -> Iterator[str]:
            for raw, record, error in rec.decoded([roles.glove]):
                if not isinstance(record, Text):
                    read_drops[error or f"unexpected type {raw.msgtype}"] += 1
                    continue
                times.append(message_time(record.stamp, raw.log_time, roles.time_source))
                yield record.data

        idx, deg, drops = parse_frames(texts(), p)
    return np.array(times, dtype=np.int64), idx, deg, drops, read_drops


def glove(path: Path, p: GloveParams, roles: Roles) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Run the stage on one recording; return (table, metrics)."""
    times, idx, deg, parse_drops, read_drops = read_parsed(path, roles, p)
    df, drops = angles_table(times, idx, deg, parse_drops, p)
    dropped = dict(sorted((read_drops + Counter(drops)).items()))
    n_in = len(times) + sum(read_drops.values())
    metrics = {
        "recording": str(path),
        "hand": p.hand,
        "frames_in": n_in,
        "frames_used": n_in - sum(dropped.values()),
        "dropped": dropped,
        "rows_out": df.height,
        "segments": int(df["segment"].max() + 1) if df.height else 0,  # type: ignore[operator]
        "output_rate_hz": p.output_rate_hz,
        "salvage": salvage_seen(path),  # what reading a damaged file lost
    }
    return df, metrics


def _check(p: GloveParams, where: str) -> None:
    try:
        p.periods_ns()
    except ParamsError as err:
        raise ParamsError(f"{where}: {err}") from err


def _summary(df: pl.DataFrame, m: dict[str, Any], p: GloveParams) -> str:
    return (f"glove: {m['frames_used']} of {m['frames_in']} frames, {m['rows_out']} rows at "
            f"{p.output_rate_hz:g} fps")


# `reachcast glove RECORDING -o OUT.parquet` (+ OUT.metrics.json); stages/runner.py
STAGE = RecordingStage("glove", GloveParams, "glove", glove, _summary, _check)
