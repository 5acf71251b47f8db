"""Simulate one session: plan it, render its frames, write the MCAP and the truth table.

Every random draw comes from numpy Generators seeded from (seed, session name) (and, for the
participant's traits, from (seed, participant)), so a session's bytes do not depend on which
worker runs it or in what order.
"""

from __future__ import annotations

import heapq
import json
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stages.core.geometry import matrix_to_quat
from stages.core.schema import load_schema, write_table
from stages.io.records import CompressedImage, Record, Text, TFMessage, Transform
from stages.io.writer import RecordingWriter
from stages.sim import effects, human, lab, layout
from stages.sim.config import SimConfig
from stages.sim.frames import face_stream, glove_stream, hand_stream, joint_stream
from stages.sim.plan import PlanParams, SessionPlan, plan_pose_session, plan_reach_session
from stages.sim.portable import portable_opencv
from stages.sim.prefetch import prefetch

NS = 1_000_000_000
CAMERA_STREAMS = ("face", "hand")  # the streams that render images


@dataclass(frozen=True)
class SessionSpec:
    """One session to simulate."""

    name: str  # "p01-reach" or "p01-poses"
    kind: str  # "reach" or "poses"
    participant: int  # 1-based
    trials: int = 0  # reaching trials (reach)
    poses: int = 0  # poses (poses)
    repetitions: int = 0  # repetitions of each pose (poses)


def session_rngs(seed: int, name: str, n: int) -> list[np.random.Generator]:
    """Return n independent Generators for a session, from (seed, crc32(name))."""
    ss = np.random.SeedSequence([seed, zlib.crc32(name.encode())])
    return [np.random.default_rng(s) for s in ss.spawn(n)]


def participant_of(seed: int, index: int) -> human.Participant:
    """Return participant `index`'s traits (the same in both of their sessions)."""
    return human.draw_participant(np.random.default_rng([seed, 7919, index]), index)


def tf_static(stamp: int) -> TFMessage:
    """Return base_link -> camera_a_optical and camera_b_optical."""
    tfs = []
    for cam in (layout.face_camera(), layout.hand_camera()):
        q = matrix_to_quat(cam.rotation)
        tfs.append(
            Transform(
                stamp=stamp,
                parent=layout.BASE_FRAME,
                child=cam.frame_id,
                translation=(
                    float(cam.position[0]),
                    float(cam.position[1]),
                    float(cam.position[2]),
                ),
                rotation=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            )
        )
    return TFMessage(stamp=stamp, log_time=stamp, transforms=tuple(tfs))


def _trial_events(plan: SessionPlan, t0: int, rng: np.random.Generator) -> list[tuple[int, Text]]:
    out = []
    for tr in plan.trials:
        for event, key in (("start", "start_s"), ("end", "end_s")):
            msg: dict[str, Any] = {"trial": tr["trial"], "event": event}
            if "pose" in tr:
                msg["pose"], msg["repetition"] = tr["pose"], tr["repetition"]
            log = t0 + round(tr[key] * NS) + int(rng.integers(100_000, 1_000_000))
            out.append((log, Text(stamp=log, log_time=log, data=json.dumps(msg))))
    return out


def _trial_rows(
    plan: SessionPlan, session: str, events: list[tuple[int, Text]], t0: int
) -> pl.DataFrame:
    """Return one truth row per trial; t0 is the session start (int ns)."""
    starts = {json.loads(t.data)["trial"]: log for log, t in events if '"start"' in t.data}
    ends = {json.loads(t.data)["trial"]: log for log, t in events if '"end"' in t.data}
    rows = []
    p = plan.participant
    for tr in plan.trials:
        row: dict[str, Any] = {
            "session": session,
            "stream": "trial",
            "time_ns": starts[tr["trial"]],
            "trial": tr["trial"],
            "trial_end_ns": ends[tr["trial"]],
            "head_gain": p.head_gain,
            "head_deadzone_deg": p.deadzone_deg,
            "pose": tr.get("pose"),
            "repetition": tr.get("repetition"),
        }
        if "onset_s" in tr:
            row.update(
                {
                    "head_onset_ns": t0 + round(tr["head_onset_s"] * NS),
                    "reach_onset_ns": t0 + round(tr["onset_s"] * NS),
                    "reach_end_ns": t0 + round(tr["reach_end_s"] * NS),
                    "label_x_m": tr["label"][0],
                    "label_y_m": tr["label"][1],
                    "label_z_m": tr["label"][2],
                    "end_x_m": tr["end_point"][0],
                    "end_y_m": tr["end_point"][1],
                    "end_z_m": tr["end_point"][2],
                    "robot_moved": tr["robot_moved"],
                    "corrective": tr["corrective"],
                    "gaze_yaw_deg": tr["gaze_yaw_deg"],
                    "gaze_pitch_deg": tr["gaze_pitch_deg"],
                    "head_turn_yaw_deg": tr["head_yaw_deg"],
                    "head_turn_pitch_deg": tr["head_pitch_deg"],
                }
            )
        rows.append(row)
    return pl.DataFrame(rows, infer_schema_length=None)


