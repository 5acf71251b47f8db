"""`make determinism`: run the whole pipeline twice from scratch and compare every output's bytes.

Persisted per-recording outputs (and their stamps) are deleted before each run, so the second
run recomputes everything instead of skipping up-to-date recordings.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

PERSISTED = ("data/interim", "data/features")


def outputs(lock: Path = Path("dvc.lock")) -> list[Path]:
    """Return every output path named in dvc.lock (files and folders)."""
    data = yaml.safe_load(lock.read_text())
    paths = {Path(o["path"]) for st in data["stages"].values() for o in st.get("outs", [])}
    return sorted(paths)


def digests(paths: list[Path]) -> dict[str, str]:
    """Return {file: sha256} for every file under the given paths."""
    out: dict[str, str] = {}
    for p in paths:
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def run_once(targets: list[str]) -> dict[str, str]:
    """Clear persisted outputs, run `dvc repro --force`, and hash what it wrote."""
    for d in PERSISTED:
        shutil.rmtree(d, ignore_errors=True)
    subprocess.run(["dvc", "repro", "--force", *targets], check=True)
    return digests(outputs())


def main(argv: list[str] | None = None) -> int:
    """Compare two complete runs; exit 1 and list the files that differ."""
    targets = list(sys.argv[1:] if argv is None else argv)
    first = run_once(targets)
    second = run_once(targets)
    differ = sorted(k for k in first.keys() | second.keys() if first.get(k) != second.get(k))
    if differ:
        print(f"error: {len(differ)} of {len(first)} output files differ between runs:")
        for k in differ[:50]:
            print(f"  {k}")
        return 1
    print(f"determinism: {len(first)} output files byte-identical across two full runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
