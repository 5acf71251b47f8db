"""Read a small file someone handed us (params, a stamp, a cache entry): bounded, never blocking.

A path may name a FIFO (a read blocks until a writer comes, perhaps never), a device (`/dev/zero`
reads forever), a symlink loop or a file far larger than any params file. `read_small` opens
without blocking, refuses anything but a regular file, and reads at most `limit` bytes, so each
of those is one error instead of a hang, a MemoryError or a traceback.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

PARAMS_LIMIT = 1 << 20  # 1 MiB: the project's params.yaml is under 20 KB
ENTRY_LIMIT = 1 << 16  # a stamp or a digest-cache entry: well under 1 KB


class Unreadable(Exception):
    """The file cannot be read as a small regular file; the message says why, in a few words."""


def read_small(path: str | Path, limit: int) -> bytes:
    """Return the bytes of the regular file at `path`, if at most `limit`; raise Unreadable."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise Unreadable("a symlink loop") from err
        raise Unreadable(err.strerror or type(err).__name__) from err
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise Unreadable(f"a {_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise Unreadable(f"{st.st_size} bytes, over the {limit}-byte limit")
        chunks, size = [], 0
        while size <= limit:  # the file may grow while it is read: never read past the limit
            block = os.read(fd, limit + 1 - size)
            if not block:
                break
            chunks.append(block)
            size += len(block)
        if size > limit:
            raise Unreadable(f"over the {limit}-byte limit")
        return b"".join(chunks)
    except OSError as err:
        raise Unreadable(err.strerror or type(err).__name__) from err
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "folder"), (stat.S_ISFIFO, "FIFO"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISSOCK, "socket")):  # fmt: skip
        if test(mode):
            return name
    return "special file"
