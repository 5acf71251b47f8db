"""`make compare`: how far this run's metrics are from the committed ones, metric by metric.

    python -m stages.tools.compare [REV] [--dir reports/metrics] [--rel-tol 0.05] [--all]

For use where bytes cannot match: another CPU family, an ARM laptop, other library versions, or
a run with the CPU pins off (REACHCAST_PORTABLE=0). It reads every metrics JSON in `--dir` (this
run) and the same file at git revision REV (default HEAD: what is committed), and prints, for
each number that differs beyond `--rel-tol` of the committed value (default 5 %; `--abs-tol`
where that is larger), both values, then one verdict per metrics file (a model, or a dataset):

- a count (an integer in both: trials kept, rows, n) must be equal;
- the file's numbers must have moved by a median of at most `--rel-tol`.

Why a median: float rounding alone is enough to move an early-stopped model to another epoch, so
single numbers of small groups (one participant's test trials, a maximum) scatter. A full run
with the pins off on an AVX-512 CPU, against the pinned one, moved the median number of every
model by at most 2.4 % (transformer), while single numbers of traj_mlp, fusion_mlp,
fusion_mlp_oof and transformer moved by up to 34 %. Exit status 0 when every file is within
tolerance, 1 when one is not, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

METRICS = Path("reports/metrics")


@dataclass(frozen=True)
class Delta:
    """One numeric metric in both runs (`path` is file:key.key...)."""

    path: str
    committed: float
    now: float
    tolerance: float

    @property
    def within(self) -> bool:
        """Return whether the difference is inside the tolerance."""
        return abs(self.now - self.committed) <= self.tolerance


def leaves(node: Any, prefix: str = "") -> dict[str, Any]:
    """Return {dotted key: value} of every number (bool excluded) in a JSON tree."""
    out: dict[str, Any] = {}
    if isinstance(node, dict):
        for k, v in node.items():
            out |= leaves(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out |= leaves(v, f"{prefix}[{i}]")
    elif isinstance(node, int | float) and not isinstance(node, bool):
        out[prefix] = node
    return out


def compare_trees(name: str, committed: Any, now: Any, *, rel_tol: float, abs_tol: float
                  ) -> tuple[list[Delta], list[str], int]:  # fmt: skip
    """Return (differing numbers, keys only one side has, numbers equal) for one metrics file."""
    a, b = leaves(committed), leaves(now)
    deltas, equal = [], 0
    for key in sorted(a.keys() & b.keys()):
        x, y = a[key], b[key]
        if x == y or (isinstance(x, float) and isinstance(y, float)
                      and math.isnan(x) and math.isnan(y)):
            equal += 1
            continue
        counts = isinstance(x, int) and isinstance(y, int)
        tol = 0.0 if counts else max(abs_tol, rel_tol * abs(float(x)))
        deltas.append(Delta(f"{name}:{key}", float(x), float(y), tol))
    return deltas, sorted(f"{name}:{k}" for k in a.keys() ^ b.keys()), equal


def committed_json(rev: str, path: Path) -> Any | None:
    """Return the JSON of `path` at git revision `rev`, or None where it has no such file."""
    res = subprocess.run(["git", "show", f"{rev}:{path.as_posix()}"], capture_output=True)
    if res.returncode != 0:
        return None
    return json.loads(res.stdout)


def main(argv: list[str] | None = None) -> int:
    """Print each differing metric and whether it is within tolerance; exit 1 if one is not."""
    ap = argparse.ArgumentParser(prog="python -m stages.tools.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rev", nargs="?", default="HEAD", help="git revision to compare against")
    ap.add_argument("--dir", type=Path, default=METRICS, help="this run's metrics folder")
    ap.add_argument("--rel-tol", type=float, default=0.05, help="relative tolerance (0.05 = 5 %%)")
    ap.add_argument("--abs-tol", type=float, default=1e-6, help="absolute tolerance")
    ap.add_argument("--all", action="store_true", help="list differences within tolerance too")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if subprocess.run(["git", "rev-parse", "--verify", "-q", f"{args.rev}^{{commit}}"],
                      capture_output=True).returncode != 0:
        print(f"error: {args.rev}: not a git revision here", file=sys.stderr)
        return 2
    files = sorted(args.dir.glob("*.json")) if args.dir.is_dir() else []
    if not files:
        print(f"error: {args.dir}: no metrics JSON (run `make repro` first)", file=sys.stderr)
        return 2
    within = beyond = equal = failed = 0
    for f in files:
        try:
            now = json.loads(f.read_text())
        except (OSError, ValueError) as err:
            print(f"error: {f}: not readable JSON ({err})", file=sys.stderr)
            return 2
        old = committed_json(args.rev, METRICS / f.name)
        if old is None:
            print(f"{f.name}: not in {args.rev}, nothing to compare")
            continue
        deltas, one_side, same = compare_trees(f.stem, old, now, rel_tol=args.rel_tol,
                                               abs_tol=args.abs_tol)
        equal += same
        for d in deltas:
            within += d.within
            beyond += not d.within
            if args.all or not d.within:
                print(f"{'within ' if d.within else 'beyond '} {d.path}: {d.committed:.6g} -> "
                      f"{d.now:.6g} ({_rel(d):+.2%}, tolerance {d.tolerance:.3g})")
        for k in one_side:
            print(f"OUTSIDE {k}: only in one of the two runs")
        verdict, why = judge(deltas, one_side, same, args.rel_tol)
        failed += not verdict
        print(f"{'ok     ' if verdict else 'OUTSIDE'} {f.stem}: {why}")
    print(f"compare against {args.rev}: {equal} numbers equal, {within} moved within tolerance "
          f"(rel {args.rel_tol:g}), {beyond} beyond it; {failed} of {len(files)} files outside "
          "tolerance")
    return 1 if failed else 0


def _rel(d: Delta) -> float:
    return (d.now - d.committed) / abs(d.committed) if d.committed else math.inf


def judge(deltas: list[Delta], one_side: list[str], equal: int, rel_tol: float
          ) -> tuple[bool, str]:  # fmt: skip
    """Return (within tolerance, why) for one file: counts equal, median move within rel_tol."""
    counts = [d for d in deltas if d.tolerance == 0.0]
    moves = sorted([0.0] * equal + [abs(_rel(d)) for d in deltas])
    median = moves[len(moves) // 2] if moves else 0.0
    largest = moves[-1] if moves else 0.0
    why = (f"{len(deltas)} of {len(deltas) + equal} numbers differ, median move {median:.2%}, "
           f"largest {largest:.2%}")
    if one_side:
        return False, f"{len(one_side)} numbers only on one side; {why}"
    if counts:
        return False, f"{len(counts)} counts differ; {why}"
    return median <= rel_tol, why


if __name__ == "__main__":
    raise SystemExit(main())
