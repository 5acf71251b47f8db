"""Gather what the report shows: metrics, plot data, manifests, dataset summaries, run identity."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl
import yaml

# Where the pipeline writes what the report reads (DESIGN.md), relative to the repository root.
METRICS_DIR = Path("reports/metrics")
PLOTS_DIR = Path("reports/plots")
INTERIM_DIR = Path("data/interim")
FEATURES_DIR = Path("data/features")
DATASETS_DIR = Path("data/datasets")
MODELS_DIR = Path("data/models")
BENCH_JSON = Path("reports/bench.json")
IDENTITY_PATHS = ("stages", "params.yaml", "dvc.yaml", "pyproject.toml", "requirements.lock")


@dataclass
class Inputs:
    """Everything read from disk; a piece that is missing stays empty and the page says so."""

    root: Path
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> metrics JSON
    plots: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> {file: JSON}
    histories: dict[str, Any] = field(default_factory=dict)  # model -> training history JSON
    manifests: dict[str, dict[str, Any]] = field(default_factory=dict)  # session -> manifest
    kinds: dict[str, str] = field(default_factory=dict)  # session -> poses | reach (its trials)
    stage_metrics: list[tuple[str, str, dict[str, Any]]] = field(default_factory=list)
    datasets: dict[str, dict[str, Any]] = field(default_factory=dict)  # table -> summary
    dvc_lock: dict[str, Any] | None = None
    params_text: str | None = None
    git: dict[str, str] = field(default_factory=dict)
    bench: dict[str, Any] | None = None
    splits: dict[str, Any] | None = None  # data/datasets/splits.json: the run's folds
    baseline: dict[str, dict[str, Any]] | None = None  # model -> metrics at the --against rev
    against: str | None = None
    problems: list[str] = field(default_factory=list)  # unreadable files, shown on the page


def _json(path: Path, inputs: Inputs) -> Any:
    """Read a JSON file; on failure note the file and reason and return None."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        inputs.problems.append(f"{path.relative_to(inputs.root)}: cannot read ({err})")
        return None


def _git(root: Path, *args: str) -> str | None:
    """Run git in `root`; return its stripped stdout, or None when git fails."""
    try:
        proc = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def git_identity(root: Path) -> dict[str, str]:
    """Return the commit, its subject, and whether tracked code or params differ from it."""
    commit = _git(root, "rev-parse", "HEAD")
    if commit is None:
        return {}
    dirty = _git(root, "status", "--porcelain", "--untracked-files=no", "--", *IDENTITY_PATHS)
    return {
        "commit": commit,
        "subject": _git(root, "log", "-1", "--format=%s") or "",
        "modified": "yes" if dirty else "no",
    }


def baseline_metrics(root: Path, rev: str, models: list[str], inputs: Inputs) -> dict[str, dict]:
    """Read reports/metrics/<model>.json at git revision `rev` for each model that has it."""
    from stages.core.errors import ReachcastError

    if _git(root, "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}") is None:
        raise ReachcastError(f"--against {rev}: not a git revision of {root}")
    listed = _git(root, "ls-tree", "--name-only", f"{rev}:{METRICS_DIR.as_posix()}") or ""
    names = sorted({*models, *(Path(n).stem for n in listed.splitlines() if n.endswith(".json"))})
    out: dict[str, dict] = {}
    for m in names:
        text = _git(root, "show", f"{rev}:{(METRICS_DIR / f'{m}.json').as_posix()}")
        if text is None:
            continue
        try:
            out[m] = json.loads(text)
        except json.JSONDecodeError as err:
            inputs.problems.append(f"{rev}:{METRICS_DIR}/{m}.json: cannot read ({err})")
    return out


def session_kind(trials: Path) -> str:
    """Return 'poses' when a session's trial events name hand poses, 'reach' when they name none.

    A poses session records the glove only: the cameras and the robot's joints are not missing
    from it. '' when the session has no readable trial events.
    """
    try:
        pose = pl.read_parquet(trials, columns=["pose"])["pose"]
    except (OSError, pl.exceptions.PolarsError):
        return ""
    return "poses" if pose.is_not_null().any() else "reach"


def _summarise_reach(path: Path) -> dict[str, Any]:
    df = pl.read_parquet(path, columns=["session", "participant", "trial", "fraction"])
    return {
        "rows": df.height,
        "sessions": df["session"].n_unique(),
        "participants": sorted(df["participant"].unique().to_list()),
        "trials": df.select(["session", "trial"]).unique().height,
        "fractions": sorted(df["fraction"].unique().to_list()),
    }


