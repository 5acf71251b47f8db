"""Growth benchmarks: adding one recording to N, and peak memory of each per-recording stage."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

from stages.bench.ingest import make_big_recording

# command -> (params sections, code) as in dvc.yaml
STAGES = {
    "ingest": (["roles", "ingest"], ["stages/pipeline/ingest.py"], ""),
    "ee-labels": (["roles", "ee_labels"], ["stages/pipeline/ee_labels.py"], ".parquet"),
    "glove": (["roles", "glove"], ["stages/pipeline/glove.py"], ".parquet"),
    "hand-track": (["roles", "hand_track"], ["stages/pipeline/hand_track.py"], ".parquet"),
    "head-pose": (["roles", "head_pose"], ["stages/pipeline/head_pose.py"], ".parquet"),
}


def _params(work: Path, raw: Path) -> Path:
    params = yaml.safe_load(Path("params.yaml").read_text())
    params["dataset"]["raw_dir"] = str(raw)
    p = work / "params.yaml"
    p.write_text(yaml.safe_dump(params))
    return p


def _run(cmd: str, out: Path, params: Path) -> dict[str, float]:
    """Run one per-recording stage over the raw folder; return seconds and peak RSS (MB)."""
    sections, code, suffix = STAGES[cmd]
    argv = [sys.executable, "-c",
            "import resource, sys, time; from stages.per_recording import main;"
            " t = time.perf_counter(); rc = main(sys.argv[1:]); dt = time.perf_counter() - t;"
            " kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss;"
            " me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss;"
            " print('BENCH', dt, max(me, kids) / 1024); sys.exit(rc)",
            cmd, "--out", str(out), "--params", str(params), "--suffix", suffix,
            "--sections", *sections, "--code", *code]
    res = subprocess.run(argv, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{cmd}: {res.stderr.strip().splitlines()[-1:]}")
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("BENCH"))
    _, dt, rss = line.split()
    return {"seconds": round(float(dt), 2), "peak_rss_mb": round(float(rss), 1)}


def bench_incremental(work: Path, n: int = 4) -> dict[str, Any]:
    """Time all five per-recording stages on N small sessions, then after adding one more."""
    raw = work / "raw"
    sim = subprocess.run([sys.executable, "-m", "stages.cli", "simulate", str(work / "sim"),
                          "--small", "--participants", str(n + 1)], capture_output=True, text=True)
    if sim.returncode != 0:
        raise RuntimeError(sim.stderr.strip().splitlines()[-1])
    reach = sorted((work / "sim").glob("*-reach.mcap"))
    raw.mkdir()
    for rec in reach[:n]:
        shutil.copy(rec, raw / rec.name)
    params = _params(work, raw)
    full = {c: _run(c, work / "out" / c, params)["seconds"] for c in STAGES}
    shutil.copy(reach[n], raw / reach[n].name)
    add = {c: _run(c, work / "out" / c, params)["seconds"] for c in STAGES}
    return {"recordings_before": n, "full_run_s": full, "after_adding_one_s": add,
            "ratio_added_over_full": round(sum(add.values()) / sum(full.values()), 3)}


def bench_memory(work: Path, target_mb: int = 2000) -> dict[str, Any]:
    """Peak RSS of ingest, ee-labels and glove on a ~2 GB recording (streaming: bounded memory)."""
    raw = work / "raw"
    raw.mkdir()
    made = make_big_recording(raw / "big.mcap", target_mb=target_mb)
    params = _params(work, raw)
    out: dict[str, Any] = {"file_mb": round(made["bytes"] / 1e6, 1)}
    for cmd in ("ingest", "ee-labels", "glove"):
        out[cmd] = _run(cmd, work / "out" / cmd, params)
    out["target_peak_rss_mb"] = 1000
    return out


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(bench_incremental(Path(d)), indent=2))
