"""Show a recording's topics, types, counts, rates, time range and any problems found."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stages.io.base import Salvage
from stages.io.reader import open_recording


@dataclass
class _Topic:
    msgtype: str
    count: int = 0
    first: int | None = None
    last: int | None = None
    out_of_order: int = 0
    prev: int | None = None
    sizes: int = 0
    problems: list[str] = field(default_factory=list)


def inspect_recording(path: Path) -> dict[str, Any]:
    """Stream every message once (without decoding) and summarise each topic."""
    topics: dict[str, _Topic] = {}
    with open_recording(path) as rec:
        for ch in rec.channels():
            topics.setdefault(ch.topic, _Topic(msgtype=ch.msgtype))
        for m in rec.messages():
            t = topics.setdefault(m.topic, _Topic(msgtype=m.msgtype))
            t.count += 1
            t.sizes += len(m.data)
            if t.prev is not None and m.log_time < t.prev:
                t.out_of_order += 1
            t.prev = m.log_time
            t.first = m.log_time if t.first is None else min(t.first, m.log_time)
            t.last = m.log_time if t.last is None else max(t.last, m.log_time)
        salvage = rec.salvage
    out: dict[str, Any] = {"recording": str(path), "topics": {}, "problems": []}
    starts = [t.first for t in topics.values() if t.first is not None]
    ends = [t.last for t in topics.values() if t.last is not None]
    out["start_ns"], out["end_ns"] = (min(starts), max(ends)) if starts else (None, None)
    for name in sorted(topics):
        t = topics[name]
        span = (t.last - t.first) / 1e9 if t.first is not None and t.last is not None else 0.0
        out["topics"][name] = {
            "msgtype": t.msgtype,
            "messages": t.count,
            "bytes": t.sizes,
            "rate_hz": round((t.count - 1) / span, 3) if span > 0 else None,
            "first_ns": t.first,
            "last_ns": t.last,
            "out_of_order": t.out_of_order,
        }
        if t.out_of_order:
            out["problems"].append(f"{name}: {t.out_of_order} message(s) out of log-time order")
        if t.count == 0:
            out["problems"].append(f"{name}: no messages")
    out["salvage"] = salvage.record()
    out["problems"].extend(_damage(salvage))
    return out


def _damage(s: Salvage) -> list[str]:
    """Return one line per kind of loss in a salvage record (none when nothing was lost)."""
    if not s.damaged:
        return []
    lines = [f"damaged file, salvaged: {s.describe()}"]
    for key, n in sorted(s.skipped_by_reason.items()):
        lines.append(f"{n} chunk(s) skipped: {key}")
    for key, n in sorted(s.dropped.items()):
        lines.append(f"{n} message(s) dropped: {key}")
    return lines


def format_report(info: dict[str, Any]) -> str:
    """Render the summary as a plain-text table."""
    lines = [f"recording: {info['recording']}"]
    if info["start_ns"] is not None:
        dur = (info["end_ns"] - info["start_ns"]) / 1e9
        lines.append(f"time: {info['start_ns']} .. {info['end_ns']} ns ({dur:.3f} s)")
    lines.append(f"{'topic':40} {'type':42} {'count':>8} {'rate Hz':>9}")
    for name, t in info["topics"].items():
        rate = f"{t['rate_hz']:.2f}" if t["rate_hz"] else "-"
        lines.append(f"{name:40} {t['msgtype']:42} {t['messages']:>8} {rate:>9}")
    lines.append("problems: " + ("none" if not info["problems"] else ""))
    lines.extend(f"  - {p}" for p in info["problems"])
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary of one recording."""
    info = inspect_recording(args.recording)
    print(json.dumps(info, indent=2, sort_keys=True) if args.json else format_report(info))
    return 0
