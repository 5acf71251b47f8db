"""The `reachcast` command line: fast start, help that matches the stages."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stages.cli import COMMANDS, HELP

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_line_is_the_module_docstring(command: str) -> None:
    doc = (importlib.import_module(COMMANDS[command]).__doc__ or "").strip().splitlines()[0]
    assert HELP[command] == doc


def _imported(*argv: str) -> set[str]:
    code = ("import sys\nfrom stages import cli\ntry:\n    cli.build_parser(sys.argv[1:])"
            ".parse_args(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sys.modules))")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    return set(out.split())


def test_help_imports_no_stage() -> None:
    stage_modules = set(COMMANDS.values())
    assert not _imported("--help") & stage_modules


def test_a_command_imports_only_its_own_stage() -> None:
    got = _imported("inspect", "--help") & set(COMMANDS.values())
    assert got == {"stages.tools.inspect_recording"}
    assert "torch" not in _imported("glove", "--help")  # nothing heavy a command does not use
    assert "argparse" in _imported("--help")
