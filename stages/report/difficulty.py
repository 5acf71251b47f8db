"""Report sections on the hard trials: trials in and kept, errors by difficulty, error vs gap.

Reads reports/metrics/reach_dataset.json (participants, fractions: kept and dropped by reason,
end_source), each reach model's metrics `protocols.<p>.difficulty.<fraction>.<group>` (n,
mean_cm, mean_cm_ci95, written by evaluate) and reports/plots/<model>/error_vs_gap.json.
"""

from __future__ import annotations

from typing import Any

from stages.plots.svg import Series, esc, finite, line_chart, num
from stages.report.inputs import Inputs
from stages.report.models import PROTOCOLS, _figure, _with_ci, dig, label, models_of
from stages.report.sections import Raw, not_available, table

GROUPS = (("all", "all kept"), ("never_lost", "never lost"), ("gap_bridged", "gap bridged"),
          ("lost_at_end", "lost at the end"), ("head_turned", "head turned"))


def reach_books(inputs: Inputs) -> dict[str, Any] | None:
    """Return reach_dataset's metrics (trials in, kept, dropped), or None when absent."""
    return next((d for stage, _, d in inputs.stage_metrics if stage == "reach_dataset"), None)


def kept_line(inputs: Inputs) -> str:
    """One sentence: how many trials the reach tables are computed on."""
    b = reach_books(inputs)
    if not b or not finite(b.get("kept")) or not finite(b.get("trials_in")):
        return ""
    return (f"<p>Computed on the {b['kept']} of {b['trials_in']} trials the reach dataset kept "
            "(a trial is kept when its reach and label are known; marker gaps are bridged, "
            "see the next section). Each cell's n is the number of test rows.</p>")


def _reasons(d: Any) -> str:
    if not isinstance(d, dict):
        return "–"
    parts = [f"{esc(k)}: {v}" for k, v in sorted(d.items()) if finite(v) and v]
    return "; ".join(parts) if parts else "none"


def trials_section(inputs: Inputs) -> str:
    """Trials in and kept per participant and per observed fraction, drops by reason."""
    b = reach_books(inputs)
    if not b:
        return not_available("no reports/metrics/reach_dataset.json")
    out = [f"<p>{b.get('kept')} of {b.get('trials_in')} trials kept; trials dropped: "
           f"{_reasons(b.get('dropped'))}.</p>"]
    parts = b.get("participants")
    if isinstance(parts, dict) and parts:
        rows = [[p, v.get("trials_in"), v.get("kept")] for p, v in sorted(parts.items())
                if isinstance(v, dict)]
        out.append(table(["participant", "trials in", "kept"], rows, cls="num"))
    fracs = b.get("fractions")
    if isinstance(fracs, dict) and fracs:
        rows = [[k, v.get("kept"), Raw(_reasons(v.get("dropped")))]
                for k, v in sorted(fracs.items(), key=lambda kv: float(kv[0]))
                if isinstance(v, dict)]
        out.append("<p>Rows per observed fraction (of the trials whose reach and label are "
                   "known): a row is dropped only when its part cannot be built.</p>")
        out.append(table(["fraction", "rows kept", "rows dropped by reason"], rows, cls="num"))
    src = b.get("end_source")
    if isinstance(src, dict):
        out.append(f"<p>Reach end taken from: {_reasons(src)} (trials).</p>")
    return "".join(out)


def _cell(g: Any) -> Raw:
    if not isinstance(g, dict) or not g.get("n"):
        return Raw("– (n 0)")
    return Raw(f"{_with_ci(g.get('mean_cm'), g.get('mean_cm_ci95'))} (n {g['n']})")


def difficulty_section(inputs: Inputs, fraction: float) -> str:
    """Every reach model's mean test error (cm, CI95) on all kept trials and per group."""
    models = models_of(inputs, "reach")
    out = [f"<p>Mean test error (cm) at observed fraction {num(fraction)}, bootstrap CI95 in "
           "brackets, n test rows. Groups overlap: never lost (longest marker gap at most "
           "evaluate.gap_free_s), gap bridged (a longer gap inside the reach), lost at the end "
           "(no marker near the reach's end), head turned (|head yaw at onset| past "
           "evaluate.head_turned_deg).</p>"]
    shown = False
    for proto, desc in PROTOCOLS:
        rows = []
        for n in models:
            d = dig(inputs.metrics[n], "protocols", proto, "difficulty", fraction)
            if isinstance(d, dict):
                rows.append([label(inputs, n), *[_cell(d.get(g)) for g, _ in GROUPS]])
        if rows:
            shown = True
            out.append(f"<h3>{esc(desc)} ({esc(proto)})</h3>")
            out.append(table(["model", *[t for _, t in GROUPS]], rows, cls="num"))
    if not shown:
        return not_available("no difficulty metrics (evaluate writes them from reach.parquet)")
    return "".join(out) + gap_figure(inputs, fraction)


def gap_figure(inputs: Inputs, fraction: float) -> str:
    """Mean test error against the trial's longest marker gap, one line per model."""
    figs = []
    for proto, desc in PROTOCOLS:
        series = []
        for n in models_of(inputs, "reach"):
            recs = (inputs.plots.get(n) or {}).get("error_vs_gap.json")
            if not isinstance(recs, list):
                continue
            pts = sorted((r["mean_gap_s"], r["mean_cm"]) for r in recs if isinstance(r, dict)
                         and r.get("protocol") == proto and finite(r.get("fraction"))
                         and abs(float(r["fraction"]) - fraction) < 1e-9
                         and finite(r.get("mean_gap_s")) and finite(r.get("mean_cm")))
            if pts:
                series.append(Series(label(inputs, n), [p[0] for p in pts], [p[1] for p in pts]))
        svg = line_chart(series, title=f"Mean test error vs longest marker gap: {desc}",
                         x_label="longest marker gap in the reach (s)",
                         y_label="mean error (cm)")
        figs.append(_figure(svg, f"gap-{proto}", f"{desc}: test rows at fraction "
                            f"{num(fraction)} binned by their trial's longest marker gap; each "
                            "point is a bin's mean gap and mean error."))
    figs = [f for f in figs if f]
    return '<div class="grid">' + "".join(figs) + "</div>" if figs else ""
