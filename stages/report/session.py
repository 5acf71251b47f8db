"""Quality pages per session (reports/sessions/<session>.html): one session over its time axis.

Read from the pipeline's outputs only (data/interim, data/features, data/datasets): head roll,
pitch and yaw; hand position and speed; marker and face detection (found, lost, rejected);
JointState and glove gaps; trial spans with their cut method; every dropped row by reason. A
role the session lacks leaves its panel out. Times on the page are seconds from the session's
first sample.
"""

from __future__ import annotations

import base64
import hashlib
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stages.plots.svg import PALETTE, esc, num
from stages.plots.timeline import chart, runs, timeline
from stages.report.inputs import DATASETS_DIR, FEATURES_DIR, INTERIM_DIR
from stages.report.sections import missing_roles

SESSIONS_DIR = Path("reports/sessions")  # pages, relative to the repository root
GENERATOR = "reachcast session page"  # in every page's head: the report removes only these
GAP_FACTOR = 3.0  # an interval over this x the median period is a gap (ingest's default)
FEATURES = {"head_pose": "head_pose", "hand_track": "hand_track", "ee": "ee", "glove": "glove"}
OK, LOST, BAD = "#009E73", "#c8c8c8", "#D55E00"  # found, lost, rejected / gap / drop
CSS = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1b1b1b;
  max-width: 1180px; margin: 0 auto; padding: 0 20px 60px; }
