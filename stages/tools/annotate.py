"""Write one session as an annotated MCAP for Foxglove: frames, overlays, transforms, logs."""

from __future__ import annotations

import argparse
import heapq
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stages.core import geometry, interrupts, outputs, trials
from stages.core.errors import MissingRoleError, ReachcastError
from stages.core.params import from_dict, load_yaml
from stages.core.recordings import session_name
from stages.io import foxglove as fx
from stages.io.reader import open_recording
from stages.io.roles import Roles
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.pipeline import ee_labels, glove, hand_track, head_pose, ingest
from stages.pipeline.evaluate import EvalParams
from stages.pipeline.reach_dataset import ReachDatasetParams
from stages.tools.annotate_features import stored
from stages.tools.annotate_forecast import DEG, Forecast, forecast_layer
from stages.tools.annotate_layers import (
    CameraLayer,
    Msg,
    face_layer,
    hand_layer,
    image_messages,
)

BASE = "base_link"
GLOVE_TOPIC, LOG_TOPIC, TF_TOPIC, SCENE_TOPIC = "/glove/shadow_hand", "/log", "/tf", "/scene"
# the hand's path drawn in each scene update: its last points only, so an update's size (and
# the file's memory) stays bounded however long a trial runs (3 s of a 30 fps camera)
PATH_POINTS = 90
GLOVE_SCHEMA = {
    "title": "reachcast.ShadowHandAngles",
    "type": "object",
    "description": "the 24 Shadow Hand joint angles from the glove stage, degrees (10 fps)",
    "properties": {j: {"type": "number", "description": f"{j}, degrees"} for j in SHADOW_JOINTS},
}
FORECAST_SCHEMA = {
    "title": "reachcast.ShadowHandForecast",
    "type": "object",
    "description": "a forecaster's prediction of the 24 Shadow Hand joint angles 500 ms ahead, "
                   "degrees, logged at the time it predicts",
    "properties": {j: {"type": "number", "description": f"{j}, degrees"} for j in SHADOW_JOINTS},
}
FRACTION_COLOURS = (0.2, 0.5, 1.0)  # predictions: blue, alpha by fraction


class Session(NamedTuple):
    """What one session's layers were built from (a layer absent is None)."""

    head: CameraLayer | None
    hand: CameraLayer | None
    ee: pl.DataFrame | None
    glove: pl.DataFrame | None
    trials: pl.DataFrame  # trial, start_ns, end_ns
    cut: str  # events | automatic | none
    dropped: dict[str, dict[str, int]]  # stage -> {reason: count}
    reused: list[str]  # the stages whose tables came from data/features, not computed


def _section(data: dict[str, Any], cls: type, name: str, path: str) -> Any:
    """Load a params section, its defaults where the file has none."""
    return from_dict(cls, data.get(name) or {}, f"{path}:{name}")


def _optional(fn: Any, *args: Any) -> tuple[pl.DataFrame, dict[str, Any]] | None:
    """Run a stage function; None when the recording lacks the stage's role."""
    try:
        return fn(*args)
    except MissingRoleError:
        return None


def _trial_windows(path: Path, roles: Roles, ing: Any, hand: CameraLayer | None,
                   rp: ReachDatasetParams) -> tuple[pl.DataFrame, str]:  # fmt: skip
    """Return the trial windows (events, else hand-speed movements) and the cut method."""
    tables, _manifest = ingest.ingest(path, roles, ing)
    events = tables.get("trials")
    windows, _problems = trials.pair_events(events if events is not None else pl.DataFrame())
    if windows.height:
        return windows.select("trial", "start_ns", "end_ns"), "events"
    if hand is not None:
        ok = hand.table.filter(pl.col("x").is_not_null())
        t = ok["time_ns"].to_numpy()
        grid, speed = trials.hand_speed(t, ok.select("x", "y", "z").to_numpy(), rp.speed_cut())
        moves = trials.find_movements(grid, speed, rp.speed_cut())
        if moves:
            rows = [(k + 1, m.onset_ns, m.end_ns) for k, m in enumerate(moves)]
            return pl.DataFrame(rows, schema=["trial", "start_ns", "end_ns"], orient="row"), (
                "automatic")  # fmt: skip
    return pl.DataFrame(schema={"trial": pl.Int64, "start_ns": pl.Int64, "end_ns": pl.Int64}), (
        "none")  # fmt: skip


