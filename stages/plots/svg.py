"""Line charts and heatmaps as inline SVG strings with deterministic number formatting."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape

# Okabe-Ito: distinguishable with the common colour-vision deficiencies, and in greyscale print.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#999933")
DASHES = ("", "6 3", "2 2", "8 3 2 3")
# Viridis at five stops, interpolated linearly between them.
_VIRIDIS = ((68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37))


def num(value: float, digits: int = 2) -> str:
    """Format `value` with at most `digits` decimals, no trailing zeros, and no '-0'."""
    text = f"{value:.{digits}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def esc(text: object) -> str:
    """Escape any text for HTML and SVG content and attributes."""
    return escape(str(text), quote=True)


def finite(value: object) -> bool:
    """Tell whether `value` is a real, finite number (not bool, None or NaN)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Return round tick values covering [lo, hi], about `count` of them."""
    if not (finite(lo) and finite(hi)):
        return [0.0, 1.0]
    if hi <= lo:
        hi = lo + (abs(lo) or 1.0)
    raw = (hi - lo) / max(count - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    start = math.floor(lo / step) * step
    ticks = [round(start, 10)]
    while ticks[-1] < hi - step * 1e-9 or len(ticks) < 2:
        ticks.append(round(start + step * len(ticks), 10))
    return ticks


@dataclass(frozen=True)
class Series:
    """One line of a chart: a name for the legend and x, y values (non-finite y breaks the line)."""

    name: str
    x: Sequence[float]
    y: Sequence[float]


def _svg_open(width: int, height: int, title: str, kind: str) -> str:
    return (
        f'<svg class="chart {kind}" xmlns="http://www.w3.org/2000/svg" role="img" '
        f'viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
        f'aria-label="{esc(title)}"><title>{esc(title)}</title>'
    )


def _legend(names: Sequence[str], x0: float, y0: float, width: float) -> tuple[str, float]:
    """Return legend markup laid out in rows from (x0, y0) and the height it takes."""
    parts, x, y = [], x0, y0
    for i, name in enumerate(names):
        w = 34 + 6.5 * len(name)
        if x + w > x0 + width and x > x0:
            x, y = x0, y + 16
        colour, dash = PALETTE[i % len(PALETTE)], DASHES[(i // len(PALETTE)) % len(DASHES)]
        dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
        parts.append(
            f'<line x1="{num(x)}" y1="{num(y)}" x2="{num(x + 22)}" y2="{num(y)}" '
            f'stroke="{colour}" stroke-width="2.5"{dash_attr}/>'
            f'<text x="{num(x + 26)}" y="{num(y + 4)}" class="lg">{esc(name)}</text>'
        )
        x += w
    return "".join(parts), y - y0 + 16


def line_chart(
    series: Sequence[Series],
    *,
    title: str,
    x_label: str,
    y_label: str,
    log_y: bool = False,
    width: int = 540,
    height: int = 300,
) -> str:
    """Draw `series` as lines with markers; return '' when no series has a finite point."""
    pts = [
        [(float(x), float(y)) for x, y in zip(s.x, s.y, strict=False)
         if finite(x) and finite(y) and (not log_y or y > 0)]
        for s in series
    ]
    allp = [p for ps in pts for p in ps]
    if not allp:
        return ""
    ml, mr, mt = 62, 16, 28
    legend, lh = _legend([s.name for s in series], ml, 0, width - ml - mr)
    plot_h = height - mt - 44
    total_h = height + round(lh)
    xs, ys = [p[0] for p in allp], [p[1] for p in allp]
    xt = nice_ticks(min(xs), max(xs), 6)
    if log_y:
        lo, hi = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
        hi = hi if hi > lo else lo + 1
        yt = [10.0**e for e in range(lo, hi + 1)]
        ty = [math.log10(v) for v in yt]
    else:
        yt = nice_ticks(min(0.0, min(ys)), max(ys), 5)
        ty = yt
    x0, x1, y0, y1 = xt[0], xt[-1], ty[0], ty[-1]
    pw = width - ml - mr

    def sx(v: float) -> float:
        return ml + (v - x0) / ((x1 - x0) or 1.0) * pw

    def sy(v: float) -> float:
        t = math.log10(v) if log_y else v
        return mt + plot_h - (t - y0) / ((y1 - y0) or 1.0) * plot_h

    out = [_svg_open(width, total_h, title, "line")]
    out.append(f'<text x="{ml}" y="16" class="ttl">{esc(title)}</text>')
    for v in xt:
        out.append(
            f'<line x1="{num(sx(v))}" y1="{mt}" x2="{num(sx(v))}" y2="{mt + plot_h}" class="grid"/>'
            f'<text x="{num(sx(v))}" y="{mt + plot_h + 15}" class="tk" text-anchor="middle">'
            f"{num(v, 3)}</text>"
        )
    for v in yt:
        label = f"{v:g}" if log_y else num(v, 3)
        out.append(
            f'<line x1="{ml}" y1="{num(sy(v))}" x2="{ml + pw}" y2="{num(sy(v))}" class="grid"/>'
            f'<text x="{ml - 5}" y="{num(sy(v) + 4)}" class="tk" text-anchor="end">{label}</text>'
        )
    out.append(
        f'<rect x="{ml}" y="{mt}" width="{pw}" height="{plot_h}" class="frame"/>'
        f'<text x="{num(ml + pw / 2)}" y="{mt + plot_h + 32}" class="ax" '
        f'text-anchor="middle">{esc(x_label)}</text>'
        f'<text transform="translate(14 {num(mt + plot_h / 2)}) rotate(-90)" class="ax" '
        f'text-anchor="middle">{esc(y_label)}</text>'
    )
    for i, (s, ps) in enumerate(zip(series, pts, strict=True)):
        colour, dash = PALETTE[i % len(PALETTE)], DASHES[(i // len(PALETTE)) % len(DASHES)]
        dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
        if len(ps) > 1:
            d = " ".join(f"{num(sx(x))},{num(sy(y))}" for x, y in ps)
            out.append(
                f'<polyline points="{d}" fill="none" stroke="{colour}" '
                f'stroke-width="2"{dash_attr}/>'
            )
        if len(ps) <= 25:
            for x, y in ps:
                out.append(
                    f'<circle cx="{num(sx(x))}" cy="{num(sy(y))}" r="3" fill="{colour}">'
                    f"<title>{esc(s.name)}: {num(x, 3)}, {num(y, 3)}</title></circle>"
                )
    out.append(f'<g transform="translate(0 {height})">{legend}</g>')
    out.append("</svg>")
    return "".join(out)


def colour_scale(t: float) -> str:
    """Return the viridis colour at `t` in [0, 1] as #rrggbb."""
    t = min(max(t, 0.0), 1.0) * (len(_VIRIDIS) - 1)
    i = min(int(t), len(_VIRIDIS) - 2)
    f = t - i
    rgb = (round(a + (b - a) * f) for a, b in zip(_VIRIDIS[i], _VIRIDIS[i + 1], strict=True))
    return "#" + "".join(f"{c:02x}" for c in rgb)


