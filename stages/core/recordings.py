"""Find recordings under a folder and name their sessions safely."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from stages.core.errors import ReachcastError

_SAFE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
RECORDING_SUFFIXES = (".mcap", ".bag", ".db3")


@dataclass(frozen=True)
class DatasetParams:
    """params.yaml `dataset`: which recordings the per-recording stages process."""

    raw_dir: str  # a folder of recordings (.mcap, .bag, .db3 or a ROS 2 bag folder each)


def session_name(recording: str | Path) -> str:
    """Return the session name of a recording (its file or folder stem), refusing unsafe names.

    The name becomes a path under data/, so it may hold only letters, digits, '.', '_' and '-',
    may not start with a dot, and so can never climb out of data/ (no '/', no '..').
    """
    p = Path(recording)
    stem = p.name if p.is_dir() else p.stem
    if not _SAFE.match(stem) or ".." in stem:
        raise ReachcastError(
            f"{recording}: session name '{stem}' is not safe as a folder name "
            "(use letters, digits, '.', '_', '-'; no leading dot, no '..')"
        )
    return stem


def is_recording(p: Path) -> bool:
    """Return whether `p` looks like a recording: an .mcap/.bag file or a rosbag2 folder."""
    if p.is_file():
        return p.suffix in (".mcap", ".bag")
    if p.is_dir():
        return (p / "metadata.yaml").exists() or any(
            c.suffix in (".db3", ".mcap") for c in p.iterdir() if c.is_file()
        )
    return False


def ignored_entries(raw_dir: str | Path) -> list[str]:
    """Return the names under `raw_dir` that are not taken as recordings (hidden files, others)."""
    root = Path(raw_dir)
    return [
        p.name
        for p in sorted(root.iterdir())
        if p.name != "truth" and p not in find_recordings(root)
    ]


def find_recordings(raw_dir: str | Path) -> list[Path]:
    """Return the recordings directly under `raw_dir`, sorted by name.

    truth/ and hidden entries (names starting with '.', such as macOS's `._x.mcap` resource
    forks) are never recordings; `ignored_entries` lists what was passed over.
    """
    root = Path(raw_dir)
    if not root.is_dir():
        raise ReachcastError(f"{root}: recordings folder does not exist")
    found = [
        p
        for p in sorted(root.iterdir())
        if p.name != "truth" and not p.name.startswith(".") and is_recording(p)
    ]
    names: dict[str, Path] = {}
    for p in found:
        s = session_name(p)
        if s in names:
            raise ReachcastError(f"{p}: session name '{s}' also used by {names[s]}")
        names[s] = p
    return found
