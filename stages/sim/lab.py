"""The `lab` preset: what makes real recordings hard, as params and as changes to a session plan.

`LabParams` is params.yaml `sample.lab`. Participants differ in speed, path curvature and how often
they correct (`LabTraits`); `perturb_reach_plan` adds, after the clean plan is drawn and from its
own generator, curved paths, extra corrections, the hand turning the marker away and the head
turning past 45 degrees toward far targets. Every added sub-movement comes in a pair that sums to
zero, so each trial's end point, label and timing stay those of the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stages.core.params import at_least, fraction, param, positive
from stages.sim.plan import SessionPlan


@dataclass(frozen=True)
class LabParams:
    """params.yaml `sample.lab`: the effects of the lab preset (comments in params.yaml)."""

    frame_drop_fraction: float = fraction(lt=0.5)  # camera frames never written
    frame_drop_burst: float = at_least(1.0)  # mean frames per run of dropped frames
    stamp_jitter_ms: float = at_least(0.0, le=5.0)  # camera header stamp jitter, 1 sigma
    joint_jitter_ms: float = at_least(0.0, le=1.0)  # JointState sampling-time jitter, 1 sigma
    glove_gaps_per_min: float = at_least(0.0)  # glove stream dropouts per minute
    glove_gap_s: tuple[float, float] = param(gt=0, le=10, length=2)  # gap length range
    occluded_reach_fraction: float = fraction()  # reaches in which something hides the marker
    occlusion_s: tuple[float, float] = param(gt=0, le=5, length=2)  # occlusion length range
    turned_reach_fraction: float = fraction()  # reaches in which the hand turns the marker away
    turn_deg: tuple[float, float] = param(ge=0, le=120, length=2)  # marker normal from vertical
    far_gaze_deg: float = at_least(0.0, le=90.0)  # |gaze yaw| that makes a target "far"
    far_yaw_fraction: float = fraction()  # far-target reaches with the head turned past 45 deg
    far_yaw_deg: tuple[float, float] = param(ge=0, le=90, length=2)  # world head yaw range then
    light_drift: float = at_least(0.0, le=0.5)  # slow illumination gain drift, 1 sigma
    light_offset: float = at_least(0.0, le=50.0)  # slow black-level drift, grey levels, 1 sigma
    light_steps_per_min: float = at_least(0.0)  # lights switched, blinds moved
    light_step: float = at_least(0.0, le=0.8)  # relative size of such a step
    flicker_depth: float = fraction()  # percent flicker of the room light / 100
    mains_hz: float = positive()  # light flickers at twice this
    exposure_s: float = param(gt=0, le=0.1)  # shutter time (replaces sample.exposure_s)
    speed_sigma: float = at_least(0.0, le=1.0)  # log-normal spread of participant reach speed
    reach_s: tuple[float, float] = param(gt=0, le=5, length=2)  # reach duration clip range
    curvature: tuple[float, float] = param(ge=0, le=0.5, length=2)  # path bulge / length range
    corrective: tuple[float, float] = param(ge=0, le=1, length=2)  # extra-correction share range
    marker_max_view_deg: float = at_least(0.0, le=90.0)  # truth: marker "visible" up to this
    face_max_yaw_deg: float = at_least(0.0, le=90.0)  # truth: face "visible" up to this |yaw|


@dataclass(frozen=True)
class LabTraits:
    """How one participant moves under the lab preset."""

    speed: float  # reach durations are divided by this
    curvature: float  # peak path deviation as a share of the path length
    corrective: float  # share of reaches with an added correction
    bulge_up: float = field(default=0.5)  # share of the bulge that goes up (the rest sideways)


def traits_of(seed: int, index: int, lab: LabParams) -> LabTraits:
    """Return participant `index`'s lab traits (their own generator: the clean traits stay)."""
    rng = np.random.default_rng([seed, 7920, index])
    speed = float(np.clip(np.exp(rng.normal(0.0, lab.speed_sigma)), 0.6, 1.6))
    return LabTraits(
        speed=speed,
        curvature=float(rng.uniform(*lab.curvature)),
        corrective=float(rng.uniform(*lab.corrective)),
        bulge_up=float(rng.uniform(0.2, 0.8)),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v / (np.linalg.norm(v) + 1e-12))


