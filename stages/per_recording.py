"""Run a per-recording stage over every recording of dataset.raw_dir (the DVC entry point).

`python -m stages.per_recording head-pose --out data/features/head_pose --sections roles head_pose`
runs `reachcast head-pose REC -o OUT/<session>.parquet` for each recording whose bytes, params
sections or code (its import closure) changed since its last run (stamps,
stages/core/incremental.py); recordings without the stage's role (say, no face camera) are listed
in OUT/_summary.json, and an error is raised only when no recording has the role.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import sys
from pathlib import Path
from typing import Any

from stages.cli import COMMANDS, guarded, run_on
from stages.core import executor
from stages.core.code_deps import ROOT, closure
from stages.core.errors import ReachcastError
from stages.core.incremental import prune
from stages.core.params import load_section, load_yaml
from stages.core.perf import write_perf
from stages.core.recordings import DatasetParams, find_recordings, ignored_entries, session_name
from stages.core.schema import read_json, write_json

# params that change how fast a stage runs, never its outputs (each has a test of that)
SPEED_ONLY = frozenset({"workers", "landmark_batch"})


def code_version(command: str, extra: list[str] | None = None) -> str:
    """Return a digest of the code `command` runs: its import closure, as the stage's deps list.

    That is every `stages.*` module reached from this module and the command's
    (stages.core.code_deps),
    plus any `extra` files or folders (the old `--code`, still accepted); a change to any of them
    re-runs every recording.
    """
    h = hashlib.blake2b(digest_size=16)
    for rel in closure(["stages.per_recording", COMMANDS[command]]):  # not __name__ (-m)
        h.update(f"{rel.as_posix()}\0".encode())
        h.update((ROOT / rel).read_bytes())
    for root in sorted(extra or []):
        p = Path(root)
        files = [p] if p.is_file() else sorted(p.rglob("*.py"))
        for f in files:
            h.update(f"{f}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def run_all(
    command: str,
    out_dir: Path,
    params_path: str,
    sections: list[str],
    code: list[str] | None = None,
    suffix: str = ".parquet",
    shard: tuple[int, int] = (0, 1),
    perf_dir: Path | None = None,
) -> dict[str, Any]:
    """Run one per-recording command over all recordings (or one shard of them); summarise.

    `code`: extra files or folders for the code digest, on top of the command's import closure.
    Recordings run where params' `cluster` says (stages/core/executor.py); per-recording timings
    go to perf_dir/<command>.json (None: nowhere), never into out_dir.
    """
    params = load_yaml(params_path)
    raw_dir = load_section(DatasetParams, "dataset", params_path).raw_dir
    index, count = shard
    every = find_recordings(raw_dir)
    if not every:  # an unmounted share or a wrong path: never a reason to delete every output
        raise ReachcastError(f"dataset.raw_dir {raw_dir}: holds no recording (empty, or a share "
                             "not mounted?); nothing run, nothing removed")
    recs = [r for i, r in enumerate(every) if i % count == index]
    # SPEED_ONLY keys change how fast, not what: they stay out of the stamp (outputs do not
    # depend on them, tests check it), so changing one runs no recording again
    config = {s: _without_speed_keys(params.get(s)) for s in sections}
    missing: dict[str, str] = {}
    done: dict[str, list[str]] = {"ran": [], "skipped": []}
    version = code_version(command, code)
    units = [(rec, out_dir / f"{session_name(rec)}{suffix}") for rec in recs]
    tag = "" if count == 1 else f".shard{index}of{count}"
    perf = perf_dir / f"{command}{tag}.json" if perf_dir is not None else None
    for o in executor.run(work_one, (command,), units, params_path, sections, config, version,
                          label=command, perf=perf):  # fmt: skip
        if o.status == "without_role":
            missing[o.recording] = o.reason
        else:
            done["ran" if o.status == "ran" else "skipped"].append(o.recording)
    have = [session_name(r) for r in recs if r.name not in missing]
    # a shard only knows its own recordings, so only a whole run prunes outputs of removed ones
    removed, left = prune(out_dir, have, suffix=suffix) if count == 1 else ([], [])
    without = {session_name(Path(r)) for r in missing}
    for name in removed:
        lacks_role = any(name == w or name.startswith((f"{w}.", f"{w}/")) for w in without)
        why = ("its recording no longer has the stage's role" if lacks_role
               else f"its recording is no longer in {raw_dir}")
        print(f"{command}: removed {out_dir / name} ({why})", file=sys.stderr)
    if left:
        shown = ", ".join(left[:10]) + (f" and {len(left) - 10} more" if len(left) > 10 else "")
        print(f"warning: {command}: left {len(left)} entries in {out_dir} that this stage did not "
              f"write: {shown}", file=sys.stderr)
    if recs and not have:
        first = next(iter(missing.values()))
        raise ReachcastError(f"{command}: no recording in {raw_dir} has the needed role ({first})")
    # _summary.json is a DVC output: only what the recordings and params decide goes in, so a
    # from-scratch run, an incremental one and a sharded one write the same bytes. What this run
    # did (ran, up to date, removed) is on stdout and in the perf record, outside the hashes.
    summary = {
        "command": command,
        "recordings": len(recs),
        "without_role": dict(sorted(missing.items())),
        "ignored_entries": ignored_entries(raw_dir),
    }
    if count == 1:
        write_json(summary, out_dir / "_summary.json")
        if perf is not None and removed:
            _note_removed(perf, removed)
    return {**summary, "ran": sorted(done["ran"]), "up_to_date": sorted(done["skipped"]),
            "removed": removed}


def _note_removed(perf: Path, removed: list[str]) -> None:
    """Add the outputs this run removed (their recordings are gone) to its perf record."""
    try:
        record = read_json(perf) if perf.is_file() else {}
    except ReachcastError as err:  # the record is extra: only warn
        print(f"warning: {perf}: cannot record the removed outputs ({err})", file=sys.stderr)
        return
    write_perf({**record, "removed": removed}, perf)


def work_one(rec: Path, out: Path, params_path: str, command: str) -> None:
    """Run one per-recording command on one recording (the CLI's checks, all-or-nothing write)."""
    run_on(importlib.import_module(COMMANDS[command]), rec, out, params_path)


def _without_speed_keys(section: Any) -> Any:
    if isinstance(section, dict):
        return {k: v for k, v in section.items() if k not in SPEED_ONLY}
    return section


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        i, n = -1, 0
    if not 0 <= i < n:
        raise ReachcastError(f"--shard {text!r}: expected I/N with 0 <= I < N")
    return i, n


def main(argv: list[str] | None = None) -> int:
    """Parse arguments and run."""
    ap = argparse.ArgumentParser(prog="python -m stages.per_recording")
    ap.add_argument("command", choices=sorted(COMMANDS))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--sections", nargs="+", required=True, help="params sections the stage reads")
    ap.add_argument("--code", nargs="+", default=[],
                    help="extra code files/folders for the digest (the import closure is in it)")
    ap.add_argument("--suffix", default=".parquet", help="output suffix ('' for a folder)")
    ap.add_argument("--shard", default="0/1", help="I/N: recordings I, I+N, ... only")
    ap.add_argument("--perf-dir", type=Path, default=Path("reports/perf"),
                    help="per-recording timings (untracked; not a DVC output)")
    args = ap.parse_args(argv)

    def go() -> int:
        shard = _shard(args.shard)
        s = run_all(args.command, args.out, args.params, args.sections, args.code, args.suffix,
                    shard, args.perf_dir)
        print(
            f"{args.command}: {len(s['ran'])} ran, {len(s['up_to_date'])} up to date, "
            f"{len(s['without_role'])} without the role, {len(s['removed'])} removed"
        )
        return 0

    return guarded(go, settle=argv is None)


if __name__ == "__main__":
    raise SystemExit(main())
