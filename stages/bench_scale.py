"""Scale on paper: wall time of the pipeline for 1 to 1,000 hours on 1 to 64 nodes, from bench.json.

    python -m stages.bench_scale                       # print the table (Markdown)
    python -m stages.bench_scale --readme README.md    # put it between the README's markers

Per hour of recordings (both cameras at 30 fps, glove 100 Hz, joints 125 Hz, as the sample), each
per-recording stage costs core-seconds measured by `make bench` (head pose and hand track frames
per core, ingest MB/s, glove frames/s, end-effector configurations/s). A cell is the largest of
- per-frame compute: recordings (10 minutes each) spread one per core, in waves;
- reading the file: every per-recording stage reads each recording once, at the smaller of the
  nodes' network bandwidth and the shared storage's;
- the all-session stages (datasets, training, evaluation, report) on one machine, growing with
  the data, from the measured training time of the default sample;
with the per-recording stages' compute and reading overlapping, the all-session stages after them.
The bandwidths and the recording length are assumptions (flags), not measurements.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stages.core.errors import ReachcastError

HOURS = (1, 10, 100, 1000)
NODES = (1, 4, 16, 64)
BEGIN, END = "<!-- scale-table:begin -->", "<!-- scale-table:end -->"


@dataclass(frozen=True)
class Assumptions:
    """What the bench does not measure: the lab's hardware and recording habits."""

    cores_per_node: int = 16
    recording_min: float = 10.0  # minutes per recording (one Ray task each)
    node_read_mb_s: float = 1100.0  # a node's share of the network: 10 Gb/s
    storage_read_mb_s: float = 2000.0  # the shared filesystem or object store, all nodes together
    sample_hours: float = 0.5  # the default sample's recorded hours (training time scales from it)
    camera_fps: float = 30.0
    glove_hz: float = 100.0
    joint_hz: float = 125.0
    jpeg_kb: float = 40.0  # one 640x480 JPEG frame, quality 85
    joint_bytes: float = 250.0


def per_hour(bench: dict[str, Any], a: Assumptions) -> dict[str, float]:
    """Return core-seconds per recorded hour for each per-recording stage, and MB per hour."""
    b = bench.get("benchmarks", bench)
    try:
        head_fps = float(b["vision"]["head_pose"]["stage_fps_per_core"])
        hand_fps = float(b["vision"]["hand_track"]["stage_1_worker_fps"])
        ingest_mb_s = float(b["ingest"]["ingest_mb_per_s"])
        glove_fps = float(b["glove_parse"]["parse_convert_frames_per_s"])
        glove_bytes = float(b["glove_parse"]["frame_bytes_mean"])
        ee_per_s = float(b["kinematics_fk"]["ee_table_configs_per_s"])
    except (KeyError, TypeError, ValueError) as err:
        raise ReachcastError(f"bench.json lacks a figure the table needs ({err}); "
                             "run `make bench`") from None
    frames = a.camera_fps * 3600
    mb = (2 * frames * a.jpeg_kb * 1e3 + a.glove_hz * 3600 * glove_bytes
          + a.joint_hz * 3600 * a.joint_bytes) / 1e6  # fmt: skip
    return {
        "head_pose": frames / head_fps, "hand_track": frames / hand_fps,
        "ingest": mb / ingest_mb_s, "glove": a.glove_hz * 3600 / glove_fps,
        "ee_labels": a.joint_hz * 3600 / ee_per_s, "mb": mb,
    }


def all_session_s_per_hour(bench: dict[str, Any], a: Assumptions) -> tuple[float, str]:
    """Return the all-session stages' seconds per recorded hour and where the figure came from."""
    b = bench.get("benchmarks", bench)
    total = (b.get("training") or {}).get("train_total_s")
    if total is None:
        return 180.0 / a.sample_hours, "assumed 180 s for the sample (no training figure in bench)"
    return float(total) / a.sample_hours, "bench training.train_total_s"


def cell(hours: float, nodes: int, cost: dict[str, float], all_s_h: float,
         a: Assumptions) -> tuple[float, str]:
    """Return (wall seconds, the bound) for `hours` of recordings on `nodes` nodes."""
    recordings = max(1, math.ceil(hours * 60 / a.recording_min))
    per_recording = sum(v for k, v in cost.items() if k != "mb") * a.recording_min / 60
    slots = nodes * a.cores_per_node
    compute = math.ceil(recordings / slots) * per_recording
    read_mb = 5 * hours * cost["mb"]  # five stages read every recording once
    read = read_mb / min(nodes * a.node_read_mb_s, a.storage_read_mb_s)
    all_session = hours * all_s_h
    parts = {"per-frame compute": compute, "reading the files": read,
             "all-session stages": all_session}
    bound = max(parts, key=lambda k: parts[k])
    return max(compute, read) + all_session, bound


def _human(seconds: float) -> str:
    if seconds < 3600:
        return f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} d"


def table(bench: dict[str, Any], a: Assumptions | None = None) -> str:
    """Return the Markdown table and its notes."""
    a = a or Assumptions()
    cost = per_hour(bench, a)
    all_s_h, source = all_session_s_per_hour(bench, a)
    head = "| recorded | data | " + " | ".join(
        f"{n} node{'s' if n > 1 else ''} ({n * a.cores_per_node} cores)" for n in NODES) + " |"
    lines = [head, "|" + " --- |" * (len(NODES) + 2)]
    for h in HOURS:
        gb = h * cost["mb"] / 1e3
        cells = []
        for n in NODES:
            wall, bound = cell(h, n, cost, all_s_h, a)
            cells.append(f"{_human(wall)} ({bound})")
        data = f"{gb:,.0f} GB" if gb < 1000 else f"{gb / 1e3:,.1f} TB"
        lines.append(f"| {h:,} h | {data} | " + " | ".join(cells) + " |")
    per_core_h = sum(v for k, v in cost.items() if k != "mb") / 3600
    b = bench.get("benchmarks", bench)
    cores = b.get("vision", {}).get("cores_available", "?")
    work = (f"head pose {cost['head_pose'] / 3600:.2f}, hand track "
            f"{cost['hand_track'] / 3600:.2f}, ingest {cost['ingest'] / 3600:.2f}, "
            f"glove {cost['glove'] / 3600:.3f}")
    notes = [
        "",
        f"Per recorded hour: {per_core_h:.2f} core-hours of per-recording work ({work}), "
        f"{cost['mb'] / 1e3:.1f} GB of recordings; all-session stages {all_s_h / 60:.0f} min "
        f"({source}; the sample taken as {a.sample_hours:g} h). Measured on a {cores}-core "
        f"machine (`make bench`); assumed: {a.recording_min:g}-minute recordings, "
        f"{a.node_read_mb_s:,.0f} MB/s per node and {a.storage_read_mb_s:,.0f} MB/s from the "
        "shared storage. One node reads its own disk; more need the raw folder and the outputs "
        "on a shared filesystem (or pulled from an object store through a DVC remote first).",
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
    ap = argparse.ArgumentParser(prog="python -m stages.bench_scale", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", type=Path, default=Path("reports/bench.json"))
    ap.add_argument("--readme", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        text = table(json.loads(args.bench.read_text()))
        if args.readme is not None:
            put_in_readme(args.readme, text)
        else:
            print(text)
    except (OSError, ValueError, ReachcastError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