def heatmap(
    values: Sequence[Sequence[float | None]],
    *,
    rows: Sequence[str],
    cols: Sequence[str],
    title: str,
    row_title: str,
    col_title: str,
    unit: str,
    vmin: float,
    vmax: float,
    cell: int = 46,
) -> str:
    """Draw a grid of coloured cells with their values (None: 'n/a'); '' when nothing is finite."""
    if not any(finite(v) for r in values for v in r):
        return ""
    ml, mt = 30 + max(7 * max((len(r) for r in rows), default=1), 24), 44
    width = ml + cell * len(cols) + 12
    height = mt + cell * len(rows) + 22
    span = (vmax - vmin) or 1.0
    out = [_svg_open(width, height, title, "heat")]
    out.append(f'<text x="4" y="16" class="ttl">{esc(title)}</text>')
    out.append(
        f'<text x="{num(ml + cell * len(cols) / 2)}" y="{mt + cell * len(rows) + 16}" '
        f'class="ax" text-anchor="middle">{esc(col_title)}</text>'
    )
    for j, c in enumerate(cols):
        out.append(
            f'<text x="{num(ml + cell * (j + 0.5))}" y="{mt - 6}" '
            f'class="tk" text-anchor="middle">{esc(c)}</text>'
        )
    out.append(
        f'<text transform="translate(12 {num(mt + cell * len(rows) / 2)}) rotate(-90)" '
        f'class="ax" text-anchor="middle">{esc(row_title)}</text>'
    )
    for i, (r, vals) in enumerate(zip(rows, values, strict=True)):
        y = mt + cell * i
        out.append(
            f'<text x="{ml - 5}" y="{num(y + cell / 2 + 4)}" class="tk" text-anchor="end">'
            f"{esc(r)}</text>"
        )
        for j, v in enumerate(vals):
            x = ml + cell * j
            tip = f"{row_title} {r}, {col_title} {cols[j]}"
            if v is not None and finite(v):
                t = (float(v) - vmin) / span
                fill, ink, label = colour_scale(t), ("#000" if t > 0.6 else "#fff"), num(v, 1)
            else:
                fill, ink, label = "#e6e6e6", "#555", "n/a"
            out.append(
                f'<g class="cell"><rect x="{x}" y="{y}" width="{cell}" height="{cell}" '
                f'fill="{fill}" stroke="#fff"/><text x="{num(x + cell / 2)}" '
                f'y="{num(y + cell / 2 + 4)}" fill="{ink}" class="cv" text-anchor="middle">'
                f"{label}</text><title>{esc(tip)}: {label} {esc(unit)}</title></g>"
            )
    out.append("</svg>")
    return "".join(out)