def _conform(frames: list[pl.DataFrame]) -> pl.DataFrame:
    """Concatenate per-stream frames into the truth schema (absent columns null)."""
    schema = load_schema("truth").polars()
    parts = []
    for f in frames:
        cols = [
            (pl.col(c).cast(dt) if c in f.columns else pl.lit(None, dtype=dt)).alias(c)
            for c, dt in schema.items()
        ]
        parts.append(f.select(cols))
    return pl.concat(parts, how="vertical")


def _assign_trials(df: pl.DataFrame, trials: pl.DataFrame) -> pl.DataFrame:
    """Fill `trial` for stream rows whose time lies within a trial's start..end."""
    starts = trials["time_ns"].to_numpy()
    ends = trials["trial_end_ns"].to_numpy()
    ids = trials["trial"].to_numpy()
    t = df["time_ns"].to_numpy()
    i = np.searchsorted(starts, t, side="right") - 1
    ok = (i >= 0) & (t <= ends[np.clip(i, 0, None)]) if ids.size else np.zeros(t.size, bool)
    trial = np.where(ok, ids[np.clip(i, 0, max(ids.size - 1, 0))] if ids.size else 0, 0)
    return df.with_columns(
        pl.Series("trial", trial, dtype=pl.Int64).replace(0, None).alias("trial")
    )


def plan_of(
    spec: SessionSpec, cfg: SimConfig, rngs: list[np.random.Generator] | None = None
) -> SessionPlan:
    """Return the session's plan (with the lab preset's behaviour, light and faults, if any)."""
    # the first six Generators are the clean preset's; the lab preset adds its own two
    rngs = rngs or session_rngs(cfg.seed, spec.name, 6 if cfg.lab is None else 8)
    rng_plan = rngs[0]
    who = participant_of(cfg.seed, spec.participant)
    lp = cfg.lab
    if spec.kind == "reach":
        pp = PlanParams(cfg.robot_moved_fraction, cfg.corrective_fraction)
        if lp is not None:
            traits = lab.traits_of(cfg.seed, spec.participant, lp)
            pp = PlanParams(
                cfg.robot_moved_fraction,
                cfg.corrective_fraction,
                reach_min_s=lp.reach_s[0],
                reach_max_s=lp.reach_s[1],
                speed=traits.speed,
            )
        plan = plan_reach_session(rng_plan, who, spec.trials, pp)
        if lp is not None:
            lab.perturb_reach_plan(plan, rngs[6], lp, traits)
    elif spec.kind == "poses":
        plan = plan_pose_session(rng_plan, who, spec.poses, spec.repetitions)
    else:
        raise ValueError(f"unknown session kind {spec.kind!r}")
    if lp is not None:
        plan.extras["lab"] = lp
        plan.extras["lighting"] = effects.Lighting(
            rngs[7],
            plan.t_end + 1.0,
            drift=lp.light_drift,
            offset=lp.light_offset,
            steps_per_min=lp.light_steps_per_min,
            step=lp.light_step,
            flicker_depth=lp.flicker_depth,
            mains_hz=lp.mains_hz,
            exposure_s=cfg.exposure_s,
        )
    return plan


@dataclass
class SessionStreams:
    """A session's plan and its message streams (lazy), each with its truth rows."""

    plan: SessionPlan
    t0: int  # session start, int ns since the Unix epoch
    events: list[tuple[int, Text]]  # the /trial events
    streams: dict[str, Iterator[tuple[int, str, Record]]]  # name -> (log ns, topic, record)
    truth: list[pl.DataFrame]