def _tables(path: Path, params: str, recompute: bool) -> dict[str, Any]:
    """Return {command: (table, metrics)} of the stage tables data/features holds up to date."""
    if recompute:
        return {}
    out = {}
    for command in ("head-pose", "hand-track", "ee-labels", "glove"):
        got = stored(path, params, command)
        if got is not None:
            out[command] = got
    return out


def load_session(path: Path, params: str, *, recompute: bool = False) -> Session:
    """Build every layer the recording's roles allow: the stage tables from data/features where
    they are up to date for this recording, params and code (unless `recompute`), else computed
    by the stage functions on the recording."""
    data = load_yaml(params)
    roles = _section(data, Roles, "roles", params)
    hp = _section(data, head_pose.HeadPoseParams, "head_pose", params)
    hpp = _section(data, hand_track.HandTrackParams, "hand_track", params)
    eep = _section(data, ee_labels.EeParams, "ee_labels", params)
    gp = _section(data, glove.GloveParams, "glove", params)
    rp = _section(data, ReachDatasetParams, "reach_dataset", params)
    ing = _section(data, ingest.IngestParams, "ingest", params)
    with open_recording(path) as rec:
        topics = [c.topic for c in rec.channels()]
    have = _tables(path, params, recompute)
    head = face_layer(path, hp, roles, topics, have.get("head-pose"))
    hand = hand_layer(path, hpp, roles, topics, have.get("hand-track"))
    ee = (have.get("ee-labels") or _optional(ee_labels.ee_labels, path, eep, roles)
          if roles.joints in topics else None)  # fmt: skip
    gl = (have.get("glove") or _optional(glove.glove, path, gp, roles)
          if roles.glove in topics else None)  # fmt: skip
    windows, cut = _trial_windows(path, roles, ing, hand, rp)
    metrics = (("head_pose", head.metrics if head else None),
               ("hand_track", hand.metrics if hand else None),
               ("ee_labels", ee[1] if ee else None), ("glove", gl[1] if gl else None))
    dropped = {name: dict(m["dropped"]) for name, m in metrics if m}
    return Session(head, hand, ee[0] if ee else None, gl[0] if gl else None, windows, cut, dropped,
                   sorted(have))


def _camera_tf(layer: CameraLayer, base: str) -> list[Msg]:
    """Return base -> camera transforms: once when fixed, else at each frame time."""
    pose, frame = layer.pose, layer.frame
    if pose is None:
        return []
    t = layer.table["time_ns"].to_numpy()
    times = t[:1] if pose.fixed is not None else t
    mats = pose.at(times)
    return [Msg(int(ti), 0, TF_TOPIC, fx.transform(int(ti), base, frame, m))
            for ti, m in zip(times, mats, strict=True) if np.isfinite(m).all()]  # fmt: skip


def head_transforms(layer: CameraLayer, base: str) -> list[Msg]:
    """Return base -> head at each frame with a face: T_base_cam @ [R(raw angles), head xyz]."""
    if layer.pose is None:
        return []
    df = layer.table.filter(pl.col("face_found"))
    t = df["time_ns"].to_numpy()
    mats = layer.pose.at(t)
    out = []
    for i, row in enumerate(df.iter_rows(named=True)):
        m = np.eye(4)
        m[:3, :3] = geometry.head_rotation(row["roll_raw"], row["pitch_raw"], row["yaw_raw"])
        m[:3, 3] = (row["head_x_m"], row["head_y_m"], row["head_z_m"])
        full = mats[i] @ m
        if np.isfinite(full).all():
            out.append(Msg(int(t[i]), 0, TF_TOPIC, fx.transform(int(t[i]), base, "head", full)))
    return out


