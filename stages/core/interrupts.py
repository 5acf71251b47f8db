"""SIGINT and SIGTERM end a command cleanly at any moment, and never inside a library's work.

Four phases, one handler each:
- `early()`, from `stages/__init__.py`, while the libraries import (1-2 s): nothing is written
  yet, so a signal prints one `error:` line and exits (no 40-line KeyboardInterrupt traceback).
- `raising()`, from the CLI's guarded run: a signal raises KeyboardInterrupt or Terminated,
  which unwinds through every `finally` (temps removed, workers stopped).
- `deferred()`, around writing and renaming an output: a signal is held, and raised at the
  block's end or at a `check()` the writer makes between its own steps. Raised anywhere else, the
  exception could land in the middle of a library's multi-step work. (The SIGSEGV of issue 27,
  case 15, seen in zstd under the mcap writer, was not this but the kernel failing to deliver
  the signal at all: see stages.vision.face._openvino_core.)
- `settle()`, once the command's outcome is decided (its output renamed into place, its line
  printed): later signals are ignored, so the exit status is the outcome's, not -2 or -15.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
STATUS: dict[int, int] = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + signal number
_held: list[int] = []  # signals that arrived inside deferred()
_depth = 0  # nesting of deferred()
_settle_on_commit = False  # this process runs one command whose final rename decides it


class Terminated(BaseException):
    """SIGTERM arrived (a scheduler, `timeout` or a queue stopping us): unwind like Ctrl-C."""


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def is_command() -> bool:
    """Return whether this process is a reachcast command (`python -m stages...`, `reachcast`),
    not a test runner or a program that imports the package."""
    arg0 = sys.argv[0] if sys.argv else ""
    return arg0 == "-m" or Path(arg0).name == "reachcast" or "stages" in Path(arg0).parts


def _exit_now(signum: int, frame: Any) -> None:
    os.write(2, b"error: interrupted\n" if signum == signal.SIGINT else b"error: terminated\n")
    os._exit(STATUS.get(signum, 1))


def early() -> None:
    """While a command imports its libraries: a signal exits at once with one line."""
    if _main_thread() and is_command():
        for s in SIGNALS:
            if signal.getsignal(s) in (signal.default_int_handler, signal.SIG_DFL):
                signal.signal(s, _exit_now)


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated


def _on_signal(signum: int, frame: Any) -> None:
    if _depth:
        _held.append(signum)
        return
    _raise_for(signum)


def raising() -> dict[int, Any]:
    """Make SIGINT and SIGTERM raise (held inside deferred()); return the previous handlers."""
    if not _main_thread():
        return {}
    return {s: signal.signal(s, _on_signal) for s in SIGNALS}


def restore(previous: dict[int, Any]) -> None:
    """Put back the handlers raising() replaced."""
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def check() -> None:
    """Inside deferred(): raise a held signal now, at a point the caller chose as safe."""
    if _held:
        signum = _held[0]
        _held.clear()
        _raise_for(signum)


@contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block; one that arrived is raised when the block ends
    (unless the block is failing already: its own error wins) or at a check() inside it."""
    global _depth
    _depth += 1
    failed = False
    try:
        yield
    except BaseException:
        failed = True
        raise
    finally:
        _depth -= 1
        if not _depth and not failed:
            check()
        elif not _depth:
            _held.clear()


def settle() -> None:
    """The outcome is decided: from now on SIGINT and SIGTERM are ignored (a command only)."""
    _held.clear()
    if _main_thread():
        for s in SIGNALS:
            signal.signal(s, signal.SIG_IGN)


def settle_on_commit() -> None:
    """This process runs one command: once its result is renamed into place, it has succeeded
    (what is left is a line and the exit), so committed() settles."""
    global _settle_on_commit
    _settle_on_commit = True


def committed() -> None:
    """The command's own result was just renamed into place (stages.core.outputs.one_result)."""
    if _settle_on_commit:
        settle()
