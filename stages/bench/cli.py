"""Benchmark: how soon each `reachcast` command starts, beside the interpreter's own start.

Each figure is the median wall time of a fresh `python -m stages.cli ... --help` process (the
parser of every command is built, the chosen one's help printed). References in the same run:
`python -c pass` (the floor any command pays), and importing the command's stage module (what a
command's start cost when the parser imported it; a real run still pays it, once its arguments
have parsed).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from stages.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
TARGET_S = 0.5  # issue 13: `reachcast --help` and any subcommand's start


def _wall(args: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def _medians(jobs: dict[str, list[str]], repeats: int) -> dict[str, float]:
    """Median wall time of each job over `repeats` interleaved rounds (load hits all alike)."""
    times: dict[str, list[float]] = {k: [] for k in jobs}
    for _ in range(repeats):
        for k, args in jobs.items():
            times[k].append(_wall(args))
    return {k: round(statistics.median(v), 4) for k, v in times.items()}


def bench_cli_start(work: Path | None = None, *, repeats: int = 5) -> dict[str, Any]:
    """Return each command's `--help` start, the interpreter floor and the stage-import times."""
    del work
    helps = {"reachcast": ["-m", "stages.cli", "--help"],
             **{c: ["-m", "stages.cli", c, "--help"] for c in COMMANDS}}  # fmt: skip
    floor = _medians({"python": ["-c", "pass"]}, repeats)["python"]
    start = _medians(helps, repeats)
    imports = _medians({c: ["-c", f"import {m}"] for c, m in COMMANDS.items()},
                       max(1, repeats // 2 + 1))  # fmt: skip
    slowest = max(COMMANDS, key=lambda c: start[c])
    heaviest = max(COMMANDS, key=lambda c: imports[c])
    return {
        "help_s": start,
        "import_stage_module_s": imports,
        "python_floor_s": floor,
        "slowest_command": slowest,
        "slowest_command_help_s": start[slowest],
        "top_level_help_s": start["reachcast"],
        "heaviest_stage_import": heaviest,
        "heaviest_stage_import_s": imports[heaviest],
        "target_s": TARGET_S,
        "repeats": repeats,
    }
