"""Fixtures of the export tests: the synthetic inputs and one export of them, made once per run
(tests/export/lerobot_inputs.py) and shared by the tests."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from lerobot_inputs import build_inputs, export, params_file


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic inputs, built once per test run."""
    return build_inputs(tmp_path_factory.mktemp("export-inputs"))


@pytest.fixture(scope="session")
def export_folder(inputs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The export of the synthetic inputs (h264 and av1 are both tested elsewhere: av1 here)."""
    out = tmp_path_factory.mktemp("export") / "lerobot"
    assert export(inputs, out, params_file(inputs)) == 0
    return out


@pytest.fixture
def copy_of(export_folder: Path, tmp_path: Path) -> Path:
    """A copy of the reach export the test may damage."""
    dst = tmp_path / "reach"
    shutil.copytree(export_folder / "reach", dst)
    return dst
