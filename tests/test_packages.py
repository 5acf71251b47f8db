"""Each library package's __init__.py names its public API: every module, each with its line."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

STAGES = Path(__file__).resolve().parents[1] / "stages"
LIBRARIES = ("core", "io", "camera", "kinematics", "models", "sim", "vision", "plots")


@pytest.mark.parametrize("pkg", LIBRARIES)
def test_init_lists_every_module(pkg: str) -> None:
    mod = importlib.import_module(f"stages.{pkg}")
    modules = sorted(p.stem for p in (STAGES / pkg).glob("*.py") if p.stem != "__init__")
    assert mod.__all__ == modules  # regenerate the list when a module is added or removed
    doc = mod.__doc__ or ""
    assert all(f"- `{m}`:" in doc for m in modules)