def hand_transforms(layer: CameraLayer, base: str) -> list[Msg]:
    """Return base -> hand_marker at each accepted detection: the table's x, y, z."""
    df = layer.table.filter(pl.col("x").is_not_null())
    t = df["time_ns"].to_numpy()
    rot = (layer.pose.at(t)[:, :3, :3] if layer.pose is not None
           else np.tile(np.eye(3), (len(t), 1, 1)))  # fmt: skip
    out = []
    for i, row in enumerate(df.iter_rows(named=True)):
        m = np.eye(4)
        rvec = layer.overlay.get(int(t[i]), {}).get("rvec")
        r_cam = geometry_rodrigues(rvec) if rvec is not None else np.eye(3)
        m[:3, :3] = rot[i] @ r_cam
        m[:3, 3] = (row["x"], row["y"], row["z"])
        out.append(Msg(int(t[i]), 0, TF_TOPIC, fx.transform(int(t[i]), base, "hand_marker", m)))
    return out


def geometry_rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Return the rotation matrix of a Rodrigues vector."""
    import cv2

    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    return np.asarray(r)


def tool_transforms(ee: pl.DataFrame, base: str) -> list[Msg]:
    """Return base -> tool0 per joint state (FK position; orientation not in the labels)."""
    out = []
    for t, x, y, z in ee.select("time_ns", "x", "y", "z").iter_rows():
        m = np.eye(4)
        m[:3, 3] = (x, y, z)
        out.append(Msg(int(t), 0, TF_TOPIC, fx.transform(int(t), base, "tool0", m)))
    return out


def glove_messages(df: pl.DataFrame) -> list[Msg]:
    """Return one JSON message of the 24 angles (degrees) per glove row."""
    cols = [f"{j}_deg" for j in SHADOW_JOINTS]
    out = []
    for row in df.select("time_ns", *cols).iter_rows():
        doc = {j: float(v) for j, v in zip(SHADOW_JOINTS, row[1:], strict=True)}
        out.append(Msg(int(row[0]), 5, GLOVE_TOPIC, doc))
    return out


def forecast_topic(model: str) -> str:
    """Return the channel of a forecaster's 500 ms prediction."""
    return f"/forecast/{model}/500ms"


def forecast_messages(fc: Forecast) -> list[Msg]:
    """Return one JSON message of the 24 predicted angles (degrees) per origin, at its time."""
    topic = forecast_topic(fc.model)
    out = []
    for row in fc.table.select("time_ns", *DEG).iter_rows():
        doc = {j: float(v) for j, v in zip(SHADOW_JOINTS, row[1:], strict=True)}
        out.append(Msg(int(row[0]), 6, topic, doc))
    return out


def load_predictions(models: Path | None, session: str) -> pl.DataFrame | None:
    """Read every model's predictions of this session (seed protocol, first fold); None if none."""
    if models is None or not models.is_dir():
        return None
    frames = []
    for f in sorted(models.glob("*/predictions.parquet")):
        try:
            df = pl.read_parquet(f).filter(pl.col("session") == session)
            if df.height:
                df = df.sort("protocol", "fold")
                first = df.row(0, named=True)
                frames.append(df.filter((pl.col("protocol") == first["protocol"])
                                        & (pl.col("fold") == first["fold"])))  # fmt: skip
        except (OSError, pl.exceptions.PolarsError) as err:  # a column missing included
            raise ReachcastError(f"{f}: cannot read predictions ({err})") from err
    return pl.concat(frames, how="diagonal_relaxed") if frames else None


