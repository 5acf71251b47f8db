"""`dvc repro` typed with the system Python on PATH: one line naming the fix, not a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_a_python_without_the_libraries_gets_one_line_naming_the_fix(tmp_path: Path) -> None:
    base = Path(sys.base_prefix) / "bin" / "python3"  # the interpreter the venv was made from
    probe = subprocess.run([str(base), "-c", "import importlib.util as u; print(all("
                            "u.find_spec(m) for m in ('polars', 'pinocchio', 'torch')))"],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    if probe.stdout.strip() != "False":
        pytest.skip(f"{base} has the project's libraries: no Python without them here")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONHOME")}
    env["PYTHONPATH"] = str(ROOT)
    for argv in (["-m", "stages.cli", "glove", "rec.mcap", "-o", "out.parquet"],
                 ["-m", "stages.per_recording", "glove", "--out", "o", "--sections", "glove"]):
        p = subprocess.run([str(base), *argv], cwd=tmp_path, env=env, capture_output=True,
                           text=True, timeout=120)  # fmt: skip
        assert p.returncode == 2 and p.stdout == "", p.stderr
        (line,) = p.stderr.splitlines()
        assert line.startswith(f"error: {base}") and "lacks reachcast's libraries (" in line
        assert "source .venv/bin/activate" in line and "make repro" in line
    assert sorted(x.name for x in tmp_path.iterdir()) == []
