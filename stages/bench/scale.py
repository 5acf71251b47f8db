"""Scale on paper: wall time of the pipeline for 1 to 1,000 hours on 1 to 64 nodes, from bench.json.

    python -m stages.bench.scale                       # print the table (Markdown)
    python -m stages.bench.scale --readme README.md    # put it between the README's markers

Every cost comes from reports/bench.json (`make bench`): per recorded hour, each per-recording
stage's core-seconds (head pose frames per process on the sample's reach sessions, hand track
frames per core, ingest MB/s, glove frames/s, end-effector configurations/s), the bytes an hour of
recording takes (the sample's reach sessions), Ray's overhead per task and per stage (the executor
bench) and the all-session stages' seconds on the default sample (the last from-scratch
`make repro`, or failing that the training bench). A cell is the larger of
- per-frame compute: recordings spread one per core, in waves, each paying Ray's overhead once per
  stage on more than one node (one node runs the local executor);
- reading the files: every per-recording stage reads each recording once, at the smaller of the
  nodes' network bandwidth and the shared storage's;
plus the all-session stages on one machine, taken as growing in step with the recorded hours.
What the bench cannot measure here (cores per node, recording length, bandwidths, that growth)
are assumptions (the flags); the notes under the table say which figure is which.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from stages.core.errors import ReachcastError
from stages.core.params import load_yaml

HOURS = (1, 10, 100, 1000)
NODES = (1, 4, 16, 64)
BEGIN, END = "<!-- scale-table:begin -->", "<!-- scale-table:end -->"
# dvc.yaml's per-recording stages (each reads every recording once) and the one that makes data
PER_RECORDING = ("ingest", "head_pose", "hand_track", "ee_labels", "glove")
NOT_PIPELINE = ("sample",)


@dataclass(frozen=True)
class Assumptions:
    """What the bench does not measure: the lab's hardware and recording habits (all flags)."""

    cores_per_node: int = 16
    recording_min: float = 10.0  # minutes per recording (one Ray task per stage each)
    node_read_mb_s: float = 1100.0  # a node's share of the network: 10 Gb/s
    storage_read_mb_s: float = 2000.0  # the shared filesystem or object store, all nodes together


@dataclass(frozen=True)
class Costs:
    """Measured costs per recorded hour, and where each came from."""

    core_s: dict[str, float]  # per-recording stage -> core-seconds per recorded hour
    mb: float  # recording size per hour
    all_session_s: float | None  # all-session stages' seconds per recorded hour (None: unknown)
    all_session_top: str  # the largest all-session stage (family)
    ray_task_s: float  # Ray's overhead per task
    ray_stage_s: float  # Ray's startup per stage
    sources: dict[str, str]


def _num(b: dict[str, Any], dotted: str) -> float:
    node: Any = b
    for part in dotted.split("."):
        node = node[part]
    return float(node)


def costs(bench: dict[str, Any], rates: dict[str, float]) -> Costs:
    """Return the per-hour costs from bench.json's figures (an error names a missing one).

    `rates`: the sample's fps (each camera), glove_rate_hz and joint_rate_hz (params.yaml).
    """
    b = bench.get("benchmarks", bench)
    ex = b.get("executor") or {}
    try:
        frames = 3600 * rates["fps"]
        if "recording_length_s_mean" in ex:  # the stage on the sample's reach sessions
            length = float(ex["recording_length_s_mean"])
            head = 3600 * float(ex["recording_cpu_s"]) / length  # one process, one frame worker
            head_src = "executor bench: CPU seconds on the sample's reach sessions"
        else:
            head = frames / _num(b, "vision.head_pose.stage_fps_per_core")
            head_src = "vision bench"
        mb = float(ex["recording_mb_per_hour"])
        core_s = {
            "head pose": head,
            "hand track": frames / _num(b, "vision.hand_track.stage_1_worker_fps"),
            "ingest": mb / _num(b, "ingest.ingest_mb_per_s"),
            "glove": rates["glove_rate_hz"] * 3600
            / _num(b, "glove_parse.parse_convert_frames_per_s"),
            "ee labels": rates["joint_rate_hz"] * 3600
            / _num(b, "kinematics_fk.ee_table_configs_per_s"),
        }
        sample_h = float(ex["sample_recorded_s"]) / 3600
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as err:
        raise ReachcastError(f"bench.json lacks a figure the table needs ({err}); "
                             "run `make bench`") from None
    all_s, top, all_src = _all_session(b)
    ray = "ray_overhead_per_task_s" in ex
    return Costs(
        core_s=core_s, mb=mb,
        all_session_s=None if all_s is None else all_s / sample_h, all_session_top=top,
        ray_task_s=float(ex.get("ray_overhead_per_task_s", 0.0)),
        ray_stage_s=float(ex.get("ray_startup_s", 0.0)),
        sources={"head pose": head_src, "all-session": all_src,
                 "sample_h": f"{sample_h:.2f} h recorded in the default sample",
                 "ray": "executor bench, two local nodes" if ray
                 else "not measured (Ray not installed): taken as 0"},
    )  # fmt: skip


