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
import secrets
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from stages.core.outputs import metrics_path, temp_sibling
from stages.core.reading import ENTRY_LIMIT, Unreadable, read_small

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


SAMPLE = 1 << 16  # bytes read from each end of each file for an entry's content check


def _sample(files: list[Path]) -> bytes:
    """Return a digest of each file's first and last SAMPLE bytes (cheap: 128 KiB a file)."""
    h = hashlib.blake2b(digest_size=16)
    for f in files:
        with f.open("rb") as fh:
            h.update(fh.read(SAMPLE))
            size = fh.seek(0, os.SEEK_END)
            fh.seek(max(SAMPLE, size - SAMPLE))
            h.update(fh.read(SAMPLE))
    return h.digest()


def _cache_key(folder: Path) -> bytes:
    """Return this cache's secret (made on first use, mode 0600); OSError if it cannot be had."""
    path = folder / ".key"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        pass
    else:
        with os.fdopen(fd, "wb") as fh:
            fh.write(secrets.token_bytes(32))
    try:
        key = read_small(path, ENTRY_LIMIT)
    except Unreadable as err:
        raise OSError(f"its key {path}: {err}") from err
    if len(key) != 32:
        raise OSError(f"its key {path} is damaged (delete it: the cache is rebuilt)")
    return key


def _entry_check(key: bytes, path: str, sig: list[list[int]], digest: str,
                 sample: bytes) -> str:  # fmt: skip
    """Return the keyed check that ties an entry to its path, signature, digest and content."""
    msg = json.dumps([path, sig, digest, sample.hex()]).encode()
    return hashlib.blake2b(msg, key=key, digest_size=16).hexdigest()


def file_digest(path: Path, *, cache: bool = True) -> str:
    """Return a BLAKE2b digest of a file, or of every file under a folder, in sorted order.

    With `cache`, the digest is kept in state_dir()/digests/ (one small file per path) with
    the files' signature (_signature); while the signature stays the same, the digest is read
    from there instead of hashing the bytes again (a 500 MB recording: about 1 s). That is how
    DVC decides whether to re-hash a file, with ctime added. Each entry carries a check keyed
    with the cache's own secret over its path, signature, digest and a sample of the content
    (each file's first and last 64 KiB), so an entry written by anything else (a forged one
    with the current signature and an old digest, one copied from another path) is not
    trusted; an entry that is not a small regular file (a FIFO) is never waited on.
    """
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    sig = _signature(files) if cache else None
    if sig is None:
        return _hash_files(path, files)
    key = str(path.resolve())
    folder = state_dir() / DIGESTS
    try:
        secret = _cache_key(folder)
    except OSError as err:  # a read-only checkout: hashing still works, only slower
        print(f"warning: cannot cache the digest of {path} in {folder} ({err})", file=sys.stderr)
        return _hash_files(path, files)
    name = hashlib.blake2b(key.encode(), digest_size=16).hexdigest()
    entry = folder / f"{name}.json"
    sample = _sample(files)
    try:
        hit = json.loads(read_small(entry, ENTRY_LIMIT))
    except (Unreadable, ValueError):  # none yet, damaged or not a file: hashed again below
        hit = None
    if (isinstance(hit, dict) and hit.get("path") == key and hit.get("signature") == sig
            and isinstance(hit.get("digest"), str)
            and hit.get("check") == _entry_check(secret, key, sig, hit["digest"], sample)):
        return str(hit["digest"])
    digest = _hash_files(path, files)
    record = {"path": key, "signature": sig, "digest": digest,
              "check": _entry_check(secret, key, sig, digest, sample)}  # fmt: skip
    tmp = temp_sibling(entry)  # unique across the hosts of a shared filesystem (Ray nodes)
    try:
        tmp.write_text(json.dumps(record) + "\n")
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


def output_digests(out: Path) -> dict[str, str]:
    """Return {file name: digest} of what a unit wrote: its table and metrics, or its folder.

    Digests are of content and names relative to the output, so the same output in two clones
    gives the same stamp.
    """
    if out.is_dir():
        return {f"{out.name}/": file_digest(out)}
    if not out.is_file():
        return {}
    files = [out, metrics_path(out)] if out.suffix else [out]
    return {f.name: file_digest(f) for f in files if f.is_file()}


