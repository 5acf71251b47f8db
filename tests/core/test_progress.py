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
