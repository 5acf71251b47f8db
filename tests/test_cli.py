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
    code = ("import sys\nfrom stages import cli\ntry:\n    cli.build_parser()"
            ".parse_args(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sys.modules))")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    return set(out.split())


def test_help_imports_no_stage() -> None:
    stage_modules = set(COMMANDS.values())
    assert not _imported("--help") & stage_modules


HEAVY = {"numpy", "polars", "pyarrow", "cv2", "scipy", "torch", "pinocchio", "mcap", "yaml"}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_commands_help_imports_no_stage_and_no_heavy_library(command: str) -> None:
    got = _imported(command, "--help")
    assert "argparse" in got
    assert not got & set(COMMANDS.values())
    assert not {m.partition(".")[0] for m in got} & HEAVY


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_module_argument_is_declared_in_the_cli(command: str) -> None:
    """A command module no longer declares its own arguments: the CLI's table is the one place."""
    assert not hasattr(importlib.import_module(COMMANDS[command]), "configure")


def test_a_usage_error_needs_no_stage(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "stages.cli", "ingest", "rec.mcap"], cwd=tmp_path,
                         env=env, capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 2
    assert "the following arguments are required: -o/--output" in out.stderr


def test_a_command_module_run_with_python_m_takes_the_commands_arguments(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "stages.pipeline.report", "--help"], cwd=tmp_path,
                         env=env, capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "--against REV" in out.stdout
