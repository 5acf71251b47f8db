"""Progress on stderr: a tqdm bar on a terminal, one plain line every few seconds elsewhere.

Nothing goes to stdout (scripts parse it), and nothing here reaches an output file, so progress
never changes what DVC hashes. `REACHCAST_PROGRESS=0` turns it off; `=lines` forces plain lines.

A stage's first result often comes only after seconds of start-up (worker processes, models,
the first chunk of frames), and then in chunks. Counting the rate from the start gave a first
ETA of hours ("1/699 frames, 0.1 frames/s, 12040 s left") and a bar frozen at 0/792. So the
rate and the time left are measured from the first result on, and shown only once measured; a
plain line still comes every LINE_EVERY_S while nothing finishes, saying it is starting.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from types import TracebackType
from typing import Any, TextIO

LINE_EVERY_S = 5.0  # plain lines at least and at most this often (CI logs, `dvc repro` output)
BAR_REFRESH_S = 1.0  # a terminal bar's clock moves this often while nothing finishes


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
        self._first: tuple[float, int] | None = None  # (time, count) of the first result
        self._last = self.t0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bar: Any = None
        self._ticker: threading.Thread | None = None
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=unit, file=self.stream, leave=False,
                             dynamic_ncols=True, postfix="starting")  # fmt: skip
        if self.mode != "off" and self.every_s > 0:
            self._ticker = threading.Thread(target=self._tick, daemon=True,
                                            name=f"progress {label}")  # fmt: skip
            self._ticker.start()

    def _tick(self) -> None:
        """While nothing finishes: a plain line every every_s, the bar's clock every second."""
        wait = BAR_REFRESH_S if self.mode == "bar" else self.every_s
        while not self._stop.wait(wait):
            with self._lock:
                if self._bar is not None:
                    self._bar.refresh()
                elif self.mode == "lines":
                    now = time.monotonic()
                    if now - self._last >= self.every_s:
                        self._last = now
                        print(self.line(now), file=self.stream, flush=True)

    def update(self, n: int = 1) -> None:
        """Add `n` units of work done."""
        with self._lock:
            self.n += n
            now = time.monotonic()
            first = self._first is None
            if first:
                self._first = (now, self.n)
            if self._bar is not None:
                if first:  # the bar counts from here: start-up is not the rate
                    self._bar.reset(total=self.total)
                    self._bar.initial = self._bar.n = self.n
                    self._bar.set_postfix_str("", refresh=False)
                    self._bar.refresh()
                else:
                    self._bar.update(n)
            elif self.mode == "lines" and now - self._last >= self.every_s:
                self._last = now
                print(self.line(now), file=self.stream, flush=True)

    def rate(self, now: float | None = None) -> float | None:
        """Return units per second since the first result; None until a second one measures it."""
        now = now if now is not None else time.monotonic()
        if self._first is None:  # counted without update() (a caller setting n): from the start
            return self.n / max(now - self.t0, 1e-9) if self.n else None
        t1, n1 = self._first
        if self.n == n1 or now <= t1:
            return None
        return (self.n - n1) / (now - t1)

    def line(self, now: float | None = None) -> str:
        """Return the plain progress line."""
        now = now if now is not None else time.monotonic()
        el = max(now - self.t0, 0.0)
        rate = self.rate(now)
        head = f"{self.label}: {self.n}"
        if self.total:
            head += f"/{self.total} {self.unit}s ({100.0 * self.n / self.total:.0f}%)"
        else:
            head += f" {self.unit}s"
        if rate is None:
            state = "starting" if self.n == 0 else "measuring the rate"
            return f"{head}, {el:.0f} s, {state}"
        tail = ""
        if self.total:
            tail = f", {max(self.total - self.n, 0) / rate:.0f} s left" if rate > 0 else ""
        return f"{head}, {rate:.1f} {self.unit}s/s, {el:.0f} s{tail}"

    def close(self) -> None:
        """End the bar (a terminal bar disappears; plain mode prints nothing more)."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=5)
            self._ticker = None
        with self._lock:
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
