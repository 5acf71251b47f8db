"""Progress on stderr: a tqdm bar on a terminal, one plain line every few seconds elsewhere.

Nothing goes to stdout (scripts parse it), and nothing here reaches an output file, so progress
never changes what DVC hashes. `REACHCAST_PROGRESS=0` turns it off; `=lines` forces plain lines.
"""

from __future__ import annotations

import os
import sys
import time
from types import TracebackType
from typing import Any, TextIO

LINE_EVERY_S = 5.0  # plain lines at most this often (CI logs, `dvc repro` output)


def _mode(stream: TextIO) -> str:
    env = os.environ.get("REACHCAST_PROGRESS", "").strip().lower()
    if env in ("0", "off", "no", "false"):
        return "off"
    if env == "lines":
        return "lines"
    isatty = getattr(stream, "isatty", None)
    return "bar" if isatty is not None and isatty() else "lines"


class Progress:
    """Count work done; show rate and, when the total is known, percent and time left.

    with Progress("head-pose s01", total=n_frames, unit="frame") as bar:
        for ...: bar.update(1)
    """

    def __init__(
        self,
        label: str,
        *,
        total: int | None = None,
        unit: str = "item",
        stream: TextIO | None = None,
        every_s: float = LINE_EVERY_S,
    ) -> None:
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = every_s
        self.mode = _mode(self.stream)
        self.n = 0
        self.t0 = time.monotonic()
        self._last = self.t0
        self._bar: Any = None
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=unit, file=self.stream, leave=False,
                             dynamic_ncols=True)  # fmt: skip

    def update(self, n: int = 1) -> None:
        """Add `n` units of work done."""
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.mode == "lines":
            now = time.monotonic()
            if now - self._last >= self.every_s:
                self._last = now
                print(self.line(now), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        """Return the plain progress line."""
        el = max((now if now is not None else time.monotonic()) - self.t0, 1e-9)
        rate = self.n / el
        parts = [f"{self.label}: {self.n}"]
        if self.total:
            parts[0] += f"/{self.total} {self.unit}s ({100.0 * self.n / self.total:.0f}%)"
            left = (self.total - self.n) / rate if rate > 0 else float("inf")
            tail = f", {left:.0f} s left" if left != float("inf") else ""
        else:
            parts[0] += f" {self.unit}s"
            tail = ""
        return f"{parts[0]}, {rate:.1f} {self.unit}s/s, {el:.0f} s{tail}"

    def close(self) -> None:
        """End the bar (a terminal bar disappears; plain mode prints nothing more)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
