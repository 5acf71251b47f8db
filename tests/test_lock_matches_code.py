"""The committed dvc.lock describes the committed code and params: a clone re-runs nothing for them.

`dvc status` on the checkout may say outputs are missing (a fresh clone has no data until
`dvc pull`), but never that a code or params dependency was modified: that would mean the lock
was written from another tree (files git does not track inside a code folder enter the lock's
hash), and every colleague's `dvc repro` would re-run those stages. CI runs this on a fresh
clone, which is exactly the check. Developers: re-run the pipeline and commit dvc.lock from a
clean tree (README, "Contributing").
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from stages.core.code_deps import expand
from stages.core.params import load_yaml

ROOT = Path(__file__).resolve().parents[1]
# dependencies that are source, though git does not track them: the verified model files
UNTRACKED_SOURCE = (".assets/",)


def _tracked(root: Path) -> set[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True)
    return set(filter(None, out.stdout.decode().split("\0")))


def source_changes(status: dict[str, list[object]], tracked: set[str]) -> dict[str, list[str]]:
    """Return {stage: [what changed]} for changed commands and code or params dependencies.

    A dependency is source when git tracks it (a file, or files under a folder) or it is one of
    UNTRACKED_SOURCE; data dependencies (recordings, upstream outputs) are left out.
    """
    def is_source(path: str) -> bool:
        p = path.rstrip("/")
        return (p in tracked or any(t.startswith(p + "/") for t in tracked)
                or path.startswith(UNTRACKED_SOURCE))

    out: dict[str, list[str]] = {}
    for stage, entries in status.items():
        found: list[str] = []
        for entry in entries:
            if entry == "changed command" or entry == "always changed":
                found.append(str(entry))
            elif isinstance(entry, dict):
                for path, what in (entry.get("changed deps") or {}).items():
                    if is_source(path):
                        found.append(f"{path}: {what}")
        if found:
            out[stage] = found
    return out


def test_dvc_status_lists_no_modified_code_or_params_dependency() -> None:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    res = subprocess.run([sys.executable, "-m", "dvc", "status", "--json"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    status = json.loads(res.stdout or "{}")
    changed = source_changes(status, _tracked(ROOT))
    assert changed == {}, (
        "dvc.lock does not match the committed code/params (re-run the pipeline and commit "
        f"dvc.lock from a clean tree): {json.dumps(changed, indent=1)[:3000]}")
    # the check saw every stage: a lock with stages missing would pass it vacuously
    lock = load_yaml(ROOT / "dvc.lock")["stages"]
    assert set(lock) == set(expand(load_yaml(ROOT / "dvc.yaml")["stages"]))


def test_the_check_catches_a_modified_code_dep_and_ignores_missing_data() -> None:
    tracked = {"stages/core/errors.py", "stages/io/reader.py", "params.yaml"}
    status: dict[str, list[object]] = {
        "ingest": [{"changed deps": {"stages/core": "modified", "data/raw/sample": "deleted"}},
                   {"changed outs": {"data/interim": "deleted"}}],
        "glove": [{"changed deps": {"params.yaml": {"glove.fps": "modified"}}}],
        "report": [{"changed deps": {"data/datasets/reach.parquet": "deleted"}}],
        "head_pose": [{"changed deps": {".assets/face_landmarker.task": "modified"}}],
        "split": ["changed command"],
    }
    assert source_changes(status, tracked) == {
        "ingest": ["stages/core: modified"],
        "glove": ["params.yaml: {'glove.fps': 'modified'}"],
        "head_pose": [".assets/face_landmarker.task: modified"],
        "split": ["changed command"],
    }