def _all_session(b: dict[str, Any]) -> tuple[float | None, str, str]:
    """Return the all-session stages' seconds on the sample, the largest one, and the source."""
    repro = b.get("repro") or {}
    stage_s = repro.get("stage_s") if repro.get("from_scratch") else None
    if stage_s:
        families: dict[str, float] = {}
        for name, s in stage_s.items():
            base = name.split("@")[0]
            if base not in PER_RECORDING + NOT_PIPELINE:
                families[base] = families.get(base, 0.0) + float(s)
        if families:
            top = max(families, key=lambda k: families[k])
            return sum(families.values()), top, "the last from-scratch make repro (bench repro)"
    train = (b.get("training") or {}).get("train_total_s")
    if train is not None:
        return float(train), "training", "training only (bench training.train_total_s)"
    return None, "", "not in bench.json (make repro, then make bench)"


def cell(hours: float, nodes: int, c: Costs, a: Assumptions) -> tuple[float, str]:
    """Return (wall seconds, the bound) for `hours` of recordings on `nodes` nodes."""
    recordings = max(1, math.ceil(hours * 60 / a.recording_min))
    per_recording = sum(c.core_s.values()) * a.recording_min / 60
    stages = len(c.core_s)
    if nodes > 1:  # Ray: each stage connects once, each task waits its overhead
        per_recording += stages * c.ray_task_s
    waves = math.ceil(recordings / (nodes * a.cores_per_node))
    compute = waves * per_recording + (stages * c.ray_stage_s if nodes > 1 else 0.0)
    read = stages * hours * c.mb / min(nodes * a.node_read_mb_s, a.storage_read_mb_s)
    all_session = hours * (c.all_session_s or 0.0)
    top = max(c.core_s, key=lambda k: c.core_s[k])
    parts = {f"per-frame compute, {top}": compute, "reading the files": read,
             f"all-session stages, {c.all_session_top}": all_session}
    bound = max(parts, key=lambda k: parts[k])
    return max(compute, read) + all_session, bound


def _human(seconds: float) -> str:
    if seconds < 3600:
        return f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} d"


def _storage(nodes: int) -> str:
    return "local disk" if nodes == 1 else "shared FS or DVC remote"


def table(bench: dict[str, Any], rates: dict[str, float], a: Assumptions | None = None) -> str:
    """Return the Markdown table and its notes."""
    a = a or Assumptions()
    c = costs(bench, rates)
    head = "| recorded | recordings | " + " | ".join(
        f"{n} node{'s' if n > 1 else ''} ({n * a.cores_per_node} cores, {_storage(n)})"
        for n in NODES) + " |"  # fmt: skip
    lines = [head, "|" + " --- |" * (len(NODES) + 2)]
    for h in HOURS:
        gb = h * c.mb / 1e3
        cells = []
        for n in NODES:
            wall, bound = cell(h, n, c, a)
            cells.append(f"{_human(wall)} ({bound})")
        data = f"{gb:,.0f} GB" if gb < 1000 else f"{gb / 1e3:,.1f} TB"
        lines.append(f"| {h:,} h | {data} | " + " | ".join(cells) + " |")
    work = ", ".join(f"{k} {v / 3600:.3f}" for k, v in c.core_s.items())
    if c.all_session_s is None:
        all_note = (f"all-session stages: {c.sources['all-session']}, so left out of every cell "
                    "(the cells are the per-recording stages only)")
    else:
        all_note = (f"all-session stages {c.all_session_s / 60:.1f} min per recorded hour "
                    f"({c.sources['all-session']}, over the {c.sources['sample_h']})")
    flags = ", ".join(f"{f.name} {getattr(a, f.name):g}" for f in fields(a))
    notes = [
        "",
        f"Measured (`make bench`, reports/bench.json): per recorded hour "
        f"{sum(c.core_s.values()) / 3600:.2f} core-hours of per-recording work ({work}; head "
        f"pose from the {c.sources['head pose']}), {c.mb / 1e3:.1f} GB of recordings (the "
        f"sample's reach sessions, both cameras); Ray {c.ray_task_s:.2f} s per task and "
        f"{c.ray_stage_s:.2f} s per stage ({c.sources['ray']}); {all_note}. "
        f"Assumed (flags of `Assumptions`, not measured here): {flags} (MB/s); the all-session "
        "stages on one machine, growing in step with the hours recorded. One node reads its own "
        "disk; more need the raw folder and `data/` on a shared filesystem mounted at the same "
        "path on every node, or pulled there from an object store through a DVC remote first.",
    ]
    return "\n".join(lines + notes)


def put_in_readme(readme: Path, text: str) -> None:
    """Replace the text between the README's scale-table markers."""
    src = readme.read_text()
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pattern.search(src):
        raise ReachcastError(f"{readme}: no {BEGIN} ... {END} markers")
    readme.write_text(pattern.sub(lambda _: f"{BEGIN}\n{text}\n{END}", src, count=1))


def main(argv: list[str] | None = None) -> int:
    """Print the table, or write it into the README."""
    ap = argparse.ArgumentParser(prog="python -m stages.bench.scale", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", type=Path, default=Path("reports/bench.json"))
    ap.add_argument("--readme", type=Path, default=None)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"),
                    help="its `sample` section gives the streams' rates")
    args = ap.parse_args(argv)
    try:
        sample = load_yaml(args.params).get("sample") or {}
        rates = {k: float(sample[k]) for k in ("fps", "glove_rate_hz", "joint_rate_hz")}
        text = table(json.loads(args.bench.read_text()), rates)
        if args.readme is not None:
            put_in_readme(args.readme, text)
        else:
            print(text)
    except KeyError as err:
        print(f"error: {args.params}: sample.{err.args[0]} is missing", file=sys.stderr)
        return 1
    except (OSError, ValueError, TypeError, ReachcastError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