def bar_chart(
    labels: Sequence[str],
    values: Sequence[float],
    *,
    title: str,
    unit: str,
    width: int = 620,
    bar: int = 16,
) -> str:
    """Draw one horizontal bar per label, longest first as given; '' when no value is finite."""
    rows = [(str(lab), float(v)) for lab, v in zip(labels, values, strict=True)
            if finite(v) and v >= 0]
    if not rows:
        return ""
    ml = 12 + max(7 * max(len(lab) for lab, _ in rows), 40)
    mr, mt = 70, 28
    pw = width - ml - mr
    ticks = nice_ticks(0.0, max(v for _, v in rows), 5)
    top = ticks[-1] or 1.0
    height = mt + (bar + 4) * len(rows) + 30
    out = [_svg_open(width, height, title, "bar")]
    out.append(f'<text x="4" y="16" class="ttl">{esc(title)}</text>')
    bottom = mt + (bar + 4) * len(rows)
    for t in ticks:
        x = ml + t / top * pw
        out.append(
            f'<line x1="{num(x)}" y1="{mt}" x2="{num(x)}" y2="{bottom}" class="grid"/>'
            f'<text x="{num(x)}" y="{bottom + 14}" class="tk" text-anchor="middle">'
            f"{num(t, 3)}</text>"
        )
    out.append(f'<text x="{num(ml + pw / 2)}" y="{bottom + 28}" class="ax" '
               f'text-anchor="middle">{esc(unit)}</text>')
    for i, (lab, v) in enumerate(rows):
        y = mt + (bar + 4) * i
        w = v / top * pw
        out.append(
            f'<g class="bar"><text x="{ml - 5}" y="{num(y + bar - 4)}" class="tk" '
            f'text-anchor="end">{esc(lab)}</text><rect x="{ml}" y="{y}" width="{num(w)}" '
            f'height="{bar}" fill="{PALETTE[0]}"/><text x="{num(ml + w + 4)}" '
            f'y="{num(y + bar - 4)}" class="tk">{num(v, 1)}</text>'
            f"<title>{esc(lab)}: {num(v, 2)} {esc(unit)}</title></g>"
        )
    out.append("</svg>")
    return "".join(out)
