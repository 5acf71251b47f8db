"""Stop a command at once, with one line naming the fix, when its Python lacks reachcast's
libraries: `dvc repro` typed without the project's venv on PATH runs dvc.yaml's `python` from
the system, and the first stage used to die with a `ModuleNotFoundError` traceback.
"""

from __future__ import annotations

import importlib.util
import os
import sys

# one top-level module per heavy dependency a stage imports (find_spec imports none of them)
REQUIRED = ("numpy", "polars", "pyarrow", "scipy", "cv2", "torch", "pinocchio", "yaml", "mcap")


def missing() -> list[str]:
    """Return the required modules this Python cannot find."""
    return [m for m in REQUIRED if importlib.util.find_spec(m) is None]


def check() -> None:
    """Exit with status 2 and one `error:` line if this Python lacks a required module."""
    lacking = missing()
    if lacking:
        os.write(2, (f"error: {sys.executable} lacks reachcast's libraries ({', '.join(lacking)}):"
                     " run `source .venv/bin/activate` (after `make setup`) and then `dvc repro`,"
                     " or run `make repro`\n").encode())
        os._exit(2)