def _summarise_motion(path: Path) -> dict[str, Any]:
    df = pl.read_parquet(path, columns=["session", "participant", "pose", "repetition"])
    return {
        "rows": df.height,
        "sessions": df["session"].n_unique(),
        "participants": sorted(df["participant"].unique().to_list()),
        "poses": sorted(df["pose"].unique().to_list()),
        "repetitions": df.select(["session", "pose", "repetition"]).unique().height,
    }


def _datasets(root: Path, inputs: Inputs) -> None:
    for name, fn in (("reach", _summarise_reach), ("hand_motion", _summarise_motion)):
        path = root / DATASETS_DIR / f"{name}.parquet"
        if not path.exists():
            continue
        try:
            inputs.datasets[name] = fn(path)
        except (OSError, pl.exceptions.PolarsError) as err:
            inputs.problems.append(f"{path.relative_to(root)}: cannot read ({err})")


def _stage_metrics(root: Path, inputs: Inputs) -> None:
    """Collect every *.metrics.json beside feature tables and datasets as (stage, item, dict)."""
    for base in (FEATURES_DIR, DATASETS_DIR):
        for path in sorted((root / base).rglob("*.metrics.json")):
            data = _json(path, inputs)
            if isinstance(data, dict):
                rel = path.relative_to(root / base)
                stage = rel.parts[0] if len(rel.parts) > 1 else "datasets"
                inputs.stage_metrics.append((stage, path.name[: -len(".metrics.json")], data))
    for path in sorted((root / DATASETS_DIR).glob("*.json")):
        if path.name.endswith(".metrics.json") or path.name in ("splits.json",):
            continue
        if path.name.endswith(".norm.json"):
            continue
        data = _json(path, inputs)
        if isinstance(data, dict) and ("dropped" in data or "rows_in" in data):
            inputs.stage_metrics.append(("datasets", path.stem, data))


def gather(root: Path, *, against: str | None = None) -> Inputs:
    """Read every input under `root` that exists; never fails on a missing piece."""
    inputs = Inputs(root=root, against=against)
    for path in sorted((root / METRICS_DIR).glob("*.json")):
        data = _json(path, inputs)
        if not isinstance(data, dict):
            continue
        if "dropped" in data and not {"model", "problem", "protocols"} & set(data):
            inputs.stage_metrics.append((path.stem, "all sessions", data))  # a dataset's books
        else:
            inputs.metrics[path.stem] = data
    for d in sorted(p for p in (root / PLOTS_DIR).glob("*") if p.is_dir()):
        files = {}
        for path in sorted(d.glob("*.json")):
            data = _json(path, inputs)
            if data is not None:
                files[path.name] = data
        inputs.plots[d.name] = files
    for d in sorted(p for p in (root / MODELS_DIR).glob("*") if p.is_dir()):
        for name in ("history.json", "metrics_history.json"):
            if (d / name).exists():
                hist = _json(d / name, inputs)
                if hist is not None:
                    inputs.histories[d.name] = hist
                break
    for path in sorted((root / INTERIM_DIR).glob("*/manifest.json")):
        data = _json(path, inputs)
        if isinstance(data, dict):
            inputs.manifests[path.parent.name] = data
            kind = session_kind(path.parent / "trials.parquet")
            if kind:
                inputs.kinds[path.parent.name] = kind
    _stage_metrics(root, inputs)
    _datasets(root, inputs)
    if (root / DATASETS_DIR / "splits.json").exists():
        splits = _json(root / DATASETS_DIR / "splits.json", inputs)
        inputs.splits = splits if isinstance(splits, dict) else None
    lock = root / "dvc.lock"
    if lock.exists():
        try:
            inputs.dvc_lock = yaml.safe_load(lock.read_text()) or {}
        except (OSError, yaml.YAMLError) as err:
            inputs.problems.append(f"dvc.lock: cannot read ({err})")
    params = root / "params.yaml"
    if params.exists():
        inputs.params_text = params.read_text()
    if (root / BENCH_JSON).exists():
        bench = _json(root / BENCH_JSON, inputs)
        inputs.bench = bench if isinstance(bench, dict) else None
    # no git commit on the page: the page is a DVC output, and a commit that records its hash in
    # dvc.lock is a new commit, so a re-run from that commit would never give the same bytes
    if against:
        inputs.baseline = baseline_metrics(root, against, sorted(inputs.metrics), inputs)
    return inputs