def up_to_date(out: Path, stamp: dict[str, str]) -> bool:
    """Return whether `out` exists with this stamp beside it and the bytes the stamp recorded.

    An output edited, truncated or emptied since it was written is not up to date (one line on
    stderr says so), whatever its inputs: the next run rebuilds it.
    """
    sp = out.with_name(out.name + STAMP_SUFFIX)
    if not out.exists() or not sp.exists():
        return False
    try:
        saved = json.loads(read_small(sp, ENTRY_LIMIT))
    except (Unreadable, ValueError):  # damaged, or not a file (a FIFO is never waited on)
        return False
    if not isinstance(saved, dict):
        return False
    outputs = saved.pop("outputs", None)
    if saved != stamp:
        return False
    if not isinstance(outputs, dict) or output_digests(out) != outputs:
        print(f"warning: {out}: not the bytes its run wrote (edited, truncated or emptied "
              "since): rebuilding it", file=sys.stderr)
        return False
    return True


def write_stamp(out: Path, stamp: dict[str, str]) -> None:
    """Record the stamp of a finished output with its bytes' digests (written last, so a killed
    run leaves none)."""
    sp = out.with_name(out.name + STAMP_SUFFIX)
    tmp = sp.with_name(sp.name + ".tmp")
    tmp.write_text(json.dumps({**stamp, "outputs": output_digests(out)}, sort_keys=True) + "\n")
    tmp.replace(sp)


def prune(out_dir: Path, keep: Iterable[str], *, suffix: str = "") -> tuple[list[str], list[str]]:
    """Remove what this stage wrote for sessions not in `keep`; return (removed, left alone).

    Only an output with its stamp beside it was written by the stage: that output, its metrics
    and its stamp go. A folder output loses only the files its manifest.json lists (then the
    folder, if that emptied it). Everything else under out_dir (a user's notes, another tool's
    folder, an output whose stamp is gone) is left where it is and returned as left alone.
    """
    keep_set = set(keep)
    removed: list[str] = []
    left: list[str] = []
    if not out_dir.is_dir():
        return removed, left
    entries = sorted(out_dir.iterdir())
    stamped = {p.name[: -len(STAMP_SUFFIX)] for p in entries if p.name.endswith(STAMP_SUFFIX)}
    gone = {name for name in stamped if _session(name, suffix) not in keep_set}
    for out_name in sorted(gone):
        out = out_dir / out_name
        if out.is_dir() and not out.is_symlink():
            removed_all = _remove_listed(out, left)
        else:
            removed_all = True
            if out.exists() or out.is_symlink():
                out.unlink()
        metrics = metrics_path(out) if suffix else None
        if metrics is not None and metrics.is_file():
            metrics.unlink()
            removed.append(metrics.name)
        if removed_all:
            (out_dir / (out_name + STAMP_SUFFIX)).unlink()
            removed += [out_name, out_name + STAMP_SUFFIX]
        else:
            removed.append(f"{out_name}/ (its listed files)")
    for p in entries:
        name = p.name
        if name.startswith(("_", ".")) or name.endswith(STAMP_SUFFIX) or name in gone:
            continue  # the stage's own files (_summary.json), temps, stamps, reported above
        if not (p.exists() or p.is_symlink()):
            continue  # removed just now
        is_metrics = bool(suffix) and name.endswith(".metrics.json")
        session = name[: -len(".metrics.json")] if is_metrics else _session(name, suffix)
        if session in keep_set and (is_metrics or name == session + suffix):
            continue  # a current session's output (a killed run may have left it unstamped)
        left.append(name)
    return removed, sorted(set(left))


def _session(out_name: str, suffix: str) -> str:
    return out_name[: -len(suffix)] if suffix and out_name.endswith(suffix) else out_name


def _remove_listed(folder: Path, left: list[str]) -> bool:
    """Remove the files folder/manifest.json lists, and the folder if that empties it.

    Return whether the folder is gone; what is left in it is added to `left`.
    """
    try:
        listed = json.loads(read_small(folder / "manifest.json", 1 << 24)).get("files") or []
    except (Unreadable, ValueError, AttributeError):
        listed = []
    for name in {str(n) for n in listed} | {"manifest.json"}:
        f = folder / name
        if Path(name).name == name and (f.is_file() or f.is_symlink()):
            f.unlink()
    rest = sorted(p.name for p in folder.iterdir())
    if rest:
        left += [f"{folder.name}/{n}" for n in rest]
        return False
    folder.rmdir()
    return True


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