def scene_messages(s: Session, preds: pl.DataFrame | None, base: str) -> list[Msg]:
    """Return SceneUpdates per trial: the hand's path so far, actual end-point, predictions."""
    if s.hand is None or not s.trials.height:
        return []
    hand = s.hand.table.filter(pl.col("x").is_not_null())
    t_all = hand["time_ns"].to_numpy()
    xyz_all = hand.select("x", "y", "z").to_numpy()
    out: list[Msg] = []
    for trial, start, end in s.trials.select("trial", "start_ns", "end_ns").iter_rows():
        inside = (t_all >= start) & (t_all <= end)
        t, xyz = t_all[inside], xyz_all[inside]
        if not len(t):
            continue
        p = preds.filter(pl.col("trial") == trial) if preds is not None else None
        actual = (p.select("label_x", "label_y", "label_z").row(0) if p is not None and p.height
                  else tuple(xyz[-1]))  # fmt: skip
        for k in range(len(t)):
            frac = (t[k] - start) / max(end - start, 1)
            spheres = [fx.sphere(actual, 0.03, fx.colour(0.1, 0.7, 0.2, 0.9))]
            if p is not None:
                r, g, b = FRACTION_COLOURS
                for f, x, y, z in p.sort("model", "fraction").select(
                    "fraction", "pred_x", "pred_y", "pred_z"
                ).iter_rows():
                    if f <= frac + 1e-9:  # predicted once this much of the trial was seen
                        alpha = 0.3 + 0.7 * f
                        spheres.append(fx.sphere((x, y, z), 0.02, fx.colour(r, g, b, alpha)))
            ent = fx.entity(int(t[k]), base, f"trial-{trial}", spheres,
                            [fx.line(xyz[max(0, k + 1 - PATH_POINTS): k + 1],
                                     fx.colour(1.0, 0.6, 0.0))] if k else [],
                            {"trial": str(trial), "cut": s.cut})  # fmt: skip
            out.append(Msg(int(t[k]), 3, SCENE_TOPIC, fx.SceneUpdate(entities=[ent])))
    return out


def log_messages(s: Session, t0: int) -> list[Msg]:
    """Return Log lines: trial starts and ends, every dropped or rejected row with its reason."""
    out: list[Msg] = []
    for trial, start, end in s.trials.select("trial", "start_ns", "end_ns").iter_rows():
        out.append(Msg(int(start), 4, LOG_TOPIC, fx.log(int(start), fx.INFO, "trials",
                                                        f"trial {trial} start ({s.cut})")))
        out.append(Msg(int(end), 4, LOG_TOPIC, fx.log(int(end), fx.INFO, "trials",
                                                      f"trial {trial} end ({s.cut})")))
    for stage, reasons in sorted(s.dropped.items()):
        for reason, n in sorted(reasons.items()):
            out.append(Msg(t0, 4, LOG_TOPIC, fx.log(t0, fx.WARNING, stage,
                                                    f"{n} row(s) dropped: {reason}")))
    for layer in (s.head, s.hand):
        if layer is None:
            continue
        for t, reason in layer.drops:
            out.append(Msg(t, 4, LOG_TOPIC, fx.log(t, fx.WARNING, layer.stage,
                                                   f"frame dropped: {reason}")))
        flag = "jump" if layer.stage == "head_pose" else "rejected"
        why = "head pose jump" if flag == "jump" else "rejected by the speed limit"
        for (t,) in layer.table.filter(pl.col(flag)).select("time_ns").iter_rows():
            out.append(Msg(int(t), 4, LOG_TOPIC, fx.log(int(t), fx.WARNING, layer.stage,
                                                        f"row {why}")))
    return out


def session_messages(s: Session, preds: pl.DataFrame | None, base: str = BASE,
                     fc: Forecast | None = None) -> list[Msg]:  # fmt: skip
    """Return every non-image message, sorted by (time, channel rank, arrival)."""
    msgs: list[Msg] = []
    for layer in (s.head, s.hand):
        if layer is not None:
            msgs += _camera_tf(layer, base)
            msgs += layer.annotations
    if s.head is not None:
        msgs += head_transforms(s.head, base)
    if s.hand is not None:
        msgs += hand_transforms(s.hand, base)
    if s.ee is not None:
        msgs += tool_transforms(s.ee, base)
    if s.glove is not None:
        msgs += glove_messages(s.glove)
    if fc is not None:
        msgs += forecast_messages(fc)
    msgs += scene_messages(s, preds, base)
    starts = [int(m.time_ns) for m in msgs]
    t0 = min([*starts, *s.trials["start_ns"].to_list()]) if (starts or s.trials.height) else 0
    msgs += log_messages(s, t0)
    return sorted(msgs, key=lambda m: (m.time_ns, m.rank))


