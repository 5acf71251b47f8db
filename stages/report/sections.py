"""Report sections about the data and the run: dataset summary, identity, difference, benchmark."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from stages.io.base import describe_record
from stages.plots.svg import esc, finite, num
from stages.report.inputs import Inputs

NA = '<p class="na">Not available: {what}.</p>'
# the roles a session of hand poses is not meant to have: it records the glove, not the rig
POSES_NEEDS_NOT = frozenset({"face_image", "face_info", "hand_image", "hand_info", "joints"})
REPORT_STAGE = "report"  # dvc.yaml's name for the stage that writes this page


def not_available(what: str) -> str:
    """Return the note shown where an input is missing."""
    return NA.format(what=esc(what))


def table(head: Sequence[str], rows: Iterable[Sequence[object]], *, cls: str = "") -> str:
    """Return an HTML table; cells are escaped unless they are `Raw`."""
    out = [f'<table class="{esc(cls)}"><thead><tr>']
    out += [f"<th>{cell(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for r in rows:
        out.append("<tr>" + "".join(_td(v) for v in r) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


class Raw(str):
    """Markup that `table` puts in a cell unescaped (built by this module from escaped parts)."""


class Thesis(float):
    """A number copied from a seed document, set apart from ours in tables."""


def _td(v: object) -> str:
    if isinstance(v, Thesis):
        return f'<td class="n seed">{cell(float(v))}</td>'
    if finite(v) or (isinstance(v, Raw) and v[:1].isdigit()):
        return f'<td class="n">{cell(v)}</td>'
    return f"<td>{cell(v)}</td>"


def cell(v: object, digits: int = 2) -> str:
    """Format one table cell: numbers rounded, None as an en dash, text escaped."""
    if isinstance(v, Raw):
        return str(v)
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if finite(v):
        return num(v, digits) if isinstance(v, float) else str(v)
    return esc(v)


def _books(data: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
    """Return (rows in, rows kept, {reason: count}) from a stage's metrics, as it names them."""
    ins = ("rows_in", "trials_in", "frames_in", "messages_in", "states_in", "repetitions_in")
    rin = next((data[k] for k in ins if k in data), None)
    if rin is None:
        rin = next((v for k, v in sorted(data.items()) if k.endswith("_in") and finite(v)), None)
    kept = next((data[k] for k in ("rows_kept", "kept", "rows_out") if k in data), None)
    if kept is None:
        kept = next((v for k, v in sorted(data.items()) if k.endswith("_kept") and finite(v)),
                    None)
    dropped = data.get("dropped")
    return rin, kept, dropped if isinstance(dropped, dict) else {}


def _reasons(dropped: dict[str, Any]) -> str:
    parts = [f"{k}: {v}" for k, v in sorted(dropped.items()) if finite(v) and v]
    return "; ".join(parts) if parts else "none"


def dataset_section(inputs: Inputs) -> str:
    """Summarise recordings, participants, trials, frames and the rows each stage dropped."""
    out: list[str] = []
    reach, motion = inputs.datasets.get("reach"), inputs.datasets.get("hand_motion")
    frames = {"face_image": 0, "hand_image": 0, "glove": 0}
    for m in inputs.manifests.values():
        for role in frames:
            frames[role] += int((m.get("roles") or {}).get(role, {}).get("rows") or 0)
    participants = sorted({*(reach or {}).get("participants", []),
                           *(motion or {}).get("participants", [])})
    summary = [
        ("recordings (ingested sessions)", len(inputs.manifests) if inputs.manifests else None),
        ("participants", ", ".join(map(str, participants)) if participants else None),
        ("reaching trials in the reach dataset", reach["trials"] if reach else None),
        ("reach dataset rows (trial × observed fraction)", reach["rows"] if reach else None),
        ("glove repetitions (pose × repetition)", motion["repetitions"] if motion else None),
        ("hand-motion rows (10 fps steps)", motion["rows"] if motion else None),
        ("face-camera frames", frames["face_image"] if inputs.manifests else None),
        ("hand-camera frames", frames["hand_image"] if inputs.manifests else None),
        ("glove frames (100 Hz)", frames["glove"] if inputs.manifests else None),
    ]
    out.append(table(["quantity", "value"], summary, cls="kv"))
    if inputs.manifests:
        out.append("<h3>Ingest: messages per topic role</h3>"
                   + _ingest(inputs.manifests, inputs.kinds))
    else:
        out.append(not_available("no ingest manifests in data/interim/"))
    if inputs.stage_metrics:
        out.append("<h3>Rows dropped per stage</h3><p>In and kept as each stage counts them "
                   "(glove: 100 Hz frames in, 10 fps rows out; reach_dataset: trials).</p>"
                   + _stage_books(inputs.stage_metrics))
    else:
        out.append(not_available("no stage metrics (*.metrics.json) found"))
    return "".join(out)


