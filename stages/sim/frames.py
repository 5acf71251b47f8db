"""Per-stream message generators of a session, each with its truth rows computed up front.

Each function returns (messages, truth): messages yields (log_time ns, topic, record) in log
time order, lazily (frames are rendered as the writer pulls them); truth is a polars frame with
the truth-table columns of that stream. Header stamps lie on an integer-ns grid at the stream's
rate; log times add a small transport latency. Under the lab preset (plan.extras["lab"]) camera
stamps jitter, some frames and glove frames are never written (their truth rows stay, dropped),
frames are relit, occluders cross the marker, and JointState comes at a jittery period.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import polars as pl

from stages.core.geometry import FRONTAL, head_angles
from stages.io.records import CameraInfo, CompressedImage, JointState, Record, Text
from stages.kinematics import rokoko, ur5
from stages.sim import effects, face, human, layout, marker, render
from stages.sim.config import SimConfig
from stages.sim.plan import SessionPlan
from stages.sim.robot import JOINT_ORDER, JOINT_PERMUTATION

NS = 1_000_000_000
Messages = Iterator[tuple[int, str, Record]]


def grid(t_end: float, rate_hz: float, offset_ns: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return stamps relative to the session start (int64 ns) and the same in float seconds."""
    n = int(np.floor((t_end - offset_ns / NS) * rate_hz))
    rel = np.round(np.arange(n) * (NS / rate_hz)).astype(np.int64) + offset_ns
    return rel, rel / NS


def camera_info(cam: layout.Camera, stamp: int, log_time: int) -> CameraInfo:
    """Return the CameraInfo of a camera (no distortion)."""
    k = cam.k
    p = np.hstack([k, np.zeros((3, 1))])
    return CameraInfo(
        stamp=stamp,
        log_time=log_time,
        frame_id=cam.frame_id,
        height=cam.height,
        width=cam.width,
        distortion_model="plumb_bob",
        d=(0.0, 0.0, 0.0, 0.0, 0.0),
        k=tuple(float(v) for v in k.ravel()),
        r=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        p=tuple(float(v) for v in p.ravel()),
    )


def _latency(rng: np.random.Generator, n: int, lo_us: int, hi_us: int) -> np.ndarray:
    return rng.integers(lo_us * 1000, hi_us * 1000, size=n).astype(np.int64)


class _Faults:
    """A camera stream's lab faults: stamp jitter, dropped frames, light (none when clean)."""

    def __init__(
        self, plan: SessionPlan, t: np.ndarray, rng: np.random.Generator, offset_s: float = 0.0
    ) -> None:
        lab = plan.extras.get("lab")
        n = t.size
        self.jitter = np.zeros(n, dtype=np.int64)
        self.dropped = np.zeros(n, dtype=bool)
        self.gain = np.ones(n)
        self.offset = np.zeros(n)
        self.lit = lab is not None
        if lab is not None:
            self.jitter = effects.jitter_ns(rng, n, lab.stamp_jitter_ms)
            self.dropped = effects.drop_mask(rng, n, lab.frame_drop_fraction, lab.frame_drop_burst)
            light: effects.Lighting = plan.extras["lighting"]
            self.gain, self.offset = light.gain(t + offset_s), light.offset(t + offset_s)

    def columns(self) -> dict[str, np.ndarray]:
        """Return the truth columns of the faults."""
        return {"dropped": self.dropped, "stamp_error_ns": self.jitter, "light_gain": self.gain}

    def light(self, i: int) -> dict[str, float]:
        """Return frame i's room light as render.finish's gain and offset."""
        return {"gain": float(self.gain[i]), "offset": float(self.offset[i])} if self.lit else {}


def _box(uv: np.ndarray, w: int, h: int) -> tuple[int, int, int, int]:
    lo, hi = np.floor(uv.min(0)), np.ceil(uv.max(0))
    return max(int(lo[0]), 0), max(int(lo[1]), 0), min(int(hi[0]) + 1, w), min(int(hi[1]) + 1, h)


