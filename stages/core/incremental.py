"""Per-recording work that re-runs only for recordings whose inputs changed.

DVC sees one stage over the whole raw folder (outputs marked `persist: true`); inside it, each
recording's output carries a stamp (hash of the recording's bytes, the stage's params and code
version), and a recording whose stamp matches is skipped. Adding one recording to a dataset of N
therefore does the work for that one only.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

STAMP_SUFFIX = ".stamp.json"


def file_digest(path: Path) -> str:
    """Return a BLAKE2b digest of a file, or of every file under a folder, in sorted order."""
    h = hashlib.blake2b(digest_size=16)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path) if path.is_dir() else f.name).encode())
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
    return h.hexdigest()


def stamp_of(recording: Path, config: Any, version: str) -> dict[str, str]:
    """Return the stamp that identifies one unit of work."""
    cfg = json.dumps(config, sort_keys=True, default=str)
    return {
        "recording": file_digest(recording),
        "config": hashlib.blake2b(cfg.encode(), digest_size=16).hexdigest(),
        "version": version,
    }


def up_to_date(out: Path, stamp: dict[str, str]) -> bool:
    """Return whether `out` exists with exactly this stamp beside it."""
    sp = out.with_name(out.name + STAMP_SUFFIX)
    if not out.exists() or not sp.exists():
        return False
    try:
        return bool(json.loads(sp.read_text()) == stamp)
    except (OSError, ValueError):
        return False


def write_stamp(out: Path, stamp: dict[str, str]) -> None:
    """Record the stamp of a finished output (written last, so a killed run leaves none)."""
    sp = out.with_name(out.name + STAMP_SUFFIX)
    tmp = sp.with_name(sp.name + ".tmp")
    tmp.write_text(json.dumps(stamp, sort_keys=True) + "\n")
    tmp.replace(sp)


def prune(out_dir: Path, keep: Iterable[str], *, suffix: str = "") -> list[str]:
    """Remove outputs under out_dir whose session is not in `keep`; return what was removed."""
    keep_set = set(keep)
    removed: list[str] = []
    if not out_dir.exists():
        return removed
    for p in sorted(out_dir.iterdir()):
        if p.name.startswith("_"):  # the stage's own files (_summary.json), not a session's
            continue
        name = p.name
        if name.endswith(STAMP_SUFFIX):
            name = name[: -len(STAMP_SUFFIX)]
        for sfx in (".metrics.json", suffix):
            if sfx and name.endswith(sfx):
                name = name[: -len(sfx)]
        if name not in keep_set:
            removed.append(p.name)
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()
    return removed


def run_each(
    recordings: list[Path],
    out_for: Callable[[Path], Path],
    config: Any,
    version: str,
    work: Callable[[Path, Path], None],
) -> dict[str, list[str]]:
    """Run `work(recording, out)` for each recording whose stamp changed; say what ran."""
    ran, skipped = [], []
    for rec in recordings:
        out = out_for(rec)
        stamp = stamp_of(rec, config, version)
        if up_to_date(out, stamp):
            skipped.append(rec.name)
            continue
        work(rec, out)
        write_stamp(out, stamp)
        ran.append(rec.name)
    return {"ran": ran, "skipped": skipped}