h2 { border-bottom: 2px solid #1b1b1b; padding-bottom: 2px; margin-top: 32px; }
table { border-collapse: collapse; margin: 8px 0 16px; font-size: 13.5px; }
th, td { border-bottom: 1px solid #d0d0d0; padding: 3px 9px; text-align: left; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
.na { color: #5a5a5a; font-style: italic; }
figure.fig { display: inline-flex; flex-direction: column; margin: 8px 18px 18px 0; }
figcaption { font-size: 13px; color: #5a5a5a; }
svg.chart { max-width: 100%; height: auto; font-size: 12px; }
svg .grid { stroke: #e4e4e4; } svg .frame { fill: none; stroke: #888; }
svg .ttl { font-weight: 600; font-size: 13px; } svg .tk { fill: #444; font-size: 11px; }
svg .ax { fill: #222; } svg .lg { font-size: 11.5px; }
"""


class SessionData(NamedTuple):
    """One session's tables (None where absent), metrics and manifest."""

    name: str
    manifest: dict[str, Any]
    tables: dict[str, pl.DataFrame]  # head_pose, hand_track, ee, glove, joints, glove_frames, ...
    metrics: dict[str, dict[str, Any]]  # stage -> its .metrics.json
    reaches: pl.DataFrame | None  # trial, onset_ns, end_ns from the reach dataset


def _read_parquet(path: Path, problems: list[str], root: Path) -> pl.DataFrame | None:
    if not path.exists():
        return None
    try:
        return pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as err:
        problems.append(f"{path.relative_to(root)}: cannot read ({err})")
        return None


def _read_json(path: Path, problems: list[str], root: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        problems.append(f"{path.relative_to(root)}: cannot read ({err})")
        return {}
    return data if isinstance(data, dict) else {}


def session_names(root: Path) -> list[str]:
    """Return every session with an ingest folder or a feature table, sorted."""
    names = {p.name for p in (root / INTERIM_DIR).glob("*") if p.is_dir()}
    for d in FEATURES.values():
        names |= {p.stem for p in (root / FEATURES_DIR / d).glob("*.parquet")}
    return sorted(n for n in names if not n.startswith("."))


def load(root: Path, name: str, problems: list[str]) -> SessionData:
    """Read what the pipeline wrote about one session; a missing piece stays absent."""
    interim = root / INTERIM_DIR / name
    tables: dict[str, pl.DataFrame] = {}
    metrics: dict[str, dict[str, Any]] = {}
    for key, d in FEATURES.items():
        df = _read_parquet(root / FEATURES_DIR / d / f"{name}.parquet", problems, root)
        if df is not None:
            tables[key] = df
        m = _read_json(root / FEATURES_DIR / d / f"{name}.metrics.json", problems, root)
        if m:
            metrics[key] = m
    for role in ("joints", "glove", "trials"):
        df = _read_parquet(interim / f"{role}.parquet", problems, root)
        if df is not None:
            tables[f"raw_{role}"] = df
    reach = _read_parquet(root / DATASETS_DIR / "reach.parquet", problems, root)
    reaches = None
    if reach is not None and {"session", "trial", "onset_ns", "end_ns"} <= set(reach.columns):
        reaches = (reach.filter(pl.col("session") == name).select("trial", "onset_ns", "end_ns")
                   .unique().sort("onset_ns"))  # fmt: skip
    manifest = _read_json(interim / "manifest.json", problems, root)
    return SessionData(name, manifest, tables, metrics, reaches)


def _t0(s: SessionData) -> int:
    firsts = [int(df["time_ns"].min()) for df in s.tables.values()  # type: ignore[arg-type]
              if "time_ns" in df.columns and df.height]  # fmt: skip
    return min(firsts) if firsts else 0


def _secs(df: pl.DataFrame, t0: int) -> list[float]:
    return ((df["time_ns"].to_numpy() - t0) / 1e9).tolist()


def _figure(key: str, svg: str, caption: str) -> str:
    return (f'<figure class="fig" data-figure="{esc(key)}">{svg}'
            f"<figcaption>{esc(caption)}</figcaption></figure>")  # fmt: skip


def gaps(times_ns: np.ndarray, factor: float = GAP_FACTOR) -> list[tuple[int, int]]:
    """Return (start ns, end ns) of every interval longer than factor x the median period."""
    t = np.sort(np.asarray(times_ns, dtype=np.int64))
    if len(t) < 3:
        return []
    dt = np.diff(t)
    pos = dt[dt > 0]
    med = float(np.median(pos)) if pos.size else 0.0
    idx = np.flatnonzero(dt > factor * med) if med else np.zeros(0, dtype=int)
    return [(int(t[i]), int(t[i + 1])) for i in idx]


def _head(s: SessionData, t0: int, span: tuple[float, float]) -> str:
    df = s.tables.get("head_pose")
    if df is None:
        return ""
    x = _secs(df, t0)
    svg = chart([(a, x, df[a].to_list()) for a in ("roll", "pitch", "yaw")], span,
                "Head pose", "degrees")  # fmt: skip
    return _figure("head", svg, "Roll, pitch and yaw from the neutral pose (frames with a face; "
                   "lost frames break the line).") if svg else ""  # fmt: skip


def speed(df: pl.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Return (time ns, speed m/s) between accepted hand positions of neighbouring frames.

    Across a lost or rejected frame the speed is NaN, so the line breaks there.
    """
    ok = df.with_row_index("_row").filter(pl.col("x").is_not_null())
    t = ok["time_ns"].to_numpy()
    if len(t) < 2:
        return np.zeros(0, np.int64), np.zeros(0)
    xyz = ok.select("x", "y", "z").to_numpy().astype(np.float64)
    dt = np.diff(t) / 1e9
    v = np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.where(dt > 0, dt, np.nan)
    v[np.diff(ok["_row"].to_numpy()) > 1] = np.nan
    return t[1:], v


def _hand(s: SessionData, t0: int, span: tuple[float, float]) -> str:
    df = s.tables.get("hand_track")
    if df is None:
        return ""
    x = _secs(df, t0)
    pos = chart([(a, x, df[a].to_list()) for a in ("x", "y", "z")], span,
                "Hand position (marker, base_link)", "metres")  # fmt: skip
    t, v = speed(df)
    sp = chart([("speed", ((t - t0) / 1e9).tolist(), v.tolist())], span, "Hand speed", "m/s")
    out = _figure("hand-position", pos, "Accepted detections; lost and rejected frames break "
                  "the line.") if pos else ""  # fmt: skip
    return out + (_figure("hand-speed", sp, "Between consecutive accepted positions.")
                  if sp else "")  # fmt: skip


Spans = list[tuple[float, float, str, str]]  # (start s, end s, colour, tooltip)


def _states(df: pl.DataFrame, found: str, flag: str, t0: int) -> Spans:
    ok, bad = df[found].to_numpy().astype(bool), df[flag].to_numpy().astype(bool)
    state = np.where(~ok, "lost", np.where(bad, "rejected", "found")).tolist()
    colours = {"found": OK, "lost": LOST, "rejected": BAD}
    return [(a, b, colours[st], f"{st}: {num(a, 2)} to {num(b, 2)} s")
            for a, b, st in runs(_secs(df, t0), state)]  # fmt: skip


def _stream(times: np.ndarray, t0: int, what: str) -> list[tuple[float, float, str, str]]:
    if not len(times):
        return []
    lo, hi = (int(times.min()) - t0) / 1e9, (int(times.max()) - t0) / 1e9
    spans = [(lo, hi, OK, f"{what}: {len(times)} messages")]
    for a, b in gaps(times):
        spans.append(((a - t0) / 1e9, (b - t0) / 1e9, BAD,
                      f"{what} gap: {num((b - a) / 1e9, 3)} s"))  # fmt: skip
    return spans


def trial_windows(s: SessionData) -> pl.DataFrame:
    """Return the session's trial windows from its /trial events (empty without events)."""
    from stages.core.trials import pair_events

    ev = s.tables.get("raw_trials")
    windows, _ = pair_events(ev if ev is not None else pl.DataFrame())
    return windows


def cut_method(s: SessionData) -> str:
    """Return how the session's trials were cut: events, automatic, or none."""
    if trial_windows(s).height:
        return "events"
    return "automatic" if s.reaches is not None and s.reaches.height else "none"


def _timeline(s: SessionData, t0: int, span: tuple[float, float]) -> str:
    rows: list[tuple[str, list[tuple[float, float, str, str]]]] = []
    if (h := s.tables.get("head_pose")) is not None and h.height:
        rows.append(("face (head_pose)", _states(h, "face_found", "jump", t0)))
    if (m := s.tables.get("hand_track")) is not None and m.height:
        rows.append(("marker (hand_track)", _states(m, "detected", "rejected", t0)))
    for key, fallback, label in (("raw_joints", "ee", "JointState"),
                                 ("raw_glove", "glove", "glove")):  # fmt: skip
        df = s.tables.get(key, s.tables.get(fallback))
        if df is not None and df.height:
            rows.append((label, _stream(df["time_ns"].to_numpy(), t0, label)))
    w = trial_windows(s)
    if w.height:
        rows.append(("trials (events)", [((a - t0) / 1e9, (b - t0) / 1e9, PALETTE[0],
                                          f"trial {n}: events") for n, a, b in w.select(
            "trial", "start_ns", "end_ns").iter_rows()]))  # fmt: skip
    if s.reaches is not None and s.reaches.height:
        how = "within events" if w.height else "automatic (hand speed)"
        rows.append((f"reach cut ({'events' if w.height else 'automatic'})", [
            ((a - t0) / 1e9, (b - t0) / 1e9, PALETTE[6], f"trial {n}: reach {how}")
            for n, a, b in s.reaches.iter_rows()]))  # fmt: skip
    if not rows:
        return ""
    legend = [(OK, "found / stream"), (LOST, "lost"), (BAD, "rejected / gap"),
              (PALETTE[0], "trial window"), (PALETTE[6], "reach cut")]  # fmt: skip
    svg = timeline(rows, span, "Detection, streams and trials", legend)
    return _figure("timeline", svg, "Face and marker per frame: found, lost, or rejected (head "
                   "pose jump, marker speed limit); JointState and glove streams with gaps over "
                   f"{num(GAP_FACTOR, 1)}x their median period; trial spans.")  # fmt: skip


def drop_rows(s: SessionData) -> list[tuple[str, str, int]]:
    """Return (source, reason, rows) for every dropped or rejected row, sorted."""
    out: list[tuple[str, str, int]] = []
    for role, info in sorted((s.manifest.get("roles") or {}).items()):
        for reason, n in sorted((info.get("dropped") or {}).items()):
            out.append((f"ingest {role}", str(reason), int(n)))
        for key in ("duplicates", "out_of_order"):
            if info.get(key):
                out.append((f"ingest {role}", key, int(info[key])))
    for stage, m in sorted(s.metrics.items()):
        for reason, n in sorted((m.get("dropped") or {}).items()):
            out.append((stage, str(reason), int(n)))
    for key, col, why in (("head_pose", "jump", "pose jump (kept, flagged)"),
                          ("hand_track", "rejected", "speed limit (position null)")):  # fmt: skip
        df = s.tables.get(key)
        if df is not None and col in df.columns and int(df[col].sum()):
            out.append((key, why, int(df[col].sum())))
    return [r for r in out if r[2]]


def _summary(s: SessionData) -> list[tuple[str, str]]:
    trials = s.tables.get("raw_trials")
    kind = ("poses" if trials is not None and "pose" in trials.columns
            and trials["pose"].is_not_null().any() else "reach")  # fmt: skip
    missing = missing_roles(s.manifest, kind)
    not_needed = sorted(set(map(str, s.manifest.get("roles_missing") or [])) - set(missing))
    rows = [("roles present", ", ".join(sorted(s.manifest.get("roles") or {})) or "–"),
            ("roles missing", ", ".join(missing) or "none")]
    if not_needed:
        rows.append(("roles a poses session does not record", ", ".join(not_needed)))
    rows.append(("trial cut", cut_method(s)))
    if (h := s.tables.get("head_pose")) is not None:
        rows.append(("face found", f"{int(h['face_found'].sum())} of {h.height} frames"))
    if (m := s.tables.get("hand_track")) is not None:
        rows.append(("marker found", f"{int(m['detected'].sum())} of {m.height} frames, "
                     f"{int(m['rejected'].sum())} rejected"))  # fmt: skip
    return rows


def _table(head: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    cells = "".join("<tr>" + "".join(
        f'<td class="n">{v}</td>' if isinstance(v, int) else f"<td>{esc(v)}</td>" for v in r)
        + "</tr>" for r in rows)  # fmt: skip
    return (f"<table><thead><tr>{''.join(f'<th>{esc(h)}</th>' for h in head)}</tr></thead>"
            f"<tbody>{cells}</tbody></table>")  # fmt: skip


def csp() -> str:
    """Return the page's Content-Security-Policy: nothing but its one inline style."""
    digest = base64.b64encode(hashlib.sha256(CSS.encode()).digest()).decode()
    return (f"default-src 'none'; style-src 'sha256-{digest}'; img-src data:; base-uri 'none'; "
            "form-action 'none'")


def render_session(s: SessionData) -> str:
    """Return the session's page (same inputs give the same bytes)."""
    t0 = _t0(s)
    ends = [(int(df["time_ns"].max()) - t0) / 1e9  # type: ignore[arg-type]
            for df in s.tables.values() if "time_ns" in df.columns and df.height]  # fmt: skip
    span = (0.0, max(ends) if ends else 1.0)
    figs = _timeline(s, t0, span) + _head(s, t0, span) + _hand(s, t0, span)
    drops = drop_rows(s)
    parts = [
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">",
        f'<meta http-equiv="Content-Security-Policy" content="{csp()}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta name="generator" content="{GENERATOR}">',
        f"<title>session {esc(s.name)}</title><style>{CSS}</style></head><body>",
        f'<p><a href="../index.html#data">&larr; report</a></p><h1>Session {esc(s.name)}</h1>',
        _table(["quantity", "value"], _summary(s)),
        "<h2>Over time</h2>", figs or '<p class="na">No time series for this session.</p>',
        "<h2>Dropped rows by reason</h2>",
        _table(["source", "reason", "rows"], drops) if drops else '<p class="na">None.</p>',
        "</body></html>\n",
    ]
    return "".join(parts)


def page_path(name: str) -> str:
    """Return a session page's path relative to reports/."""
    return f"sessions/{name}.html"


def links(names: Sequence[str]) -> str:
    """Return the dataset section's list of links to the session pages."""
    if not names:
        return ""
    items = "".join(f'<li><a href="{esc(page_path(n))}">{esc(n)}</a></li>' for n in names)
    return f"<h3>Session quality pages</h3><ul class=\"sessions\">{items}</ul>"


def write_pages(root: Path, folder: Path, write: Callable[[str, Path], None]) -> list[str]:
    """Write every session's page into `folder`, remove pages of sessions gone; return problems."""
    problems: list[str] = []
    names = session_names(root)
    for name in names:
        write(render_session(load(root, name, problems)), folder / f"{name}.html")
    keep = {f"{n}.html" for n in names}
    foreign = []
    for old in sorted(folder.glob("*.html")) if folder.is_dir() else []:
        if old.name in keep:
            continue
        if _written_here(old):  # a page of a session that is gone
            old.unlink()
        else:
            foreign.append(old.name)
    if foreign:
        print(f"warning: report: left {len(foreign)} pages in {folder} that it did not write: "
              f"{', '.join(foreign[:10])}", file=sys.stderr)
    return problems


def _written_here(page: Path) -> bool:
    """Return whether `page` is a session page this module wrote (its generator tag says so)."""
    try:
        with page.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return f'<meta name="generator" content="{GENERATOR}">'.encode() in head