def face_stream(
    plan: SessionPlan, t0: int, cfg: SimConfig, rng: np.random.Generator
) -> tuple[Messages, pl.DataFrame]:
    """Return camera-a images + camera_info and the face truth rows."""
    cam = layout.face_camera()
    p = plan.participant
    rel, t = grid(plan.t_end, cfg.fps)
    stamps = t0 + rel
    logs = stamps + _latency(rng, rel.size, 4_000, 12_000)
    faults = _Faults(plan, t, rng)
    stamps, logs = stamps + faults.jitter, logs + np.maximum(faults.jitter, 0)

    def pose(tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rf = human.face_rotation(p, plan.head_turn(tt))
        return cam.rotation.T @ rf, cam.to_camera(human.face_origin(p, rf))

    r_cf, t_cam = pose(t)
    r_head = r_cf @ FRONTAL
    angles = np.array([head_angles(r) for r in r_head]) if t.size else np.zeros((0, 3))
    nose = face.face_model().vertices_m[1] @ FRONTAL  # canonical nose tip, metres

    def nose_px(tt: np.ndarray) -> np.ndarray:
        r, tc = pose(tt)
        return cam.project(r @ nose + tc)

    blur = nose_px(t + cfg.exposure_s / 2) - nose_px(t - cfg.exposure_s / 2)
    verts = face.face_model().vertices_m
    boxes, frac = [], np.zeros(t.size)
    for i in range(t.size):
        uv = cam.project(verts @ r_head[i].T + t_cam[i])
        frac[i] = np.mean(
            (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
        )
        boxes.append(_box(uv, cam.width, cam.height))
    torso = cam.to_camera(np.array([p.pivot[0], p.pivot[1], p.shoulder[2] + 0.04]))
    truth = pl.DataFrame(
        {
            "stream": "face",
            "time_ns": stamps,
            "head_roll_deg": angles[:, 0],
            "head_pitch_deg": angles[:, 1],
            "head_yaw_deg": angles[:, 2],
            "face_in_view": frac >= 0.98,
            "face_visible": (frac >= 0.98)
            & ~faults.dropped
            & (np.abs(angles[:, 2]) <= cfg.face_max_yaw_deg),
            "face_x_m": t_cam[:, 0],
            "face_y_m": t_cam[:, 1],
            "face_z_m": t_cam[:, 2],
            "blur_px": np.hypot(blur[:, 0], blur[:, 1]),
            **faults.columns(),
        }
    )

    def messages() -> Messages:
        bg = render.wall_background(rng)
        bank = render.NoiseBank(rng, cfg.noise_sigma)
        faces = face.FaceCache()
        for i in range(t.size):
            if faults.dropped[i]:
                continue
            frame = bg.copy()
            faces.draw(frame, r_head[i], t_cam[i], cam.k, torso_m=torso)
            render.blur_region(frame, boxes[i], render.line_kernel(*blur[i]))
            frame = render.finish(
                frame,
                rng=rng,
                noise=bank,
                noise_sigma=cfg.noise_sigma,
                box=boxes[i],
                **faults.light(i),
            )
            s, lg = int(stamps[i]), int(logs[i])
            data = render.encode_jpeg(frame, cfg.jpeg_quality)
            yield lg, cfg.roles.face_image, CompressedImage(s, lg, cam.frame_id, "jpeg", data)
            yield lg, cfg.roles.face_info, camera_info(cam, s, lg)

    return messages(), truth


def hand_stream(
    plan: SessionPlan, t0: int, cfg: SimConfig, rng: np.random.Generator
) -> tuple[Messages, pl.DataFrame]:
    """Return camera-b images + camera_info and the hand truth rows."""
    cam = layout.hand_camera()
    p = plan.participant
    rel, t = grid(plan.t_end, cfg.fps, offset_ns=7_000_000)  # camera-b's clock phase
    stamps = t0 + rel
    logs = stamps + _latency(rng, rel.size, 4_000, 12_000)
    faults = _Faults(plan, t, rng)
    stamps, logs = stamps + faults.jitter, logs + np.maximum(faults.jitter, 0)
    pos = plan.hand_position(t)
    r_base = plan.hand_rotation(t)
    elbow = cam.to_camera(human.elbow_positions(pos, r_base, p.shoulder))
    r_cam = cam.rotation.T @ r_base
    t_cam = cam.to_camera(pos)
    centre = cam.project(t_cam)
    blur = cam.project(cam.to_camera(plan.hand_position(t + cfg.exposure_s / 2))) - cam.project(
        cam.to_camera(plan.hand_position(t - cfg.exposure_s / 2))
    )
    in_view = np.zeros(t.size, dtype=bool)
    bands = _occluders(plan, t, centre, t_cam[:, 2], cfg)
    occluded = np.zeros(t.size)
    for i in range(t.size):
        c = marker.marker_corners_px(r_cam[i], t_cam[i], cam.k, cfg.marker_size_m)
        inside = (c[:, 0] >= 0) & (c[:, 0] < cam.width) & (c[:, 1] >= 0) & (c[:, 1] < cam.height)
        in_view[i] = bool(inside.all() and r_cam[i][:, 2] @ t_cam[i] < 0)
        if i in bands:
            occluded[i] = effects.covered(c, bands[i])
    cosang = -np.sum(r_cam[:, :, 2] * t_cam, axis=1) / np.linalg.norm(t_cam, axis=1)
    view = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    truth = pl.DataFrame(
        {
            "stream": "hand",
            "time_ns": stamps,
            "marker_x_m": pos[:, 0],
            "marker_y_m": pos[:, 1],
            "marker_z_m": pos[:, 2],
            "marker_cam_x_m": t_cam[:, 0],
            "marker_cam_y_m": t_cam[:, 1],
            "marker_cam_z_m": t_cam[:, 2],
            "marker_u_px": centre[:, 0],
            "marker_v_px": centre[:, 1],
            "marker_in_view": in_view,
            "view_angle_deg": view,
            "blur_px": np.hypot(blur[:, 0], blur[:, 1]),
            **faults.columns(),
            "marker_occluded": occluded,
            "marker_visible": in_view
            & ~faults.dropped
            & (occluded == 0)
            & (view <= cfg.marker_max_view_deg),
        }
    )

    def messages() -> Messages:
        bg = render.table_background(rng)
        bank = render.NoiseBank(rng, cfg.noise_sigma)
        for i in range(t.size):
            if faults.dropped[i]:
                continue
            frame = bg.copy()
            box = marker.draw_hand(
                frame,
                r_cam[i],
                t_cam[i],
                cam.k,
                marker_id=cfg.marker_id,
                size_m=cfg.marker_size_m,
                elbow_cam_m=elbow[i],
            )
            if i in bands:
                effects.draw_band(frame, bands[i])
            if box is not None:
                render.blur_region(frame, box, render.line_kernel(*blur[i]))
            frame = render.finish(
                frame,
                rng=rng,
                noise=bank,
                noise_sigma=cfg.noise_sigma,
                box=box or (0, 0, 0, 0),
                **faults.light(i),
            )
            s, lg = int(stamps[i]), int(logs[i])
            data = render.encode_jpeg(frame, cfg.jpeg_quality)
            yield lg, cfg.roles.hand_image, CompressedImage(s, lg, cam.frame_id, "jpeg", data)
            yield lg, cfg.roles.hand_info, camera_info(cam, s, lg)

    return messages(), truth


def joint_stream(
    plan: SessionPlan, t0: int, cfg: SimConfig, rng: np.random.Generator
) -> tuple[Messages, pl.DataFrame]:
    """Return UR5 JointState messages (names in JOINT_ORDER) and the tool0 truth rows."""
    assert plan.robot is not None
    rel, t = grid(plan.t_end, cfg.joint_rate_hz)
    lab = plan.extras.get("lab")
    if lab is not None:  # the controller's clock: a jittery period, each state stamped exactly
        rel = rel + effects.jitter_ns(rng, rel.size, lab.joint_jitter_ms)
        rel, t = rel[rel >= 0], rel[rel >= 0] / NS
    stamps = t0 + rel
    logs = stamps + _latency(rng, rel.size, 200, 1_500)
    q, dq = plan.robot.joints(t)
    tool = ur5.fk(q)
    perm = list(JOINT_PERMUTATION)
    qm, dqm = q[:, perm], dq[:, perm]
    truth = pl.DataFrame(
        {
            "stream": "joints",
            "time_ns": stamps,
            "tool0_x_m": tool[:, 0],
            "tool0_y_m": tool[:, 1],
            "tool0_z_m": tool[:, 2],
            "dropped": np.zeros(t.size, dtype=bool),
        }
    )

    def messages() -> Messages:
        for i in range(t.size):
            s, lg = int(stamps[i]), int(logs[i])
            yield (
                lg,
                cfg.roles.joints,
                JointState(s, lg, JOINT_ORDER, tuple(qm[i].tolist()), tuple(dqm[i].tolist()), ()),
            )

    return messages(), truth


def glove_stream(
    plan: SessionPlan, t0: int, cfg: SimConfig, rng: np.random.Generator
) -> tuple[Messages, pl.DataFrame]:
    """Return Rokoko JSON v3 frames (std_msgs/String) and the Shadow-angle truth rows."""
    rel, t = grid(plan.t_end, cfg.glove_rate_hz, offset_ns=3_000_000)
    logs = t0 + rel + _latency(rng, rel.size, 1_000, 3_000)
    angles = plan.glove.at(t)  # (N, 24) degrees
    lab = plan.extras.get("lab")
    gaps = np.zeros(t.size, dtype=bool)
    if lab is not None:
        gaps = effects.gap_mask(rng, t, lab.glove_gaps_per_min, lab.glove_gap_s)
    truth = pl.DataFrame(
        {
            "stream": "glove",
            "time_ns": logs,
            "shadow_deg": pl.Series(angles).cast(pl.List(pl.Float64)),
            "dropped": gaps,
        }
    )

    def messages() -> Messages:
        chunk = 500
        for a in range(0, t.size, chunk):
            texts = rokoko.encode_frames(
                np.round(angles[a : a + chunk], 4),
                timestamps_s=np.round(t[a : a + chunk], 3),
                actor="glove",
                has_gloves=True,
                fps=cfg.glove_rate_hz,
            )
            for i, text in enumerate(texts, start=a):
                if gaps[i]:
                    continue
                lg = int(logs[i])
                yield lg, cfg.roles.glove, Text(lg, lg, text)

    return messages(), truth


def _occluders(
    plan: SessionPlan, t: np.ndarray, centre: np.ndarray, depth: np.ndarray, cfg: SimConfig
) -> dict[int, np.ndarray]:
    """Return {frame index: occluder band corners (px)} for the plan's occlusion episodes."""
    out: dict[int, np.ndarray] = {}
    f = layout.hand_camera().k[0, 0]
    for tr in plan.trials:
        if "occlusion" not in tr:
            continue
        start, end, angle, width = tr["occlusion"]
        lo, hi = np.searchsorted(t, [start, end])
        for i in range(int(lo), int(hi)):
            side = cfg.marker_size_m * f / max(float(depth[i]), 0.05)  # marker side, px
            ph = (t[i] - start) / (end - start)
            half = 0.5 * width * side
            out[i] = effects.band(centre[i], angle, half, ph, half + side)
    return out