def _add(total: dict[str, int], dropped: dict[str, Any]) -> None:
    for k, v in dropped.items():
        if finite(v):
            total[k] = total.get(k, 0) + int(v)


def _details(summary: str, html: str) -> str:
    return f"<details><summary>{esc(summary)}</summary>{html}</details>"


def missing_roles(manifest: dict[str, Any], kind: str) -> list[str]:
    """Return the roles a session lacks that its kind needs (a poses session needs no camera)."""
    missing = [str(r) for r in manifest.get("roles_missing") or []]
    return [r for r in missing if not (kind == "poses" and r in POSES_NEEDS_NOT)]


def _ingest(manifests: dict[str, dict[str, Any]], kinds: dict[str, str] | None = None) -> str:
    """Sum each role over the sessions; list damaged recordings; per-session rows folded away."""
    keys = ("messages", "rows", "gaps", "duplicates", "out_of_order")
    roles: dict[str, dict[str, Any]] = {}
    detail, problems = [], []
    for session, m in sorted(manifests.items()):
        for role, info in sorted((m.get("roles") or {}).items()):
            r = roles.setdefault(role, {"topics": set(), "sessions": 0, "dropped": {},
                                        **dict.fromkeys(keys, 0)})
            r["topics"].add(str(info.get("topic", "")))
            r["sessions"] += 1
            for k in keys:
                r[k] += int(info.get(k) or 0) if finite(info.get(k) or 0) else 0
            _add(r["dropped"], info.get("dropped") or {})
            detail.append((session, role, info.get("topic"), *[info.get(k) for k in keys],
                           info.get("rate_hz"), _reasons(info.get("dropped") or {})))
        salvage = m.get("salvage") or {}
        lost = describe_record(salvage) if isinstance(salvage, dict) else None
        if lost:
            problems.append((session, "damaged recording, salvaged", lost))
        for role, u in sorted((m.get("roles_undecodable") or {}).items()):
            problems.append((session, "role skipped: unknown message encoding",
                             f"{role}: {u.get('topic')} ({u.get('encoding')})"))
        missing = missing_roles(m, (kinds or {}).get(session, ""))
        if missing:
            problems.append((session, "roles missing", ", ".join(missing)))
    head = ["messages", "rows", "gaps", "duplicates", "out of order"]
    out = table(["role", "topic", "sessions", *head, "dropped (reason: count)"], [
        (role, ", ".join(sorted(r["topics"])), r["sessions"], *[r[k] for k in keys],
         _reasons(r["dropped"])) for role, r in sorted(roles.items())], cls="num")
    if problems:
        out += table(["session", "problem", "details"], problems)
    return out + _details(f"Per session ({len(manifests)} recordings)", table(
        ["session", "role", "topic", *head, "rate (Hz)", "dropped"], detail, cls="num"))


def _stage_books(items: list[tuple[str, str, dict[str, Any]]]) -> str:
    """Sum rows in, kept and dropped (by reason) per stage; per-item rows folded away."""
    stages: dict[str, dict[str, Any]] = {}
    detail = []
    for stage, item, data in items:
        rin, kept, dropped = _books(data)
        s = stages.setdefault(stage, {"items": 0, "in": 0, "kept": 0, "dropped": {}})
        s["items"] += 1
        s["in"] += int(rin) if finite(rin) else 0
        s["kept"] += int(kept) if finite(kept) else 0
        _add(s["dropped"], dropped)
        detail.append((stage, item, rin, kept, sum(v for v in dropped.values() if finite(v)),
                       _reasons(dropped)))
    out = table(["stage", "items", "in", "kept", "dropped", "reasons"], [
        (st, s["items"], s["in"], s["kept"], sum(s["dropped"].values()), _reasons(s["dropped"]))
        for st, s in sorted(stages.items())], cls="num")
    return out + _details(f"Per item ({len(items)})", table(
        ["stage", "item", "in", "kept", "dropped", "reasons"], detail, cls="num"))


