"""What the CPU pins cost on a full run: two from-scratch `make repro` records, pinned and not.

    python -m stages.tools.pins_cost PINNED.json UNPINNED.json [--bench reports/bench.json]

Each record is a reports/perf/repro.json of `python -m stages.tools.repro_timed` from scratch,
one with the pins (the default) and one with REACHCAST_PORTABLE=0, run in the same hour on the
same machine (timings of this shared machine move by up to 30 % from hour to hour). The figures
go to bench.json's `benchmarks.cpu_pins`: both totals, their ratio, and the ratio per stage that
took over 5 s; the issue's bar is a cost of at most 20 % of the full run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

BAR = 0.20  # the pins may cost at most this share of the full run
MIN_STAGE_S = 5.0  # shorter stages are mostly process start and DVC's own work


def cost(pinned: dict[str, Any], unpinned: dict[str, Any]) -> dict[str, Any]:
    """Return the bench entry comparing a pinned and an unpinned from-scratch run."""
    for name, rec in (("pinned", pinned), ("unpinned", unpinned)):
        if not rec.get("from_scratch"):
            raise ValueError(f"the {name} record is not a from-scratch run")
    if pinned.get("cpu_pins") is False or unpinned.get("cpu_pins") is True:
        raise ValueError("the records' cpu_pins flags are the wrong way round")
    a, b = pinned["stage_s"], unpinned["stage_s"]
    ratio = pinned["total_s"] / unpinned["total_s"]
    return {
        "pinned_total_s": pinned["total_s"],
        "unpinned_total_s": unpinned["total_s"],
        "cost": round(ratio - 1.0, 4),
        "bar": BAR,
        "met": ratio - 1.0 <= BAR,
        "stage_ratio": {k: round(a[k] / b[k], 3) for k in sorted(a)
                        if k in b and max(a[k], b[k]) >= MIN_STAGE_S},
        "load_average_1min_at_start": [pinned.get("load_average_1min_at_start"),
                                       unpinned.get("load_average_1min_at_start")],
    }


def main(argv: list[str] | None = None) -> int:
    """Print the pins' cost; with --bench, also store it in bench.json."""
    ap = argparse.ArgumentParser(prog="python -m stages.tools.pins_cost", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pinned", type=Path)
    ap.add_argument("unpinned", type=Path)
    ap.add_argument("--bench", type=Path, help="bench.json to add benchmarks.cpu_pins to")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        entry = cost(json.loads(args.pinned.read_text()), json.loads(args.unpinned.read_text()))
    except (OSError, ValueError, KeyError, ZeroDivisionError) as err:
        print(f"error: cannot compare {args.pinned} and {args.unpinned}: {err}", file=sys.stderr)
        return 2
    print(f"pins: {entry['pinned_total_s']} s pinned against {entry['unpinned_total_s']} s "
          f"unpinned: {entry['cost']:+.1%} (bar {BAR:.0%}: {'met' if entry['met'] else 'NOT met'})")
    if args.bench is not None:
        bench = json.loads(args.bench.read_text())
        bench.setdefault("benchmarks", {})["cpu_pins"] = entry
        args.bench.write_text(json.dumps(bench, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
