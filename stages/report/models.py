"""Report sections about the models: Table 5.1, error vs fraction, 3D end-points, losses, forecasts.

The metrics files read here (reports/metrics/<model>.json, written by evaluate) look like:
reach:    {"problem": "reach", "protocols": {"seed": {"fractions": {"1.0": {"train": {"max_cm",
           "mean_cm", "mean_cm_ci95": [lo, hi]}, "test": {...}}}}, "lpo": {...}},
           "latency_ms": {...}}
forecast: {"problem": "forecast", "protocols": {"seed": {"settings": {"poses1-5": {"mae_deg":
           {"100": deg, ..., "500": deg}, "fingertip_mm": {"100": mm, ...}}}}}, "spectral_radius":
           {"poses1": rho, ...}, "latency_ms": {"p50": ms, "p99": ms}}
and reports/plots/<model>/endpoints.json: [{"protocol", "split", "fraction", "actual_x", "actual_y",
"actual_z", "pred_x", "pred_y", "pred_z"}] in metres, base_link.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from stages.plots.scatter3d import scatter3d
from stages.plots.svg import Series, esc, finite, line_chart, num
from stages.report.inputs import Inputs
from stages.report.sections import Raw, Thesis, not_available, table
from stages.report.seeds import THESIS_TABLE5_1

PROTOCOLS = (("seed", "the seeds' random split"), ("lpo", "leave one participant out"))
LATENCY_KEYS = ("p50", "p90", "p99", "mean", "max")
TABLE_ROWS = (("train", "max_cm", "Train (Max) (cm)"), ("train", "mean_cm", "Train (Avg) (cm)"),
              ("test", "max_cm", "Test (Max) (cm)"), ("test", "mean_cm", "Test (Avg) (cm)"))


def _keys(k: object) -> list[str]:
    """Spellings under which a number may be a JSON key (1.0, '1.0', '1', '100', ...)."""
    if isinstance(k, float):
        return [f"{k:.1f}", f"{k:g}", str(k), str(round(k * 100))]
    return [str(k)]


def dig(d: Any, *path: object) -> Any:
    """Follow `path` through nested dicts, trying each key's spellings; None when absent."""
    for k in path:
        if not isinstance(d, dict):
            return None
        d = next((d[s] for s in _keys(k) if s in d), None)
    return d


def problem(m: dict[str, Any]) -> str:
    """Tell whether a metrics dict is for 'reach' or 'forecast' (or '' for neither)."""
    p = m.get("problem")
    if p in ("reach", "forecast"):
        return str(p)
    text = str(m.get("protocols", ""))
    return "forecast" if "mae_deg" in text else "reach" if "mean_cm" in text else ""


def _protocol(m: dict[str, Any], protocol: str) -> Any:
    return dig(m, "protocols", protocol) or dig(m, protocol)


def reach_stat(m: dict[str, Any], protocol: str, fraction: float, split: str, stat: str) -> Any:
    """Return one reach metric (cm) or None."""
    p = _protocol(m, protocol)
    v = dig(p, "fractions", fraction, split, stat)
    return v if v is not None else dig(p, fraction, split, stat)


def fractions(m: dict[str, Any], protocol: str) -> list[float]:
    """Return the observed fractions a reach model has metrics for, ascending."""
    p = _protocol(m, protocol)
    d = dig(p, "fractions") if isinstance(dig(p, "fractions"), dict) else p
    out = []
    for k in d or {}:
        try:
            f = float(k)
        except ValueError:
            continue
        out.append(f / 100 if f > 1.0 else f)
    return sorted(out)


def models_of(inputs: Inputs, kind: str) -> list[str]:
    """Return the models of one problem, baselines first, each group sorted by name."""
    names = [n for n, m in inputs.metrics.items() if problem(m) == kind]
    return sorted(names, key=lambda n: (not inputs.metrics[n].get("baseline", False), n))


def label(inputs: Inputs, name: str) -> str:
    """Return a model's display name."""
    return str(inputs.metrics.get(name, {}).get("label") or name)


THESIS_SPLIT = "300 train / 30 test trials"  # the thesis's own split, section 5.1


def _span(values: list[int]) -> str:
    lo, hi = min(values), max(values)
    return str(lo) if lo == hi else f"{lo}–{hi}"


def split_counts(inputs: Inputs, problem: str = "reach") -> str:
    """One sentence: this run's train / test trials per protocol, from data/datasets/splits.json."""
    folds = (inputs.splits or {}).get(problem)
    if not isinstance(folds, dict) or not folds:
        return "This run's split: not available (no data/datasets/splits.json)."
    parts = []
    for proto, _desc in PROTOCOLS:
        fs = [f for f in folds.get(proto) or [] if isinstance(f, dict)]
        if not fs:
            continue
        train = [len(f.get("train") or []) for f in fs]
        test = [len(f.get("test") or []) for f in fs]
        fold = "" if len(fs) == 1 else f"{len(fs)} folds of "
        parts.append(f"{esc(proto)}: {fold}{_span(train)} train / {_span(test)} test trials")
    return ("This run: " + "; ".join(parts) + ".") if parts else \
        "This run's split: no reach folds in data/datasets/splits.json."


