"""Per-recording work that re-runs only for recordings whose inputs changed.

DVC sees one stage over the whole raw folder (outputs marked `persist: true`); inside it, each
recording's output carries a stamp (hash of the recording's bytes, the stage's params and code
version), and a recording whose stamp matches is skipped. Adding one recording to a dataset of N
therefore does the work for that one only.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from stages.core.outputs import temp_sibling

STAMP_SUFFIX = ".stamp.json"
DIGESTS = "digests"  # recording digests by path and signature, a folder of state_dir()
RACY_S = 2.0  # a file changed this recently is hashed, never taken from the digest cache


def _hash_files(path: Path, files: list[Path]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for f in files:
        h.update(str(f.relative_to(path) if path.is_dir() else f.name).encode())
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
    return h.hexdigest()


def state_dir() -> Path:
    """Return the folder of this machine's untracked state ($REACHCAST_STATE_DIR, else .reachcast).

    Nothing in it is a DVC output or goes into one: deleting it only costs time.
    """
    env = os.environ.get("REACHCAST_STATE_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / ".reachcast"


def _signature(files: list[Path]) -> list[list[int]] | None:
    """Return what identifies the files' bytes without reading them; None if one is too new.

    Size, mtime, ctime (which no tool can set back), inode and device of each file. A file
    changed in the last RACY_S seconds could change again within the same timestamp tick, so
    its digest is not cached (git's "racy" rule).
    """
    now = time.time_ns()
    sig = []
    for f in files:
        st = f.stat()
        if now - max(st.st_mtime_ns, st.st_ctime_ns) < RACY_S * 1_000_000_000:
            return None
        sig.append([st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev])
    return sig


def file_digest(path: Path, *, cache: bool = True) -> str:
    """Return a BLAKE2b digest of a file, or of every file under a folder, in sorted order.

    With `cache`, the digest is kept in state_dir()/digests/ (one small file per path) with
    the files' signature (_signature); while the signature stays the same, the digest is read
    from there instead of hashing the bytes again (a 500 MB recording: about 1 s). That is how
    DVC decides whether to re-hash a file, with ctime added.
    """
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    sig = _signature(files) if cache else None
    if sig is None:
        return _hash_files(path, files)
    key = str(path.resolve())
    name = hashlib.blake2b(key.encode(), digest_size=16).hexdigest()
    entry = state_dir() / DIGESTS / f"{name}.json"
    try:
        hit = json.loads(entry.read_text())
    except (OSError, ValueError):  # none yet, or damaged: hashed again below
        hit = None
    if (isinstance(hit, dict) and hit.get("path") == key and hit.get("signature") == sig
            and isinstance(hit.get("digest"), str)):  # fmt: skip
        return str(hit["digest"])
    digest = _hash_files(path, files)
    tmp = temp_sibling(entry)  # unique across the hosts of a shared filesystem (Ray nodes)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps({"path": key, "signature": sig, "digest": digest}) + "\n")
        tmp.replace(entry)  # whole or not at all, whichever process writes it
    except OSError as err:  # a read-only checkout: hashing still works, only slower
        with contextlib.suppress(OSError):  # none made, or no folder to make it in
            tmp.unlink()
        print(f"warning: cannot cache the digest of {path} in {entry} ({err})", file=sys.stderr)
    return digest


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
