"""Run a per-recording stage over every recording of dataset.raw_dir (the DVC entry point).

`python -m stages.per_recording head-pose --out data/features/head_pose --sections roles head_pose`
runs `reachcast head-pose REC -o OUT/<session>.parquet` for each recording whose bytes, params
sections or code (its import closure) changed since its last run (stamps,
stages/core/incremental.py); recordings without the stage's role (say, no face camera) are listed
as skipped in OUT/_summary.json, and an error is raised only when no recording has the role.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
from pathlib import Path
from typing import Any

from stages.cli import COMMANDS, guarded, run_command
from stages.code_deps import ROOT, closure
from stages.core.errors import MissingRoleError, ReachcastError
from stages.core.incremental import prune, run_each
from stages.core.params import load_yaml
from stages.core.recordings import find_recordings, ignored_entries, session_name
from stages.core.schema import write_json


def code_version(command: str, extra: list[str] | None = None) -> str:
    """Return a digest of the code `command` runs: its import closure, as the stage's deps list.

    That is every `stages.*` module reached from this module and the command's (stages.code_deps),
    plus any `extra` files or folders (the old `--code`, still accepted); a change to any of them
    re-runs every recording.
    """
    h = hashlib.blake2b(digest_size=16)
    for rel in closure([__name__, COMMANDS[command]]):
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
) -> dict[str, Any]:
    """Run one per-recording command over all recordings (or one shard of them); summarise.

    `code`: extra files or folders for the code digest, on top of the command's import closure.
    """
    mod = importlib.import_module(COMMANDS[command])
    params = load_yaml(params_path)
    raw_dir = params["dataset"]["raw_dir"]
    index, count = shard
    recs = [r for i, r in enumerate(find_recordings(raw_dir)) if i % count == index]
    # `workers` changes how fast, not what: it stays out of the stamp (outputs do not depend on it)
    config = {s: _without_workers(params.get(s)) for s in sections}
    missing: dict[str, str] = {}

    def work(rec: Path, out: Path) -> None:
        parser = argparse.ArgumentParser()
        parser.add_argument("--params", default=params_path)
        mod.configure(parser)
        args = parser.parse_args([str(rec), "-o", str(out), "--params", params_path])
        run_command(mod, args)  # the same output checks and all-or-nothing write as the CLI

    def guarded_work(rec: Path, out: Path) -> None:
        try:
            work(rec, out)
        except MissingRoleError as err:
            missing[rec.name] = str(err)
            raise _Skip from err

    done: dict[str, list[str]] = {"ran": [], "skipped": []}
    version = code_version(command, code)
    for rec in recs:
        try:
            d = run_each(
                [rec],
                lambda r: out_dir / f"{session_name(r)}{suffix}",
                config,
                version,
                guarded_work,
            )
        except _Skip:
            continue
        done["ran"] += d["ran"]
        done["skipped"] += d["skipped"]
    have = [session_name(r) for r in recs if r.name not in missing]
    # a shard only knows its own recordings, so only a whole run prunes outputs of removed ones
    removed = prune(out_dir, have, suffix=suffix) if count == 1 else []
    if recs and not have:
        first = next(iter(missing.values()))
        raise ReachcastError(f"{command}: no recording in {raw_dir} has the needed role ({first})")
    summary = {
        "command": command,
        "recordings": len(recs),
        "ran": sorted(done["ran"]),
        "up_to_date": sorted(done["skipped"]),
        "without_role": dict(sorted(missing.items())),
        "removed": removed,
        "ignored_entries": ignored_entries(raw_dir),
    }
    if count == 1:
        write_json(summary, out_dir / "_summary.json")
    return summary


def _without_workers(section: Any) -> Any:
    if isinstance(section, dict):
        return {k: v for k, v in section.items() if k != "workers"}
    return section


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        i, n = -1, 0
    if not 0 <= i < n:
        raise ReachcastError(f"--shard {text!r}: expected I/N with 0 <= I < N")
    return i, n


class _Skip(Exception):
    """A recording without the stage's role."""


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
    args = ap.parse_args(argv)

    def go() -> int:
        shard = _shard(args.shard)
        s = run_all(args.command, args.out, args.params, args.sections, args.code, args.suffix,
                    shard)
        print(
            f"{args.command}: {len(s['ran'])} ran, {len(s['up_to_date'])} up to date, "
            f"{len(s['without_role'])} without the role, {len(s['removed'])} removed"
        )
        return 0

    return guarded(go)


if __name__ == "__main__":
    raise SystemExit(main())