def _lock_outs(lock: dict[str, Any]) -> list[tuple[str, str, str, Any, Any]]:
    rows = []
    for stage, entry in sorted((lock.get("stages") or {}).items()):
        if stage == REPORT_STAGE:
            continue  # the page's own hash in dvc.lock is the previous page's
        for out in (entry or {}).get("outs") or []:
            digest = out.get("md5") or out.get("hash") or out.get("etag") or ""
            rows.append((stage, out.get("path", ""), digest, out.get("size"), out.get("nfiles")))
    return rows


def identity_section(inputs: Inputs) -> str:
    """Show the DVC hashes of every stage output before this page, and params.yaml."""
    out = ["<p>This page is a DVC output: its bytes depend only on the stage's declared inputs, "
           "so it names no git commit and no time. The commit you check out names every input "
           "in <code>dvc.lock</code>; the outputs below identify the data this page shows.</p>"]
    if inputs.dvc_lock:
        rows = [(s, Raw(f"<code>{esc(p)}</code>"), Raw(f"<code>{esc(h)}</code>"), size, n)
                for s, p, h, size, n in _lock_outs(inputs.dvc_lock)]
        out.append("<h3>Data versions (dvc.lock outputs)</h3>")
        out.append(table(["stage", "path", "md5", "bytes", "files"], rows, cls="num"))
    else:
        out.append(not_available("no dvc.lock (the pipeline has not been run with dvc repro)"))
    if inputs.params_text is not None:
        out.append("<h3>params.yaml</h3>")
        out.append(f'<pre class="params">{esc(inputs.params_text)}</pre>')
    return "".join(out)


def flatten(obj: Any, prefix: str = "") -> dict[str, float]:
    """Flatten nested dicts and lists to {dotted.path: number} for the finite numbers only."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k in sorted(obj, key=str):
            out.update(flatten(obj[k], f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    elif finite(obj):
        out[prefix] = float(obj)
    return out


def diff_rows(base: dict[str, Any], new: dict[str, Any]) -> list[tuple[str, Any, Any, Any]]:
    """Return (path, baseline, current, current - baseline) for every number that differs."""
    a, b = flatten(base), flatten(new)
    rows = []
    for path in sorted(set(a) | set(b)):
        va, vb = a.get(path), b.get(path)
        if va == vb:
            continue
        delta = vb - va if va is not None and vb is not None else None
        rows.append((path, va, vb, delta))
    return rows


def against_section(inputs: Inputs, max_rows: int) -> str:
    """Show how every metric moved against the --against revision."""
    if not inputs.against:
        return not_available("no baseline revision chosen (reachcast report --against REV)")
    base = inputs.baseline or {}
    out = [f"<p>Baseline revision <code>{esc(inputs.against)}</code>: "
           f"reports/metrics/*.json read with <code>git show</code>.</p>"]
    for model in sorted(set(base) | set(inputs.metrics)):
        if model not in base:
            out.append(f"<h3>{esc(model)}</h3><p>New since the baseline (no metrics there).</p>")
            continue
        if model not in inputs.metrics:
            out.append(f"<h3>{esc(model)}</h3><p>Gone: metrics only at the baseline.</p>")
            continue
        rows = diff_rows(base[model], inputs.metrics[model])
        out.append(f"<h3>{esc(model)}</h3>")
        if not rows:
            out.append("<p>No metric changed.</p>")
            continue
        shown = [(Raw(f"<code>{esc(p)}</code>"), a, b, Raw(_delta(d))) for p, a, b, d in
                 rows[:max_rows]]
        out.append(table(["metric", "baseline", "current", "Δ"], shown, cls="num diff"))
        if len(rows) > max_rows:
            out.append(f"<p>{len(rows) - max_rows} more changed metrics not shown "
                       f"(report.max_diff_rows = {max_rows}).</p>")
    return "".join(out)


def _delta(d: float | None) -> str:
    if d is None:
        return "–"
    sign = "+" if d > 0 else ""
    return f'<span class="{"up" if d > 0 else "down"}">{sign}{num(d, 4)}</span>'


def bench_section(inputs: Inputs) -> str:
    """Show reports/bench.json as a table per area (ours, reference, ratio, target); raw keys
    folded away."""
    if not inputs.bench:
        return not_available("no reports/bench.json (run make bench)")
    from stages.report.bench import bench_tables

    rows = [(Raw(f"<code>{esc(k)}</code>"), v) for k, v in flatten(inputs.bench).items()]
    raw = table(["measure", "value"], rows, cls="num")
    return bench_tables(inputs.bench) + _details(f"Every raw figure ({len(rows)})", raw)
