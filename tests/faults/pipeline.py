"""Run the per-recording stages (and the dataset stages) on one recording; read their books.

Each stage runs through the CLI's own entry point (`stages.cli.main`), so a ReachcastError becomes
the same one `error:` line and exit status 1 a user sees; outputs land in the layout DVC uses
(interim/<session>/, <feature>/<session>.parquet), so reach_dataset can read them.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from stages.cli import main
from stages.pipeline import motion_dataset, reach_dataset

ROOT = Path(__file__).resolve().parents[2]
# command -> (output folder, suffix); ingest writes a folder per session
STAGES: dict[str, tuple[str, str]] = {
    "ingest": ("interim", ""),
    "ee-labels": ("ee", ".parquet"),
    "glove": ("glove", ".parquet"),
    "hand-track": ("hand_track", ".parquet"),
    "head-pose": ("head_pose", ".parquet"),
}


def params_file(path: Path, raw_dir: Path | None = None, workers: int = 1) -> Path:
    """Write the project's params.yaml with vision workers (and dataset.raw_dir) changed."""
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    data["head_pose"]["workers"] = workers
    data["hand_track"]["workers"] = workers
    if raw_dir is not None:
        data["dataset"]["raw_dir"] = str(raw_dir)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@dataclass
class Outcome:
    """What one stage did: exit status, stderr lines, and its metrics (or manifest) if it ran."""

    rc: int
    stderr: list[str]
    metrics: dict[str, Any] = field(default_factory=dict)


def run_cli(argv: list[str]) -> tuple[int, list[str]]:
    """Run `reachcast ARGV` in this process; return (exit status, stderr lines)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, err.getvalue().splitlines()


def run_pipeline(rec: Path, out: Path, params: Path) -> dict[str, Outcome]:
    """Run each per-recording stage on `rec` into `out`, then the dataset stages on their tables."""
    session = rec.stem
    got: dict[str, Outcome] = {}
    for cmd, (folder, suffix) in STAGES.items():
        dest = out / folder / f"{session}{suffix}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        rc, err = run_cli([cmd, str(rec), "-o", str(dest), "--params", str(params)])
        o = Outcome(rc, err)
        meta = dest / "manifest.json" if cmd == "ingest" else dest.with_suffix(".metrics.json")
        if rc == 0:
            o.metrics = json.loads(meta.read_text())
        got[cmd] = o
    if all(got[c].rc == 0 for c in ("ee-labels", "hand-track", "head-pose")):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = reach_dataset.main([
                "--params", str(params), "--interim", str(out / "interim"),
                "--hand-track", str(out / "hand_track"), "--head-pose", str(out / "head_pose"),
                "--ee", str(out / "ee"), "-o", str(out / "reach.parquet"),
                "--metrics", str(out / "reach.json"),
            ])  # fmt: skip
        o = Outcome(rc, err.getvalue().splitlines())
        if rc == 0:
            o.metrics = json.loads((out / "reach.json").read_text())
        got["reach_dataset"] = o
    if got["glove"].rc == 0:
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = motion_dataset.main([
                "--params", str(params), "--interim", str(out / "interim"),
                "--glove", str(out / "glove"), "-o", str(out / "hand_motion.parquet"),
                "--norm", str(out / "hand_motion.norm.json"), "--metrics", str(out / "motion.json"),
            ])  # fmt: skip
        o = Outcome(rc, err.getvalue().splitlines())
        if rc == 0:
            o.metrics = json.loads((out / "motion.json").read_text())
        got["motion_dataset"] = o
    return got


def books(got: dict[str, Outcome]) -> dict[str, dict[str, Any]]:
    """Return {stage: {in, kept, dropped}} of the stages that ran; assert each one balances.

    ingest: per role, messages = rows + dropped + duplicates (tf_static, whose messages hold
    several transforms, balances in messages: kept messages = messages - dropped).
    """
    figures: dict[str, dict[str, Any]] = {}
    for cmd, o in got.items():
        if o.rc != 0:
            continue
        m = o.metrics
        if cmd == "ingest":
            for role, r in m["roles"].items():
                dropped = dict(r["dropped"])
                if r["duplicates"]:
                    dropped["duplicate"] = r["duplicates"]
                if role == "tf_static":
                    kept = r["messages"] - sum(r["dropped"].values())
                    assert r["rows"] >= kept, (role, r)
                else:
                    kept = r["rows"]
                    assert r["messages"] == kept + sum(dropped.values()), (role, r)
                figures[f"ingest:{role}"] = {"in": r["messages"], "kept": kept, "dropped": dropped}
            continue
        key_in, key_kept = {
            "ee-labels": ("states_in", "states_kept"),
            "glove": ("frames_in", "frames_used"),
            "hand-track": ("rows_in", "rows_kept"),
            "head-pose": ("rows_in", "rows_kept"),
            "reach_dataset": ("trials_in", "kept"),
            "motion_dataset": ("repetitions_in", "kept"),
        }[cmd]
        dropped = {k: v for k, v in m["dropped"].items() if v}
        assert all(v >= 0 for v in dropped.values()), (cmd, m)
        assert m[key_in] == m[key_kept] + sum(dropped.values()), (cmd, m)
        figures[cmd] = {"in": m[key_in], "kept": m[key_kept], "dropped": dropped}
    return figures


def assert_clean_exit(o: Outcome) -> None:
    """A stage either succeeded or printed exactly one `error:` line (warnings aside)."""
    assert not any("Traceback" in line for line in o.stderr), o.stderr
    if o.rc != 0:
        assert o.rc == 1, o
        errors = [line for line in o.stderr if not line.startswith("warning: ")]
        assert len(errors) == 1 and errors[0].startswith("error: "), o.stderr
