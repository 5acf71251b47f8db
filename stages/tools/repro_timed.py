"""`make repro`: run `dvc repro` and record how long each stage took.

    python -m stages.tools.repro_timed [-o reports/perf/repro.json] [-- dvc repro args...]

From scratch in a checkout whose DVC cache already ran the pipeline: pass `-- --force
--no-run-cache`. Deleting the outputs is not enough, nor is clearing the run-cache
(`.dvc/cache/runs`): DVC 3.67 checks a stage whose dvc.lock entry matches out of its cache ("is
cached - skipping run") under --no-run-cache too; only --force runs every stage. A stage DVC
restores is counted, and a record with any is not from scratch (`make bench` refuses it).

DVC prints `Running stage 'NAME':` before a stage's command and `Stage 'NAME' didn't change,
skipping` for one it leaves alone; a stage's time runs from its line to the next such line (or
to the end), so it includes DVC's own hashing and lock update. DVC's output passes through
unchanged. The record goes to reports/perf/ (outside every hash); `make bench` copies the last
from-scratch record into reports/bench.json, where the report's stage-time chart reads it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

from stages import cpu

RUNNING = re.compile(r"^Running stage '([^']+)'")
SKIPPED = re.compile(r"^Stage '([^']+)' didn't change, skipping")
# a stage DVC checked out of its cache instead of running (its dvc.lock entry matched; under
# --no-run-cache too, unless --force): its outputs were not computed, so the run is not fresh
RESTORED = re.compile(r"^Stage '([^']+)' is cached - skipping run")


class StageClock:
    """Attribute wall time to stages from DVC's output lines, as they arrive."""

    def __init__(self, now: float) -> None:
        self.ran: dict[str, float] = {}
        self.skipped: list[str] = []
        self.restored: list[str] = []
        self._current: str | None = None
        self._since = now

    def line(self, text: str, now: float) -> None:
        """Note one line of DVC's output, seen at time `now`."""
        run, skip, restored = RUNNING.match(text), SKIPPED.match(text), RESTORED.match(text)
        if run or skip or restored:
            self.close(now)
        if run:
            self._current, self._since = run.group(1), now
        elif skip:
            self.skipped.append(skip.group(1))
        elif restored:
            self.restored.append(restored.group(1))

    def close(self, now: float) -> None:
        """End the stage that is running, if any."""
        if self._current is not None:
            self.ran[self._current] = round(self.ran.get(self._current, 0.0)
                                            + now - self._since, 2)
            self._current = None


def run_timed(cmd: list[str], out: IO[str]) -> tuple[int, StageClock, float]:
    """Run `cmd`, echo its output to `out`, and time each stage; return (rc, clock, seconds)."""
    t0 = time.perf_counter()
    clock = StageClock(t0)
    try:
        # stdout only: DVC's stage lines are there; stderr (the stages' progress bars) stays
        # on the terminal as it was.
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, bufsize=1,
                                errors="replace")
    except OSError as err:
        print(f"error: cannot run {cmd[0]} ({err})", file=sys.stderr)
        return 1, clock, 0.0
    assert proc.stdout is not None
    for text in proc.stdout:
        out.write(text)
        out.flush()
        clock.line(text.strip(), time.perf_counter())
    rc = proc.wait()
    end = time.perf_counter()
    clock.close(end)
    return rc, clock, round(end - t0, 1)


def record(rc: int, clock: StageClock, seconds: float, args: list[str],
           load_at_start: float) -> dict[str, Any]:
    """The run's record: total and per-stage seconds, and whether every stage ran."""
    return {
        "command": ["dvc", "repro", *args],
        "returncode": rc,
        "total_s": seconds,
        "stages_run": len(clock.ran),
        "stages_skipped": len(clock.skipped),
        "stages_restored_from_cache": len(clock.restored),
        "from_scratch": rc == 0 and not clock.skipped and not clock.restored and bool(clock.ran),
        "stage_s": dict(sorted(clock.ran.items(), key=lambda kv: -kv[1])),
        "cpus": os.cpu_count(),
        "load_average_1min_at_start": round(load_at_start, 2),
        "cpu_pins": cpu.enabled(),  # stages.cpu: REACHCAST_PORTABLE=0 runs without them
    }


def main(argv: list[str] | None = None) -> int:
    """Run dvc repro timed; write the record; exit with dvc's status."""
    ap = argparse.ArgumentParser(prog="python -m stages.tools.repro_timed",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=Path("reports/perf/repro.json"))
    ap.add_argument("dvc_args", nargs=argparse.REMAINDER, help="passed to dvc repro")
    args = ap.parse_args(argv)
    if args.dvc_args[:1] == ["--"]:  # `repro_timed -- --no-run-cache`: options for dvc repro
        args.dvc_args = args.dvc_args[1:]
    load = os.getloadavg()[0]
    dvc = Path(sys.executable).parent / "dvc"
    rc, clock, seconds = run_timed([str(dvc) if dvc.exists() else "dvc", "repro",
                                    *args.dvc_args], sys.stdout)
    rec = record(rc, clock, seconds, args.dvc_args, load)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(rec, indent=2) + "\n")
    print(f"repro: {seconds:.0f} s, {len(clock.ran)} stage(s) run, {len(clock.skipped)} "
          f"unchanged, {len(clock.restored)} restored from the cache; per stage in "
          f"{args.output}", file=sys.stderr)
    return rc


def bench_last_repro(work: Path) -> dict[str, Any]:
    """`make bench`: the last from-scratch `make repro` record (reports/perf/repro.json)."""
    del work
    path = Path("reports/perf/repro.json")
    if not path.is_file():
        raise RuntimeError("no reports/perf/repro.json: run `make repro` first")
    rec = json.loads(path.read_text())
    if not rec.get("from_scratch"):
        raise RuntimeError(f"{path} is not a from-scratch run ({rec.get('stages_skipped')} "
                           "stage(s) skipped): run `make repro` on a fresh clone")
    return {"total_s": rec["total_s"], "target_s": 600.0, "stage_s": rec["stage_s"],
            "from_scratch": True,
            "stages_run": rec["stages_run"], "cpus": rec["cpus"],
            "load_average_1min_at_start": rec["load_average_1min_at_start"]}


if __name__ == "__main__":
    raise SystemExit(main())
