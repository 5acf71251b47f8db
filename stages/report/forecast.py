"""Report sections on hand-motion forecasting: MAE heatmaps, spectral radius, fingertips, latency.

Reads the `protocols.<p>.settings.<setting>` entries of evaluate's forecast metrics: `mae_deg`
and `fingertip_mm` keyed by horizon in ms, `mae_vs_zero_velocity` (ratio), and the top-level
`spectral_radius` {setting: rho}. Latency is a wall-clock figure, so it is read from
reports/bench.json (`make bench`, benchmarks.models_latency), never from the versioned metrics.
"""

from __future__ import annotations

import math
import re
from typing import Any

from stages.plots.svg import esc, finite, heatmap, num
from stages.report.inputs import Inputs
from stages.report.models import PROTOCOLS, _figure, _protocol, dig, label, models_of
from stages.report.sections import Thesis, not_available, table
from stages.report.seeds import REPORT_RNN_MAE_500MS_DEG, REPORT_TABLE3

LATENCY_KEYS = ("p50", "p90", "p99", "mean", "max")
ROW_TITLES = {"seed": "poses in training", "lpo": "held-out participant"}
_POSES = re.compile(r"^poses(\d+)(?:-(\d+))?$")


def settings(m: dict[str, Any], protocol: str) -> dict[str, Any]:
    """Return {setting: entry} of one protocol of a forecaster's metrics."""
    s = dig(_protocol(m, protocol), "settings")
    return s if isinstance(s, dict) else {}


def _poses(name: str, entry: Any) -> list[int] | None:
    poses = dig(entry, "poses")
    if isinstance(poses, list) and poses and all(isinstance(p, int) for p in poses):
        return poses
    m = _POSES.match(name)
    if m:
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        return list(range(lo, hi + 1))
    return None


def setting_label(name: str, entry: Any) -> str:
    """Name a setting by its poses as the report does ('1,2,3'), else by its key ('lpo-p01')."""
    poses = _poses(name, entry)
    return ",".join(map(str, poses)) if poses else name


def held_poses(inputs: Inputs, proto: str, name: str) -> list[int] | None:
    """Return the poses the run's split of a setting holds (its keys 'session/pose/rep'); None
    without data/datasets/splits.json or that setting."""
    folds = dig(inputs.splits or {}, "motion", proto)
    fold = next((f for f in folds or [] if isinstance(f, dict) and f.get("name") == name), None)
    if fold is None:
        return None
    poses = set()
    for key in [*(fold.get("train") or []), *(fold.get("val") or []), *(fold.get("test") or [])]:
        part = str(key).split("/")
        if len(part) >= 2 and part[1].isdigit():
            poses.add(int(part[1]))
    return sorted(poses)


def run_label(inputs: Inputs, proto: str, name: str, entry: Any) -> str:
    """A setting's label, saying which poses this run's data held where that is fewer."""
    base = setting_label(name, entry)
    named, held = _poses(name, entry), held_poses(inputs, proto, name)
    if named is None or held is None or held == named:
        return base
    return f"{base} (data: {','.join(map(str, held)) or 'none'})"


def setting_order(s: dict[str, Any]) -> list[str]:
    """Order settings by the number of poses, then by name."""
    return sorted(s, key=lambda n: (len(_poses(n, s[n]) or [0] * 99), n))


def horizons(s: dict[str, Any]) -> list[str]:
    """Return the horizon keys (ms) present in any setting, ascending."""
    hs = {h for e in s.values() for h in (dig(e, "mae_deg") or {})}
    return sorted(hs, key=lambda h: float(h) if _number(h) is not None else math.inf)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def forecast_section(inputs: Inputs) -> str:
    """MAE heatmaps over settings and horizons per model, baselines first (the report's Fig. 6)."""
    models = models_of(inputs, "forecast")
    if not models:
        return not_available("no forecasting model metrics in reports/metrics/")
    out = [f"<p>The seed report (section 5.2, Fig. 6) states an MAE of about "
           f"{num(REPORT_RNN_MAE_500MS_DEG)} degrees at 500 ms over all joints for its RNNs "
           "trained on all 5 poses; its Fig. 6 values are given only as a picture. Colours "
           "share one scale per protocol; hover a cell for its value.</p>"]
    for proto, desc in PROTOCOLS:
        grids = {n: settings(inputs.metrics[n], proto) for n in models}
        vals = [v for g in grids.values() for e in g.values()
                for v in (dig(e, "mae_deg") or {}).values() if finite(v)]
        if not vals:
            continue
        out.append(f'<h3>{esc(desc)} ({esc(proto)})</h3><div class="grid">')
        for n in models:
            g = grids[n]
            rows, hs = setting_order(g), horizons(g)
            svg = heatmap([[dig(g[r], "mae_deg", h) for h in hs] for r in rows],
                          rows=[run_label(inputs, proto, r, g[r]) for r in rows], cols=hs,
                          title=label(inputs, n), row_title=ROW_TITLES.get(proto, "setting"),
                          col_title="horizon (ms)", unit="deg", vmin=min(vals), vmax=max(vals))
            kind = "baseline" if inputs.metrics[n].get("baseline") else "model"
            out.append(_figure(svg, f"mae-{proto}-{n}", f"{label(inputs, n)} ({kind}): "
                               "MAE in degrees over all 24 joints"))
        out.append("</div>")
        out.append(_relative_table(inputs, models, grids))
    return "".join(out)


