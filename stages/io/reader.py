"""Open any recording: MCAP file, rosbag2 folder or storage file (.db3, .mcap), ROS 1 .bag."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from stages.core.errors import RecordingError
from stages.io.base import ChannelInfo, Recording, Salvage, normalise_type
from stages.io.mcapfile import MAGIC, McapRecording

__all__ = [
    "ChannelInfo",
    "Recording",
    "RecordingError",
    "Salvage",
    "normalise_type",
    "open_recording",
]

_SQLITE_MAGIC = b"SQLite format 3\x00"
_ROS1_MAGIC = b"#ROSBAG V2.0\n"


def _sniff(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(16)
    except OSError as err:
        raise RecordingError(path, f"cannot read file: {err.strerror or err}") from err


def _require_regular(path: Path) -> None:
    """Refuse a FIFO, socket or device at once: opening one would block or never end."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        raise RecordingError(path, f"cannot read file: {err.strerror or err}") from err
    if not stat.S_ISREG(mode):
        kind = (
            "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
            else "a socket" if stat.S_ISSOCK(mode)
            else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file"
        )  # fmt: skip
        raise RecordingError(path, f"{kind}, not a recording file: give a regular file or folder")


def open_recording(path: str | Path) -> Recording:
    """Open a recording by its content; raise RecordingError (naming the file) if unreadable."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(p, "no such file or directory")
    if p.name == "metadata.yaml":  # a rosbag2 bag named by its metadata file
        p = p.parent
    if p.is_dir():
        from stages.io.bags import Rosbag2Recording

        return Rosbag2Recording(p)
    _require_regular(p)
    head = _sniff(p)
    if head.startswith(MAGIC):
        return McapRecording(p)
    if head.startswith(_SQLITE_MAGIC):
        from stages.io.bags import Rosbag2Recording

        return Rosbag2Recording(p)
    if head.startswith(_ROS1_MAGIC[:8]):
        from stages.io.ros1file import Ros1Recording

        return Ros1Recording(p)
    if not head:
        raise RecordingError(p, "empty file (0 bytes)")
    if p.suffix in (".mcap", ".db3", ".bag"):
        raise RecordingError(p, f"not a valid {p.suffix} file (unrecognised leading bytes)")
    raise RecordingError(p, "not a recording: neither MCAP, rosbag2 (.db3) nor ROS 1 bag")
