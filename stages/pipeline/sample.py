"""Simulate the sample recordings: reaching sessions and glove-pose sessions, with truth."""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from stages.core.errors import ParamsError
from stages.core.params import (
    at_least,
    choice,
    fraction,
    load_section,
    param,
    positive,
)
from stages.core.progress import Progress
from stages.io.roles import Roles
from stages.sim.config import SimConfig
from stages.sim.lab import LabParams
from stages.sim.session import SessionSpec, simulate_session


@dataclass(frozen=True)
class SmallPreset:
    """The --small preset: a tiny sample for tests."""

    participants: int = at_least(1)
    trials: int = at_least(0)
    poses: int = param(ge=0, le=5)
    repetitions: int = at_least(0)


@dataclass(frozen=True)
class SampleParams:
    """params.yaml `sample`."""

    seed: int = at_least(0)
    participants: int = at_least(1)
    trials: int = at_least(0)  # reaching trials in all, split as evenly as possible
    poses: int = param(ge=0, le=5)  # report poses per participant (1..5)
    repetitions: int = at_least(0)  # repetitions of each pose
    workers: int = at_least(0)  # worker processes; 0 = one per CPU core
    start_unix_s: int = at_least(0)  # session clock origin, seconds since the Unix epoch
    fps: float = positive()  # camera frame rate
    joint_rate_hz: float = positive()
    glove_rate_hz: float = positive()
    jpeg_quality: int = param(ge=0, le=100)
    marker_id: int = param(ge=0, le=49)  # cv2.aruco DICT_4X4_50 id on the glove
    marker_size_m: float = positive()  # side of the marker's black square
    noise_sigma: float = at_least(0)  # sensor noise, grey levels (1 sigma)
    exposure_s: float = at_least(0)  # shutter time: motion-blur length = image speed x exposure
    robot_moved_fraction: float = fraction()  # share of trials in which the robot moves
    corrective_fraction: float = fraction()  # share of (other) trials with a corrective one
    small: SmallPreset = param()  # noqa: RUF009 (a dataclasses.field, required: for mypy)
    lab: LabParams = param()  # noqa: RUF009 (the lab preset's effects)
    preset: str = choice("lab", "clean")  # lab: the effects of `lab`; clean: none of them


def sessions(p: SampleParams) -> list[SessionSpec]:
    """Return the session list: pNN-reach and pNN-poses per participant."""
    if p.participants < 1 or p.trials < 0 or not 0 <= p.poses <= 5 or p.repetitions < 0:
        raise ParamsError(
            f"sample: need participants >= 1, trials >= 0, poses 0..5, repetitions >= 0 "
            f"(got {p.participants}, {p.trials}, {p.poses}, {p.repetitions})"
        )
    out = []
    for i in range(1, p.participants + 1):
        n = p.trials // p.participants + (1 if i <= p.trials % p.participants else 0)
        if n:
            out.append(SessionSpec(f"p{i:02d}-reach", "reach", i, trials=n))
        if p.poses and p.repetitions:
            out.append(
                SessionSpec(f"p{i:02d}-poses", "poses", i, poses=p.poses, repetitions=p.repetitions)
            )
    return out


def config(p: SampleParams, roles: Roles) -> SimConfig:
    """Return the simulator configuration of the params (the lab preset: with its effects)."""
    lab = p.lab if p.preset == "lab" else None
    return SimConfig(
        seed=p.seed,
        start_unix_s=p.start_unix_s,
        fps=p.fps,
        joint_rate_hz=p.joint_rate_hz,
        glove_rate_hz=p.glove_rate_hz,
        jpeg_quality=p.jpeg_quality,
        marker_id=p.marker_id,
        marker_size_m=p.marker_size_m,
        noise_sigma=p.noise_sigma,
        exposure_s=p.exposure_s if lab is None else lab.exposure_s,
        robot_moved_fraction=p.robot_moved_fraction,
        corrective_fraction=p.corrective_fraction,
        roles=roles,
        lab=lab,
        face_max_yaw_deg=p.lab.face_max_yaw_deg,
        marker_max_view_deg=p.lab.marker_max_view_deg,
    )


def simulate(p: SampleParams, roles: Roles, out_dir: Path) -> list[dict[str, Any]]:
    """Simulate every session into out_dir (in worker processes); return their summaries.

    Progress goes to stderr (stages.core.progress): camera images written and their rate, and a
    line as each session ends.
    """
    specs = sessions(p)
    cfg = config(p, roles)
    workers = p.workers or os.cpu_count() or 1
    workers = min(workers, len(specs))
    # heavy (camera) sessions first so the pool finishes together
    order = sorted(range(len(specs)), key=lambda i: (specs[i].kind != "reach", -specs[i].trials, i))
    out: dict[int, dict[str, Any]] = {}
    with Progress("simulate", unit="image") as bar:

        def ended(i: int, summary: dict[str, Any]) -> None:
            out[i] = summary
            print(f"simulate: [{len(out)}/{len(specs)}] {specs[i].name} written "
                  f"({sum(summary['messages'].values())} messages)", file=sys.stderr)  # fmt: skip

        if workers <= 1:
            for i in order:
                ended(i, simulate_session(specs[i], cfg, out_dir, on_image=bar.update))
        else:
            ctx = get_context("spawn")
            images = ctx.Value("q", 0)  # camera images the workers have written
            with ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=_init_worker, initargs=(images,)
            ) as pool:
                futures = {pool.submit(_one_session, specs[i], cfg, out_dir): i for i in order}
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                    bar.update(images.value - bar.n)
                    for fut in sorted(done, key=lambda f: futures[f]):
                        ended(futures[fut], fut.result())  # a worker's error is raised here
    return [out[i] for i in range(len(specs))]


_IMAGES: Any = None  # the shared count of camera images written (in each worker process)


def _init_worker(images: Any) -> None:
    """Keep a worker's OpenCV on one thread (the workers already use every core); keep the count."""
    import cv2

    global _IMAGES
    cv2.setNumThreads(1)
    _IMAGES = images


def _count_image() -> None:
    with _IMAGES.get_lock():
        _IMAGES.value += 1


def _one_session(spec: SessionSpec, cfg: SimConfig, out_dir: Path) -> dict[str, Any]:
    """simulate_session in a worker, counting its camera images into the shared count."""
    return simulate_session(spec, cfg, out_dir, on_image=_count_image)


def run(args: argparse.Namespace) -> int:
    """Simulate the sample into args.out_dir."""
    p = load_section(SampleParams, "sample", args.params)
    roles = load_section(Roles, "roles", args.params)
    if args.small:
        small = p.small
        p = replace(
            p,
            participants=small.participants,
            trials=small.trials,
            poses=small.poses,
            repetitions=small.repetitions,
        )
    keys = ("participants", "trials", "seed", "workers", "preset")
    overrides = {k: getattr(args, k) for k in keys}
    p = replace(p, **{k: v for k, v in overrides.items() if v is not None})
    t = time.perf_counter()
    summaries = simulate(p, roles, args.out_dir)
    wall = time.perf_counter() - t
    total = sum(s["bytes"] for s in summaries)
    for s in summaries:
        n = sum(s["messages"].values())
        size = s["bytes"] / 1e6
        # duration_s is the session's length in recorded time, not how long simulating it took
        print(f"{s['session']}: {s['duration_s']:.1f} s recorded, {n} messages, {size:.1f} MB")
    print(
        f"simulated {len(summaries)} sessions into {args.out_dir} in {wall:.1f} s "
        f"({total / 1e6:.1f} MB)",
        file=sys.stderr,
    )
    return 0