def _relative_table(inputs: Inputs, models: list[str], grids: dict[str, dict]) -> str:
    """MAE relative to holding the last pose, at the longest horizon, per setting."""
    names = sorted({s for g in grids.values() for s in g}, key=lambda s: (
        len(_poses(s, None) or [0] * 99), s))
    rows = []
    for n in models:
        g = grids[n]
        ratios = []
        for s in names:
            r = dig(g.get(s), "mae_vs_zero_velocity")
            hs = sorted((r or {}), key=lambda h: _number(h) or 0.0)
            ratios.append(dig(r, hs[-1]) if hs else None)
        if any(finite(x) for x in ratios):
            rows.append([label(inputs, n), *ratios])
    if not rows:
        return ""
    return ("<p>MAE divided by the zero-velocity baseline's on the same test origins, at the "
            "longest horizon (below 1: better than holding the last pose).</p>"
            + table(["model", *[setting_label(s, None) for s in names]], rows, cls="num"))


def spectral_section(inputs: Inputs, names: dict[str, str]) -> str:
    """Spectral radius of the linear models' companion matrices beside the report's Table 3."""
    order = list(REPORT_TABLE3)
    cols = sorted((n for n in models_of(inputs, "forecast")
                   if inputs.metrics[n].get("spectral_radius")),
                  key=lambda n: (order.index(names[n]) if names.get(n) in order else 99, n))
    if not cols:
        return not_available("no spectral radius in the forecasting metrics")
    keys = {s for n in cols for s in inputs.metrics[n]["spectral_radius"]}
    head = ["poses in training"]
    for n in cols:
        head += [label(inputs, n), f"report Table 3 ({names.get(n, '–')})"]
    rows = []
    for s in sorted(keys, key=lambda k: (len(_poses(k, None) or [0] * 99), k)):
        row: list[object] = [setting_label(s, None)]
        for n in cols:
            row.append(dig(inputs.metrics[n]["spectral_radius"], s))
            seed = REPORT_TABLE3.get(names.get(n, ""), {}).get(s)
            row.append(Thesis(seed) if seed is not None else None)
        rows.append(row)
    return ("<p>A linear model's chain of forecasts is stable only when ρ(Γ) < 1. Report values: "
            "the seed report's Table 3, section 5.2 (approximate, '~').</p>"
            + table(head, rows, cls="num"))


def fingertip_section(inputs: Inputs) -> str:
    """Fingertip position error (mm) per horizon for each forecaster, widest seed setting."""
    rows: list[list[object]] = []
    hs: list[str] = []
    for n in models_of(inputs, "forecast"):
        g = settings(inputs.metrics[n], "seed")
        order = setting_order(g)
        ft = dig(g[order[-1]], "fingertip_mm") if order else None
        if isinstance(ft, dict):
            hs = hs or sorted(ft, key=lambda h: _number(h) or 0.0)
            rows.append([label(inputs, n), setting_label(order[-1], g[order[-1]]),
                         *[dig(ft, h) for h in hs]])
    if not rows:
        return not_available("no fingertip errors in the forecasting metrics")
    return ("<p>Mean fingertip position error through the Shadow Hand kinematics (the seed "
            "report's DH Tables 4 to 6).</p>"
            + table(["model", "poses", *[f"{h} ms (mm)" for h in hs]], rows, cls="num"))


def latency_section(inputs: Inputs) -> str:
    """Inference latency per model step (batch 1, CPU), from reports/bench.json."""
    bench = dig(inputs.bench or {}, "benchmarks", "models_latency")
    rows = []
    for n in sorted(bench) if isinstance(bench, dict) else []:
        lat = bench[n]
        if isinstance(lat, dict) and any(finite(lat.get(k)) for k in LATENCY_KEYS):
            rows.append([label(inputs, n), *[lat.get(k) for k in LATENCY_KEYS],
                         lat.get("target_p99_ms")])
    if not rows:
        return not_available("no forecaster latency in reports/bench.json (run make bench)")
    keep = [i for i in range(len(LATENCY_KEYS)) if any(r[1 + i] is not None for r in rows)]
    machine = dig(inputs.bench or {}, "machine")
    where = (f" on {esc(str(machine.get('cpus')))} CPUs ({esc(str(machine.get('platform')))})"
             if isinstance(machine, dict) else "")
    note = ("<p>Wall-clock time of one roll-out step (batch 1, CPU, one thread), measured by "
            f"<code>make bench</code>{where} and read from <code>reports/bench.json</code>, at "
            "each model's params.yaml configuration (a step costs the same whatever the weights). "
            "Timings stay out of the pipeline's versioned outputs so that a re-run gives the same "
            "bytes; the evaluate stage's own timings of the trained models are written to "
            "<code>reports/perf/</code> (untracked) and are not shown here.</p>")
    return note + table(["model", *[f"{LATENCY_KEYS[i]} (ms)" for i in keep], "target p99 (ms)"],
                        [r[:1] + [r[1 + i] for i in keep] + r[-1:] for r in rows], cls="num")