def write_mcap(path: Path, recording: Path, s: Session, msgs: list[Msg], *, images: bool) -> None:
    """Write the messages, merged in time order with the camera frames when `images`."""
    streams: list[Iterator[Msg]] = [iter(msgs)]
    if images:
        for layer in (s.head, s.hand):
            if layer is not None:
                streams.append(image_messages(recording, layer))
    f, w = fx.open_writer(path)
    last: dict[str, int] = {}
    try:
        for m in heapq.merge(*streams, key=lambda m: (m.time_ns, m.rank)):
            interrupts.check()  # a held SIGINT/SIGTERM ends the write here, between messages
            if m.time_ns < last.get(m.topic, m.time_ns):
                continue  # an out-of-order frame: channels stay monotonic
            last[m.topic] = m.time_ns
            if isinstance(m.msg, dict) and m.topic.startswith("/forecast/"):
                w.json(m.topic, m.time_ns, m.msg, "reachcast.ShadowHandForecast", FORECAST_SCHEMA)
            elif isinstance(m.msg, dict):
                w.json(m.topic, m.time_ns, m.msg, "reachcast.ShadowHandAngles", GLOVE_SCHEMA)
            else:
                w.proto(m.topic, m.time_ns, m.msg)
        w.finish()
    finally:
        f.close()


def annotate(recording: Path, out: Path, params: str, *, images: bool = True,
             models: Path | None = None, datasets: Path = Path("data/datasets"),
             forecaster: str | None = None, recompute: bool = False) -> dict[str, Any]:  # fmt: skip
    """Build the session's layers and write the annotated MCAP; return a summary."""
    s = load_session(recording, params, recompute=recompute)
    name = session_name(recording)
    preds = load_predictions(models, name)
    ep = _section(load_yaml(params), EvalParams, "evaluate", params)
    fc = (forecast_layer(s.glove, name, models=models, datasets=datasets, name=forecaster,
                         evaluate_first=ep.first_origin)
          if models is not None else None)  # fmt: skip
    msgs = session_messages(s, preds, fc=fc)
    st = outputs.current()
    if st is not None:
        st.add(out, lambda tmp: write_mcap(tmp, recording, s, msgs, images=images))
    else:
        with outputs.Staged() as own:
            own.add(out, lambda tmp: write_mcap(tmp, recording, s, msgs, images=images))
    counts = Counter(m.topic for m in msgs)
    return {"layers": [n for n, v in (("head", s.head), ("hand", s.hand), ("ee", s.ee),
                                      ("glove", s.glove)) if v is not None],
            "messages": dict(sorted(counts.items())), "cut": s.cut,
            "predictions": preds is not None, "reused": s.reused,
            "forecast": f"{fc.model} ({fc.setting})" if fc is not None else None}  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """`reachcast annotate SESSION -o OUT.mcap [--no-images] [--forecaster NAME] [--recompute]`."""
    summary = annotate(args.recording, args.output, args.params, images=args.images,
                       models=args.models, datasets=args.datasets, forecaster=args.forecaster,
                       recompute=getattr(args, "recompute", False))  # fmt: skip
    reused = ", ".join(summary["reused"]) or "none (computed from the recording)"
    print(f"annotate: layers {', '.join(summary['layers']) or 'none'}, trials cut by "
          f"{summary['cut']}, forecast {summary['forecast'] or 'none'}, tables read from "
          f"data/features: {reused} -> {args.output}")
    return 0