def session_streams(spec: SessionSpec, cfg: SimConfig) -> SessionStreams:
    """Plan a session and return its streams: tf_static, trial, glove (+ joints, face, hand)."""
    rngs = session_rngs(cfg.seed, spec.name, 6 if cfg.lab is None else 8)
    _, rng_events, rng_a, rng_b, rng_j, rng_g = rngs[:6]
    plan = plan_of(spec, cfg, rngs)
    t0 = (
        cfg.start_unix_s + 86_400 * spec.participant + (0 if spec.kind == "reach" else 7_200)
    ) * NS
    events = _trial_events(plan, t0, rng_events)
    out = SessionStreams(plan, t0, events, {}, [])
    out.streams["tf_static"] = iter([(t0, cfg.roles.tf_static, tf_static(t0))])
    out.streams["trial"] = iter([(log, cfg.roles.trials, rec) for log, rec in events])
    out.streams["glove"], glove_truth = glove_stream(plan, t0, cfg, rng_g)
    out.truth.append(glove_truth)
    if spec.kind == "reach":
        out.streams["joints"], j_truth = joint_stream(plan, t0, cfg, rng_j)
        out.streams["face"], a_truth = face_stream(plan, t0, cfg, rng_a)
        out.streams["hand"], b_truth = hand_stream(plan, t0, cfg, rng_b)
        out.truth += [j_truth, a_truth, b_truth]
    return out


def simulate_session(
    spec: SessionSpec,
    cfg: SimConfig,
    out_dir: Path,
    *,
    threads: bool = True,
    on_image: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Write out_dir/<name>.mcap and out_dir/truth/<name>.parquet; return a summary.

    `on_image` is called after each camera image is written (progress; it changes nothing).

    The same bytes on every x86-64 machine: OpenCV draws with its baseline code on one thread
    (stages.sim.portable). With `threads`, each camera stream renders in its own thread
    (stages.sim.prefetch): the same bytes; a session alone on 2 cores took a third less wall
    time and 8 % more CPU time, and the whole sample (2 sessions side by side, 5 with cameras)
    took as long as with threads only for the fifth one (206 s against 204).
    """
    with portable_opencv():
        return _simulate_session(spec, cfg, out_dir, threads, on_image)


def _simulate_session(
    spec: SessionSpec,
    cfg: SimConfig,
    out_dir: Path,
    threads: bool,
    on_image: Callable[[], None] | None,
) -> dict[str, Any]:
    ss = session_streams(spec, cfg)
    plan, t0, events, truth = ss.plan, ss.t0, ss.events, ss.truth

    def keyed(
        rank: int, items: Iterator[tuple[int, str, Record]]
    ) -> Iterator[tuple[int, int, int, str, Record]]:
        for seq, (log, topic, rec) in enumerate(items):
            yield log, rank, seq, topic, rec

    # each camera stream renders in its own thread (stages.sim.prefetch): same bytes, two cores
    threaded = {k: prefetch(v) for k, v in ss.streams.items() if threads and k in CAMERA_STREAMS}
    # ties in log time go in this order (the rank), then in each stream's own order
    streams = [
        keyed(rank, threaded.get(name, items))
        for rank, (name, items) in enumerate(ss.streams.items())
    ]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{spec.name}.mcap"
    tmp = path.with_suffix(".mcap.tmp")
    counts: dict[str, int] = {}
    try:
        with RecordingWriter(tmp) as w:
            for log, _rank, _seq, topic, rec in heapq.merge(*streams):
                w.write(topic, rec, log_time=log)
                counts[topic] = counts.get(topic, 0) + 1
                if on_image is not None and isinstance(rec, CompressedImage):
                    on_image()
    finally:
        for gen in threaded.values():
            gen.close()  # stops a producer thread whose stream was not read to the end
    tmp.replace(path)
    trials = _trial_rows(plan, spec.name, events, t0)
    table = _conform([f.with_columns(pl.lit(spec.name).alias("session")) for f in truth] + [trials])
    streams_only = table.filter(pl.col("stream") != "trial")
    table = pl.concat(
        [_assign_trials(streams_only, trials), table.filter(pl.col("stream") == "trial")]
    )
    write_table(table, "truth", out_dir / "truth" / f"{spec.name}.parquet")
    return {
        "session": spec.name,
        "duration_s": round(plan.t_end, 3),
        "messages": counts,
        "bytes": path.stat().st_size,
    }
