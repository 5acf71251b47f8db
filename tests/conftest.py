"""Shared test fixtures: environment for DVC and a factory for tiny recordings."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("DVC_SITE_CACHE_DIR", str(ROOT / ".dvc" / "site-cache"))
# the digest cache of the tests' recordings (stages/core/incremental.py): not the checkout's
os.environ.setdefault("REACHCAST_STATE_DIR", tempfile.mkdtemp(prefix="reachcast-state-"))


@pytest.fixture
def root() -> Path:
    """Return the repository root."""
    return ROOT
