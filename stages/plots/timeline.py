"""Charts over one time axis as inline SVG: line charts with breaks, and rows of coloured spans.

Times are seconds; every chart drawn with the same span lines its time axis up with the others.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from stages.plots.svg import PALETTE, esc, nice_ticks, num


def runs(t: Sequence[float], state: Sequence[str]) -> list[tuple[float, float, str]]:
    """Collapse per-sample states into (start s, end s, state) runs; a run ends at the next one."""
    out: list[tuple[float, float, str]] = []
    for i, (ti, st) in enumerate(zip(t, state, strict=True)):
        nxt = t[i + 1] if i + 1 < len(t) else ti
        if out and out[-1][2] == st:
            out[-1] = (out[-1][0], nxt, st)
        else:
            out.append((ti, nxt, st))
    return out


WIDTH, ML, MR = 1080, 150, 16  # every chart of a page shares this x layout, px


def _xscale(span: tuple[float, float]) -> tuple[list[float], Any]:
    """Return the time ticks (s) and the s -> px map shared by a page's charts."""
    ticks = nice_ticks(span[0], span[1] if span[1] > span[0] else span[0] + 1.0, 11)
    lo, hi = ticks[0], ticks[-1]
    return ticks, lambda v: ML + (v - lo) / ((hi - lo) or 1.0) * (WIDTH - ML - MR)


def _open(height: int, title: str, kind: str) -> str:
    return (f'<svg class="chart {kind}" xmlns="http://www.w3.org/2000/svg" role="img" '
            f'viewBox="0 0 {WIDTH} {height}" width="{WIDTH}" height="{height}" '
            f'aria-label="{esc(title)}"><title>{esc(title)}</title>'
            f'<text x="{ML}" y="16" class="ttl">{esc(title)}</text>')  # fmt: skip


def _xgrid(ticks: list[float], sx: Any, top: float, bottom: float) -> str:
    return "".join(f'<line x1="{num(sx(v))}" y1="{num(top)}" x2="{num(sx(v))}" '
                   f'y2="{num(bottom)}" class="grid"/><text x="{num(sx(v))}" '
                   f'y="{num(bottom + 14)}" class="tk" text-anchor="middle">{num(v, 2)}</text>'
                   for v in ticks)  # fmt: skip


def _legend(items: Sequence[tuple[str, str]], y: float) -> str:
    out, x = [], float(ML)
    for colour, name in items:
        out.append(f'<rect x="{num(x)}" y="{num(y - 9)}" width="12" height="10" '
                   f'fill="{colour}"/><text x="{num(x + 16)}" y="{num(y)}" class="lg">'
                   f"{esc(name)}</text>")  # fmt: skip
        x += 30 + 7 * len(name)
    return "".join(out)


def chart(series: Sequence[tuple[str, Sequence[float], Sequence[float | None]]],
          span: tuple[float, float], title: str, y_label: str) -> str:  # fmt: skip
    """Draw (name, t s, y) lines over the page's time axis; a None y breaks a line."""
    ys = [float(y) for _, _, v in series for y in v if y is not None and np.isfinite(y)]
    if not ys:
        return ""
    height, top, plot_h = 230, 26, 160
    ticks, sx = _xscale(span)
    yt = nice_ticks(min(ys), max(ys), 5)

    def sy(v: float) -> float:
        return top + plot_h - (v - yt[0]) / ((yt[-1] - yt[0]) or 1.0) * plot_h

    out = [_open(height, title, "lines"), _xgrid(ticks, sx, top, top + plot_h)]
    out += [f'<line x1="{ML}" y1="{num(sy(v))}" x2="{WIDTH - MR}" y2="{num(sy(v))}" '
            f'class="grid"/><text x="{ML - 5}" y="{num(sy(v) + 4)}" class="tk" '
            f'text-anchor="end">{num(v, 3)}</text>' for v in yt]  # fmt: skip
    out.append(f'<rect x="{ML}" y="{top}" width="{WIDTH - ML - MR}" height="{plot_h}" '
               f'class="frame"/><text transform="translate({ML - 48} {num(top + plot_h / 2)}) '
               f'rotate(-90)" class="ax" text-anchor="middle">{esc(y_label)}</text>')  # fmt: skip
    for k, (_name, t, v) in enumerate(series):
        colour, run = PALETTE[k % len(PALETTE)], []
        for ti, yi in [*zip(t, v, strict=True), (None, None)]:
            if ti is not None and yi is not None and np.isfinite(yi):
                run.append(f"{num(sx(ti))},{num(sy(float(yi)))}")
                continue
            if len(run) > 1:
                out.append(f'<polyline points="{" ".join(run)}" fill="none" '
                           f'stroke="{colour}" stroke-width="1.6"/>')  # fmt: skip
            elif run:
                x, y = run[0].split(",")
                out.append(f'<circle cx="{x}" cy="{y}" r="2" fill="{colour}"/>')
            run = []
    out.append(_legend([(PALETTE[k % len(PALETTE)], n) for k, (n, _, _) in enumerate(series)],
                       height - 10))  # fmt: skip
    out.append("</svg>")
    return "".join(out)


def timeline(rows: list[tuple[str, list[tuple[float, float, str, str]]]], span: tuple[float, float],
             title: str, legend: Sequence[tuple[str, str]]) -> str:  # fmt: skip
    """Draw labelled rows of coloured spans (start s, end s, colour, tooltip) over one time axis."""
    row_h = 22
    height = 40 + row_h * len(rows) + 40
    ticks, sx = _xscale(span)
    out = [_open(height, title, "timeline"), _xgrid(ticks, sx, 28, 28 + row_h * len(rows))]
    for k, (label, spans) in enumerate(rows):
        y = 30 + row_h * k
        out.append(f'<text x="{ML - 6}" y="{y + 14}" class="tk" text-anchor="end">'
                   f"{esc(label)}</text>")  # fmt: skip
        for a, b, colour, tip in spans:
            w = max(sx(b) - sx(a), 1.5)
            out.append(f'<rect x="{num(sx(a))}" y="{y}" width="{num(w)}" height="{row_h - 6}" '
                       f'fill="{colour}"><title>{esc(tip)}</title></rect>')  # fmt: skip
    out.append(_legend(legend, height - 7))
    out.append(f'<text x="{WIDTH - MR}" y="{height - 7}" class="ax" text-anchor="end">'
               "time (s from the session's first sample)</text></svg>")  # fmt: skip
    return "".join(out)