def reach_table_section(inputs: Inputs, columns: dict[str, str], fraction: float,
                        kept: str = "") -> str:
    """Table 5.1 of the thesis, its numbers beside ours, one table per split protocol.

    `kept` is a sentence saying which trials the numbers are computed on; the last row gives
    each model's count of test rows.
    """
    order = list(THESIS_TABLE5_1)
    models = sorted(models_of(inputs, "reach"), key=lambda n: (
        order.index(columns[n]) if columns.get(n) in order else len(order), n))
    if not models:
        return not_available("no reach model metrics in reports/metrics/")
    out = [f"<p>Observed fraction {num(fraction)} (the thesis used complete reaches). Thesis "
           f"numbers: Table 5.1 of the thesis (section 5.1), on its {THESIS_SPLIT}. "
           f"{split_counts(inputs)}</p>" + kept]
    for proto, desc in PROTOCOLS:
        if not any(_protocol(inputs.metrics[n], proto) for n in models):
            out.append(f"<h3>{esc(desc)}</h3>" + not_available(f"no '{proto}' metrics"))
            continue
        head = ["Errors"]
        for n in models:
            if n in columns:
                head.append(f"thesis {columns[n]}")
            head.append(label(inputs, n))
        rows = []
        for split, stat, name in TABLE_ROWS:
            row: list[object] = [name]
            for n in models:
                if n in columns:
                    row.append(Thesis(THESIS_TABLE5_1.get(columns[n], {}).get(name, "nan")))
                v = reach_stat(inputs.metrics[n], proto, fraction, split, stat)
                ci = reach_stat(inputs.metrics[n], proto, fraction, split, f"{stat}_ci95")
                row.append(Raw(_with_ci(v, ci)))
            rows.append(row)
        count: list[object] = ["Test rows (n)"]
        for n in models:
            if n in columns:
                count.append(Thesis(30))
            count.append(reach_stat(inputs.metrics[n], proto, fraction, "test", "n"))
        rows.append(count)
        out.append(f"<h3>{esc(desc)} ({esc(proto)})</h3>")
        out.append(table(head, rows, cls="num t51"))
        out.append(_participant_table(inputs, models, proto, fraction))
    return "".join(out)


def _participant_table(inputs: Inputs, models: list[str], proto: str, fraction: float) -> str:
    """Mean test error per participant (under lpo: each one unseen in training)."""
    per = {n: reach_stat(inputs.metrics[n], proto, fraction, "test", "per_participant_mean_cm")
           for n in models}
    people = sorted({p for d in per.values() if isinstance(d, dict) for p in d})
    if not people:
        return ""
    rows = [[p, *[dig(per[n], p) if isinstance(per[n], dict) else None for n in models]]
            for p in people]
    return ("<p>Mean test error (cm) per participant"
            + (", each held out of its own fold's training" if proto == "lpo" else "") + ":</p>"
            + table(["participant", *[label(inputs, n) for n in models]], rows, cls="num"))


def _with_ci(v: Any, ci: Any) -> str:
    if not finite(v):
        return "–"
    text = num(v, 2)
    if isinstance(ci, list) and len(ci) == 2 and all(finite(c) for c in ci):
        if num(ci[0], 2) == num(ci[1], 2):  # one test trial (a small run): no spread to show
            return text + ' <span class="ci">[no interval: too few test trials]</span>'
        text += f' <span class="ci">[{num(ci[0], 2)}, {num(ci[1], 2)}]</span>'
    return text


def fraction_section(inputs: Inputs) -> str:
    """Mean test error against the observed fraction, one line per model, per protocol."""
    models = models_of(inputs, "reach")
    figs = []
    for proto, desc in PROTOCOLS:
        series = []
        for n in models:
            fs = fractions(inputs.metrics[n], proto)
            ys = [reach_stat(inputs.metrics[n], proto, f, "test", "mean_cm") for f in fs]
            if any(finite(y) for y in ys):
                series.append(Series(label(inputs, n), fs, [y if finite(y) else math.nan
                                                            for y in ys]))
        svg = line_chart(series, title=f"Mean test error vs observed fraction: {desc}",
                         x_label="observed fraction of the reach", y_label="mean error (cm)")
        figs.append(_figure(svg, f"fraction-{proto}", f"{desc}: mean Euclidean test error."))
    if not any("<svg" in f for f in figs):
        return not_available("no per-fraction reach metrics")
    return '<div class="grid">' + "".join(figs) + "</div>"


def _figure(svg: str, fig_id: str, caption: str) -> str:
    if not svg:
        return ""
    return (f'<figure class="fig" data-figure="{esc(fig_id)}">{svg}'
            f"<figcaption>{esc(caption)}</figcaption></figure>")


