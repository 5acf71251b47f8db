"""Wall-clock records: outside every DVC output (dvc.lock hashes those), untracked, no `out`."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from stages.core.errors import ReachcastError
from stages.core.schema import write_json

PERF_DIR = Path("reports/perf")


def write_perf(record: dict[str, Any], path: Path) -> Path | None:
    """Write a timing record; a failure only warns (timings are extra)."""
    try:
        return write_json(record, path)
    except (OSError, ReachcastError) as err:
        print(f"warning: {path}: cannot write timings ({err})", file=sys.stderr)
        return None