def _curve(plan: SessionPlan, tr: dict[str, Any], traits: LabTraits, side: float) -> None:
    """Bow the primary reach of `tr` sideways and up by traits.curvature of its length."""
    assert plan.hand is not None
    onset, dur = tr["onset_s"], tr["reach_s"]
    a = plan.hand.at(np.array([onset]))[0]
    b = plan.hand.at(np.array([onset + dur]))[0]
    path = b - a
    length = float(np.linalg.norm(path))
    if length < 0.05:
        return
    lateral = _unit(np.cross(path, np.array([0.0, 0.0, 1.0]))) * side
    up = _unit(np.cross(lateral, path))
    up *= np.sign(up[2]) or 1.0
    bow = _unit((1 - traits.bulge_up) * lateral + traits.bulge_up * up)
    bulge = traits.curvature * length * bow
    plan.hand.add(onset + 0.1 * dur, 0.4 * dur, bulge)
    plan.hand.add(onset + 0.5 * dur, 0.45 * dur, -bulge)


def _correct(plan: SessionPlan, tr: dict[str, Any], rng: np.random.Generator) -> None:
    """Add an overshoot and its correction inside the primary reach (the end point stays)."""
    assert plan.hand is not None
    onset, dur = tr["onset_s"], tr["reach_s"]
    err = _unit(rng.normal(0.0, 1.0, 3)) * float(rng.uniform(0.02, 0.04))
    plan.hand.add(onset + 0.45 * dur, 0.3 * dur, err)
    plan.hand.add(onset + 0.7 * dur, 0.3 * dur, -err)
    tr["corrective"] = True


def _turn_marker(
    plan: SessionPlan, tr: dict[str, Any], rng: np.random.Generator, lab: LabParams
) -> None:
    """Roll the hand about the forearm for part of the reach, turning the marker away."""
    assert plan.tilt is not None and plan.hand is not None
    onset, end = tr["onset_s"], tr["reach_end_s"]
    t_mid = onset + float(rng.uniform(0.3, 0.7)) * (end - onset)
    arm = plan.hand.at(np.array([t_mid]))[0] - plan.participant.shoulder
    roll_dir = _unit(np.array([-arm[1], arm[0], 0.0])) * float(rng.choice([-1.0, 1.0]))
    delta = roll_dir * float(np.tan(np.radians(rng.uniform(*lab.turn_deg))))
    go, hold = float(rng.uniform(0.15, 0.3)), float(rng.uniform(0.1, 0.4))
    plan.tilt.add(t_mid - go, go, delta)
    plan.tilt.add(t_mid + hold, go, -delta)
    tr["marker_turned"] = (t_mid - go, t_mid + hold + go)


def _turn_head(
    plan: SessionPlan, tr: dict[str, Any], rng: np.random.Generator, lab: LabParams
) -> None:
    """Turn the head on to a world yaw in lab.far_yaw_deg while the reach lasts, then back."""
    assert plan.head is not None
    yaw = float(np.sign(tr["gaze_yaw_deg"]) * rng.uniform(*lab.far_yaw_deg))
    extra = yaw - tr["head_yaw_deg"]
    if extra * np.sign(yaw) <= 0:
        return
    on = tr["head_onset_s"] + float(rng.uniform(0.1, 0.25))
    plan.head.add(on, float(rng.uniform(0.35, 0.5)), np.array([extra, 0.0, 0.0]))
    plan.head.add(tr["end_s"], float(rng.uniform(0.4, 0.6)), np.array([-extra, 0.0, 0.0]))
    tr["head_yaw_deg"] = yaw


def perturb_reach_plan(
    plan: SessionPlan, rng: np.random.Generator, lab: LabParams, traits: LabTraits
) -> None:
    """Add the lab preset's behaviour to a reach plan in place (draws only from `rng`)."""
    side = float(rng.choice([-1.0, 1.0]))  # a participant's paths bow to one side
    for tr in plan.trials:
        u = rng.random(4)
        _curve(plan, tr, traits, side)
        if not tr["corrective"] and u[0] < traits.corrective:
            _correct(plan, tr, rng)
        if u[1] < lab.turned_reach_fraction:
            _turn_marker(plan, tr, rng, lab)
        if abs(tr["gaze_yaw_deg"]) >= lab.far_gaze_deg and u[2] < lab.far_yaw_fraction:
            _turn_head(plan, tr, rng, lab)
        if u[3] < lab.occluded_reach_fraction:
            span = float(rng.uniform(*lab.occlusion_s))
            lo, hi = tr["onset_s"], max(tr["reach_end_s"] - span, tr["onset_s"])
            start = float(rng.uniform(lo, hi))
            tr["occlusion"] = (start, start + span, float(rng.uniform(0, np.pi)),
                               float(rng.uniform(0.6, 1.6)))
