"""Progress lines: on stderr only, rate-limited off a terminal, a bar on one, off on request."""

from __future__ import annotations

import io
import time

import pytest

from stages.core.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_are_rate_limited(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("REACHCAST_PROGRESS", raising=False)
    out = io.StringIO()
    with Progress("head-pose s01", total=100, unit="frame", stream=out, every_s=0.05) as bar:
        for _ in range(10):
            bar.update(10)
            time.sleep(0.02)
    lines = out.getvalue().splitlines()
    assert 1 <= len(lines) <= 5  # 10 updates over ~0.2 s, at most one line per 0.05 s
    assert all(ln.startswith("head-pose s01: ") and "frames/s" in ln for ln in lines)
    assert "/100 frames (" in lines[-1]


def test_a_terminal_gets_a_bar_and_off_means_silent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("REACHCAST_PROGRESS", raising=False)
    tty = _Tty()
    with Progress("glove", total=4, stream=tty) as bar:
        bar.update(4)
    assert "glove:" in tty.getvalue() and "/4 [" in tty.getvalue()  # a tqdm bar was drawn
    monkeypatch.setenv("REACHCAST_PROGRESS", "0")
    quiet = _Tty()
    with Progress("glove", total=4, stream=quiet, every_s=0.0) as bar:
        bar.update(4)
    assert quiet.getvalue() == ""


def test_line_without_a_total_shows_the_rate() -> None:
    p = Progress("train traj_mlp", unit="member", stream=io.StringIO())
    p.n = 30
    assert p.line(p.t0 + 10.0) == "train traj_mlp: 30 members, 3.0 members/s, 10 s"


def test_a_slow_start_gives_no_rate_until_measured_and_lines_keep_coming(
        monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """Issue 29, point 7: start-up (workers, models) is not counted into the rate, the first
    line does not promise hours, and a line comes while nothing has finished yet."""
    monkeypatch.delenv("REACHCAST_PROGRESS", raising=False)
    out = io.StringIO()
    with Progress("head-pose s01", total=700, unit="frame", stream=out, every_s=0.1) as bar:
        deadline = time.monotonic() + 60
        while "starting" not in out.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)  # a start-up with no result: the ticker still writes
        assert out.getvalue().splitlines()[0].startswith("head-pose s01: 0/700 frames (0%), ")
        assert out.getvalue().splitlines()[0].endswith(", starting")
        bar.update(1)
        first = bar.line()
        assert first.endswith("measuring the rate") and "left" not in first
        t1 = bar._first[0] if bar._first else 0.0
        bar.n += 99  # 99 more frames 2 s after the first: 49.5 frames/s, 12 s left
        assert bar.rate(t1 + 2.0) == pytest.approx(49.5)
        assert bar.line(t1 + 2.0).endswith(", 49.5 frames/s, " + f"{t1 + 2.0 - bar.t0:.0f} s, "
                                           "12 s left")
    text = out.getvalue()
    assert "0.1 frames/s" not in text and "s left" not in text.splitlines()[0]


def test_a_bar_under_a_pty_counts_from_the_first_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same under a real pseudo-terminal: the bar says `starting` until the first result,
    and the first rate it shows is measured after it (never `9.16s/frame` from start-up)."""
    import os
    import pty
    import re

    monkeypatch.delenv("REACHCAST_PROGRESS", raising=False)
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a real size
    stream = os.fdopen(slave, "w", buffering=1)
    try:
        bar = Progress("head-pose s01", total=792, unit="frame", stream=stream)
        assert bar.mode == "bar"
        time.sleep(1.5)  # start-up: no frame yet, the clock moves
        bar.update(64)
        time.sleep(0.3)
        bar.update(64)
        bar.close()
        stream.flush()
        chunks = []
        import select

        while True:
            ready, _, _ = select.select([master], [], [], 0.5)
            if not ready:
                break
            chunks.append(os.read(master, 65536))
    finally:
        stream.close()
        os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert "starting" in text and "0/792" in text
    rates = [float(r) for r in re.findall(r"([\d.]+)frame/s", text)]
    slow = [float(r) for r in re.findall(r"([\d.]+)s/frame", text)]
    assert not slow, text  # a per-frame time appears only for a rate under 1 frame/s
    assert rates and min(rates) > 50, text  # 64 frames in ~0.3 s, not 64 in 1.8 s
