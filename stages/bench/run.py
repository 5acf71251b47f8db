"""`make bench`: every benchmark, each as a ratio against the raw library in the same run.

Writes reports/bench.json. Each benchmark runs in its own subprocess, so its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

# name -> "module:function"; each function takes a work folder and returns a dict of figures.
BENCHES: dict[str, str] = {
    "ingest": "stages.bench.ingest:bench_ingest",
    "simulate": "stages.bench.ingest:bench_simulate",
    "kinematics_fk": "stages.bench.kinematics:bench_fk",
    "glove_parse": "stages.bench.kinematics:bench_glove",
    "vision": "stages.bench.vision:bench_vision",
    "models_latency": "stages.bench.models:bench_latency",
    "training": "stages.bench.training:bench_training",  # per-step solo vs stacked; every fit
    "dvc_noop": "stages.bench.ingest:bench_dvc_noop",
    "cli_start": "stages.bench.cli:bench_cli_start",  # each command's --help, beside python's start
    "growth_incremental": "stages.bench.growth:bench_incremental",
    "growth_memory": "stages.bench.growth:bench_memory",
    "executor": "stages.bench.executor:bench_executor",  # head pose: 1 vs 2 processes, Ray
    "repro": "stages.tools.repro_timed:bench_last_repro",  # the last from-scratch `make repro`
}

# Run only when named with --only (none at present: `simulate` times one short session; the whole
# sample's time is in the repro record, REACHCAST_BENCH_FULL_SAMPLE=1 adds it to the bench).
ON_REQUEST: set[str] = set()


def run_one(name: str, work: Path) -> dict[str, Any]:
    """Run one benchmark in this process and add its peak RSS."""
    modname, fn = BENCHES[name].split(":")
    mod = importlib.import_module(modname)
    t0 = time.perf_counter()
    out = dict(getattr(mod, fn)(work))
    out["bench_wall_s"] = round(time.perf_counter() - t0, 3)
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks named (default all) and write the JSON report."""
    ap = argparse.ArgumentParser(prog="python -m stages.bench.run")
    ap.add_argument("-o", "--output", type=Path, default=Path("reports/bench.json"))
    ap.add_argument("--only", nargs="*", default=None, help="benchmark names")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--work", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_one(args.child, args.work)))
        return 0
    names = args.only or [n for n in BENCHES if n not in ON_REQUEST]
    results: dict[str, Any] = {}
    if args.output.exists():
        results = json.loads(args.output.read_text()).get("benchmarks", {})
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"bench-{name}-") as work:
            cmd = [sys.executable, "-m", "stages.bench.run", "--child", name, "--work", work]
            print(f"bench: {name} ...", file=sys.stderr, flush=True)
            res = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
            if res.returncode != 0:
                tail = res.stderr.strip().splitlines()[-1:] or ["failed"]
                results[name] = {"error": tail[0]}
            else:
                results[name] = json.loads(res.stdout.strip().splitlines()[-1])
            print(f"bench: {name}: {json.dumps(results[name])}", file=sys.stderr, flush=True)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    report = {"machine": {"cpus": os.cpu_count(), "platform": sys.platform}, "benchmarks": results}
    args.output.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
