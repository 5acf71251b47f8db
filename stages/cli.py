"""The `reachcast` command: parse arguments, run one stage, turn errors into one `error:` line."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

from stages.core.errors import ReachcastError

# command -> module; each module defines configure(parser) and run(args) -> int.
COMMANDS: dict[str, str] = {
    "simulate": "stages.sample",
    "inspect": "stages.inspect",
    "ingest": "stages.ingest",
    "head-pose": "stages.head_pose",
    "hand-track": "stages.hand_track",
    "ee-labels": "stages.ee_labels",
    "glove": "stages.glove",
    "roles": "stages.roles_guess",
    "report": "stages.report",
}


def build_parser() -> argparse.ArgumentParser:
    """Build the parser with one subcommand per stage module that imports."""
    parser = argparse.ArgumentParser(prog="reachcast", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as err:
            if err.name == modname:
                continue  # stage not built yet
            raise
        doc = (mod.__doc__ or "").strip().splitlines()[0] if mod.__doc__ else ""
        p = sub.add_parser(name, help=doc, description=doc)
        p.add_argument("--params", default="params.yaml", help="params file (default params.yaml)")
        mod.configure(p)
        p.set_defaults(_module=mod)
    return parser


def guarded(fn: Callable[[], int | None]) -> int:
    """Run fn, turning a ReachcastError into one `error:` line and exit status 1."""
    try:
        return int(fn() or 0)
    except ReachcastError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


def stage_main(module: Any, prog: str, argv: Sequence[str] | None = None) -> int:
    """Run one stage module as `python -m`: --params, the module's own arguments, guarded run."""
    parser = argparse.ArgumentParser(prog=prog, description=module.__doc__)
    parser.add_argument("--params", default="params.yaml", help="params file (default params.yaml)")
    module.configure(parser)
    args = parser.parse_args(argv)
    return guarded(lambda: module.run(args))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return guarded(lambda: args._module.run(args))


if __name__ == "__main__":
    raise SystemExit(main())