def _endpoints(records: Any, protocol: str, fraction: float) -> list[dict[str, Any]]:
    if isinstance(records, dict):
        records = records.get("points") or records.get("endpoints") or []
    if not isinstance(records, list):
        return []
    out = []
    for r in records:
        if not isinstance(r, dict) or r.get("protocol", protocol) != protocol:
            continue
        if r.get("split", "test") != "test":
            continue
        f = r.get("fraction", fraction)
        if finite(f) and abs(float(f) - fraction) < 1e-9:
            out.append(r)
    return out


def scatter_section(inputs: Inputs, fraction: float, max_points: int) -> str:
    """Actual vs predicted end-points in 3D for each reach model (the thesis's Fig. 5.3/5.6/5.9)."""
    figs = []
    for n in models_of(inputs, "reach"):
        recs = _endpoints((inputs.plots.get(n) or {}).get("endpoints.json"), "seed", fraction)
        recs = recs[:max_points]
        actual = [(r.get("actual_x"), r.get("actual_y"), r.get("actual_z")) for r in recs]
        pred = [(r.get("pred_x"), r.get("pred_y"), r.get("pred_z")) for r in recs]
        svg = scatter3d(actual, pred, fig_id=f"s3d-{n}",  # type: ignore[arg-type]
                        title=f"{label(inputs, n)}: actual and predicted end-points (test)")
        figs.append(_figure(svg, f"endpoints-{n}", f"{label(inputs, n)}: {len(recs)} test trials "
                            f"of the seed split at fraction {num(fraction)}, metres in base_link; "
                            "segments join each label to its prediction."))
    figs = [f for f in figs if f]
    if not figs:
        return not_available("no reports/plots/<model>/endpoints.json")
    return '<div class="grid">' + "".join(figs) + "</div>"


def _loss_member(history: Any) -> tuple[str, dict[str, Any]] | None:
    """Pick the member a history file is shown by: a seed-split one, the complete reach first."""
    if isinstance(history, dict) and isinstance(history.get("train"), list):
        return "", history
    if not isinstance(history, dict):
        return None
    keys = sorted((k for k in history if isinstance(history[k], dict)), key=str)
    pick = [k for k in keys if k.endswith("f100")] + [k for k in keys if "seed" in k] + keys
    return (pick[0], history[pick[0]]) if pick else None


def _loss_curves(inputs: Inputs, model: str) -> tuple[str, dict[str, list[float]]]:
    """Return (member shown, {part: loss per epoch}) from loss.json records or history.json."""
    recs = (inputs.plots.get(model) or {}).get("loss.json")
    if isinstance(recs, list) and recs and all(isinstance(r, dict) for r in recs):
        recs = sorted(recs, key=lambda r: r.get("epoch", 0))
        parts = {p: _curve([r.get(p) for r in recs]) for p in ("train", "val", "test")}
        return "", {p: v for p, v in parts.items() if any(finite(x) for x in v)}
    picked = _loss_member(inputs.histories.get(model))
    if picked is None:
        return "", {}
    member, h = picked
    parts = {p: _curve(h.get(p) or []) for p in ("train", "val", "test", "monitor")}
    return member, {p: v for p, v in parts.items() if any(finite(x) for x in v)}


def _curve(values: Sequence[Any]) -> list[float]:
    """One value per epoch: the value itself, or the mean over members when it is a list."""
    out = []
    for v in values:
        if isinstance(v, list):
            vals = [float(x) for x in v if finite(x)]
            out.append(sum(vals) / len(vals) if vals else math.nan)
        else:
            out.append(float(v) if finite(v) else math.nan)
    return out


MAX_LOSS_POINTS = 300  # epochs drawn per loss line (evenly spaced, first and last kept)


def _decimate(name: str, values: list[float], limit: int) -> Series:
    """Return a loss line over epochs 1..N with at most `limit` evenly spaced points."""
    n = len(values)
    idx = sorted({round(i * (n - 1) / (limit - 1)) for i in range(limit)}) if n > limit else \
        list(range(n))
    return Series(name, [i + 1 for i in idx], [values[i] for i in idx])


PART_NAMES = {"train": "train", "val": "validation", "test": "test (recorded, never steers)",
              "monitor": "test (recorded, never steers)"}


def loss_section(inputs: Inputs) -> str:
    """Training and validation loss per epoch (the thesis's Fig. 5.1/5.4/5.7)."""
    figs = []
    for model in sorted(set(inputs.histories) | {m for m, p in inputs.plots.items()
                                                 if "loss.json" in p}):
        member, parts = _loss_curves(inputs, model)
        series = [_decimate(PART_NAMES[p], v, MAX_LOSS_POINTS) for p, v in parts.items()]
        svg = line_chart(series, title=f"Loss: {label(inputs, model)}", x_label="epoch",
                         y_label="training loss", log_y=True, height=260)
        shown = f" (member {member})" if member else ""
        figs.append(_figure(svg, f"loss-{model}", f"{label(inputs, model)}{shown}: loss per "
                            "epoch, log scale."))
    figs = [f for f in figs if f]
    if not figs:
        return not_available("no loss history (reports/plots/<model>/loss.json or "
                             "data/models/<model>/history.json)")
    return '<div class="grid">' + "".join(figs) + "</div>"
