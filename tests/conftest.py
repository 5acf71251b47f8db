"""Shared test fixtures: environment for DVC and a factory for tiny recordings."""

from __future__ import annotations

# first: the package pins NumPy, OpenCV, torch and the rest to one CPU level as it loads
# (stages.cpu), which works only before any of them is imported by a test module
import stages  # noqa: F401  # isort: skip

import atexit
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("DVC_SITE_CACHE_DIR", str(ROOT / ".dvc" / "site-cache"))
# the digest cache of the tests' recordings (stages/core/incremental.py): not the checkout's,
# and removed when the run ends (pytest-xdist's workers inherit the controller's)
if "REACHCAST_STATE_DIR" not in os.environ:
    _STATE = tempfile.mkdtemp(prefix="reachcast-state-")
    os.environ["REACHCAST_STATE_DIR"] = _STATE
    atexit.register(shutil.rmtree, _STATE, ignore_errors=True)


@pytest.fixture
def progress_lines(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Progress as plain lines, one at every update (a short run shows its lines); the bars made.

    Returns the list every stages.core.progress.Progress made during the test is appended to.
    """
    from stages.core import progress

    bars: list[Any] = []
    real = progress.Progress.__init__

    def every_update(self: progress.Progress, label: str, **kw: Any) -> None:
        real(self, label, **{**kw, "every_s": 0.0})
        bars.append(self)

    monkeypatch.setenv("REACHCAST_PROGRESS", "lines")
    monkeypatch.setattr(progress.Progress, "__init__", every_update)
    return bars


@pytest.fixture
def root() -> Path:
    """Return the repository root."""
    return ROOT


_SLOW = Path(__file__).with_name("slow_tests.txt")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark slow the tests (or whole files) tests/slow_tests.txt lists, an entry ending in `*`
    being a prefix: `make test-fast` runs `pytest -m "not slow"`, `make test` runs everything."""
    listed = {ln.strip() for ln in _SLOW.read_text().splitlines()
              if ln.strip() and not ln.startswith("#")}  # fmt: skip
    prefixes = tuple(e[:-1] for e in listed if e.endswith("*"))
    root = Path(__file__).resolve().parent.parent
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(root).as_posix()
        test = f"{rel}::{item.name}"
        if rel in listed or test in listed or test.startswith(prefixes or ("\0",)):
            item.add_marker(pytest.mark.slow)
