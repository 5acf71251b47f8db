"""Actual vs predicted 3D end-points: a static SVG projection that inline JS makes rotatable."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

from stages.plots.svg import PALETTE, esc, finite, num

Point = tuple[float, float, float]

AXIS_NAMES = ("x", "y", "z")

# The script, written once for every 3D figure on the page. It re-projects the same points with the
# same formula as `project` below when the figure is dragged or an arrow key is pressed.
SCRIPT = """(function () {
  "use strict";
  function project(v, az, el, c, r) {
    var ca = Math.cos(az), sa = Math.sin(az), ce = Math.cos(el), se = Math.sin(el);
    var x1 = v[0] * ca - v[1] * sa, y1 = v[0] * sa + v[1] * ca;
    return [(c + r * x1).toFixed(2), (c - r * (v[2] * ce - y1 * se)).toFixed(2)];
  }
  document.querySelectorAll("svg.s3d").forEach(function (svg) {
    var holder = document.getElementById(svg.id + "-data");
    if (!holder) { return; }
    var d = JSON.parse(holder.textContent);
    var az = d.azim, el = d.elev, drag = null;
    var ca = svg.querySelectorAll("circle.a"), cp = svg.querySelectorAll("circle.p");
    var le = svg.querySelectorAll("line.e"), lx = svg.querySelectorAll("line.axis");
    var tx = svg.querySelectorAll("text.axl");
    function at(el2, v, kx, ky) {
      var q = project(v, az, el, d.c, d.r);
      el2.setAttribute(kx, q[0]); el2.setAttribute(ky, q[1]);
    }
    function draw() {
      d.a.forEach(function (v, i) { at(ca[i], v, "cx", "cy"); at(le[i], v, "x1", "y1"); });
      d.p.forEach(function (v, i) { at(cp[i], v, "cx", "cy"); at(le[i], v, "x2", "y2"); });
      d.axes.forEach(function (ends, i) {
        at(lx[i], ends[0], "x1", "y1"); at(lx[i], ends[1], "x2", "y2");
        at(tx[i], ends[1], "x", "y");
      });
      svg.setAttribute("data-view", az.toFixed(3) + " " + el.toFixed(3));
    }
    function clampEl(v) { return Math.max(-1.5, Math.min(1.5, v)); }
    svg.addEventListener("pointerdown", function (ev) {
      drag = [ev.clientX, ev.clientY, az, el];
      if (svg.setPointerCapture) { svg.setPointerCapture(ev.pointerId); }
    });
    svg.addEventListener("pointermove", function (ev) {
      if (!drag) { return; }
      az = drag[2] + (ev.clientX - drag[0]) * 0.01;
      el = clampEl(drag[3] + (ev.clientY - drag[1]) * 0.01);
      draw();
    });
    svg.addEventListener("pointerup", function () { drag = null; });
    svg.addEventListener("keydown", function (ev) {
      var k = {ArrowLeft: [-0.1, 0], ArrowRight: [0.1, 0], ArrowUp: [0, -0.1], ArrowDown: [0, 0.1]};
      if (!k[ev.key]) { return; }
      az += k[ev.key][0]; el = clampEl(el + k[ev.key][1]); draw(); ev.preventDefault();
    });
    draw();
    svg.setAttribute("data-ready", "1");
  });
})();
"""


def project(v: Sequence[float], azim: float, elev: float, centre: float, radius: float) -> Point:
    """Project a normalised point (z up) to SVG x, y and depth, for azimuth/elevation in radians."""
    ca, sa, ce, se = math.cos(azim), math.sin(azim), math.cos(elev), math.sin(elev)
    x1 = v[0] * ca - v[1] * sa
    y1 = v[0] * sa + v[1] * ca
    return centre + radius * x1, centre - radius * (v[2] * ce - y1 * se), y1 * ce + v[2] * se


def _normalise(actual: Sequence[Point], predicted: Sequence[Point]) -> tuple[list, list, list]:
    """Centre the points on their bounding box, scale the largest half-range to 1 (equal axes)."""
    pts = [*actual, *predicted]
    lo = [min(p[k] for p in pts) for k in range(3)]
    hi = [max(p[k] for p in pts) for k in range(3)]
    mid = [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
    half = max((b - a) / 2 for a, b in zip(lo, hi, strict=True)) or 1.0

    def n(p: Point) -> list[float]:
        return [round((p[k] - mid[k]) / half, 4) for k in range(3)]

    cube = [[m - half for m in mid], [m + half for m in mid]]  # what each axis line spans
    return [n(p) for p in actual], [n(p) for p in predicted], cube


def scatter3d(
    actual: Sequence[Point],
    predicted: Sequence[Point],
    *,
    fig_id: str,
    title: str,
    unit: str = "m",
    azim: float = -0.9,
    elev: float = 0.45,
    size: int = 360,
) -> str:
    """Draw pairs of actual and predicted points with error segments; '' when there are none."""
    pairs = [
        (a, p) for a, p in zip(actual, predicted, strict=True)
        if all(finite(v) for v in (*a, *p))
    ]
    if not pairs:
        return ""
    na, np_, (lo, hi) = _normalise([a for a, _ in pairs], [p for _, p in pairs])
    c, r = size / 2, size * 0.3
    axes = [[[-1.0, -1.0, -1.0], [1.0 if k == i else -1.0 for k in range(3)]] for i in range(3)]
    view = f"{azim:.3f} {elev:.3f}"
    out = [
        f'<svg class="chart s3d" id="{esc(fig_id)}" xmlns="http://www.w3.org/2000/svg" role="img" '
        f'tabindex="0" viewBox="0 0 {size} {size}" width="{size}" height="{size}" '
        f'data-view="{view}" aria-label="{esc(title)}"><title>{esc(title)}</title>'
        f'<rect x="0" y="0" width="{size}" height="{size}" class="bg"/>'
    ]
    for i, (s, e) in enumerate(axes):
        x1, y1, _ = project(s, azim, elev, c, r)
        x2, y2, _ = project(e, azim, elev, c, r)
        out.append(
            f'<line class="axis" x1="{num(x1)}" y1="{num(y1)}" x2="{num(x2)}" y2="{num(y2)}"/>'
            f'<text class="axl" x="{num(x2)}" y="{num(y2)}">{AXIS_NAMES[i]} '
            f"{num(lo[i], 2)}…{num(hi[i], 2)} {esc(unit)}</text>"
        )
    for a, p in zip(na, np_, strict=True):
        ax, ay, _ = project(a, azim, elev, c, r)
        px, py, _ = project(p, azim, elev, c, r)
        out.append(f'<line class="e" x1="{num(ax)}" y1="{num(ay)}" x2="{num(px)}" y2="{num(py)}"/>')
    for cls, group, colour in (("a", na, PALETTE[0]), ("p", np_, PALETTE[1])):
        for v in group:
            x, y, _ = project(v, azim, elev, c, r)
            out.append(f'<circle class="{cls}" cx="{num(x)}" cy="{num(y)}" r="3" fill="{colour}"/>')
    out.append(
        f'<text x="8" y="{size - 24}" class="lg" fill="{PALETTE[0]}">● actual (label)</text>'
        f'<text x="8" y="{size - 8}" class="lg" fill="{PALETTE[1]}">● predicted</text>'
        f'<text x="{size - 8}" y="{size - 8}" class="tk hint" text-anchor="end">drag or arrow keys '
        "to rotate</text></svg>"
    )
    data = {"a": na, "p": np_, "axes": axes, "azim": azim, "elev": elev, "c": c, "r": r}
    blob = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")
    out.append(f'<script type="application/json" id="{esc(fig_id)}-data">{blob}</script>')
    return "".join(out)
