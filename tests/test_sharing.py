"""Share a DVC pipeline's outputs through a local remote: push, clone, pull, and nothing re-runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# A two-stage pipeline over tiny files: `make` writes a table, `summarise` reports on it.
DVC_YAML = """\
stages:
  make:
    cmd: python make.py
    deps: [make.py, input.txt]
    params: [make.scale]
    outs: [data/table.csv]
  summarise:
    cmd: python summarise.py
    deps: [summarise.py, data/table.csv]
    outs: [reports/index.html]
    metrics:
      - reports/summary.json:
          cache: false
"""

MAKE_PY = """\
import pathlib, yaml
scale = yaml.safe_load(open("params.yaml"))["make"]["scale"]
rows = [int(v) * scale for v in open("input.txt").read().split()]
pathlib.Path("data").mkdir(exist_ok=True)
pathlib.Path("data/table.csv").write_text("v\\n" + "".join(f"{r}\\n" for r in rows))
"""

SUMMARISE_PY = """\
import json, pathlib
vals = [int(v) for v in open("data/table.csv").read().split()[1:]]
pathlib.Path("reports").mkdir(exist_ok=True)
pathlib.Path("reports/index.html").write_text(f"<p>sum {sum(vals)} of {len(vals)}</p>\\n")
pathlib.Path("reports/summary.json").write_text(json.dumps({"sum": sum(vals), "n": len(vals)}))
"""


def _dvc() -> list[str]:
    """Return the command that runs this environment's DVC."""
    exe = Path(sys.executable).with_name("dvc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "dvc"]


def _env(repo: Path) -> dict[str, str]:
    """Return an environment that keeps DVC's site cache inside `repo` and analytics off."""
    env = dict(os.environ)
    env["DVC_NO_ANALYTICS"] = "1"
    env["DVC_SITE_CACHE_DIR"] = str(repo / ".dvc" / "site-cache")
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("GIT_DIR", None)
    env.pop("GIT_WORK_TREE", None)
    return env


def _run(cmd: list[str], cwd: Path) -> str:
    """Run `cmd` in `cwd`, failing the test with its output on a non-zero exit."""
    proc = subprocess.run(cmd, cwd=cwd, env=_env(cwd), capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc.stdout + proc.stderr


def _git(cwd: Path, *args: str) -> str:
    return _run(["git", *args], cwd)


@pytest.fixture
def origin(tmp_path: Path) -> Path:
    """Make a git + DVC repository with the two-stage pipeline, reproduced and committed."""
    repo = tmp_path / "origin"
    repo.mkdir()
    _git(repo, "init", "-q", "-b", "main")
    _git(repo, "config", "user.name", "reachcast test")
    _git(repo, "config", "user.email", "test@reachcast.invalid")
    _run([*_dvc(), "init", "-q"], repo)
    _run([*_dvc(), "config", "core.analytics", "false"], repo)
    with (repo / ".dvc" / ".gitignore").open("a") as f:
        f.write("/site-cache\n")  # as in the project: the site cache lives in the repo, untracked
    (repo / "dvc.yaml").write_text(DVC_YAML)
    (repo / "params.yaml").write_text("make:\n  scale: 3\n")
    (repo / "make.py").write_text(MAKE_PY)
    (repo / "summarise.py").write_text(SUMMARISE_PY)
    (repo / "input.txt").write_text("1 2 3 4\n")
    _run([*_dvc(), "repro", "-q"], repo)
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "pipeline")
    return repo


def test_push_clone_pull_is_clean_and_identical(origin: Path, tmp_path: Path) -> None:
    """After push, clone and pull, `dvc status` is clean, nothing re-runs, outputs are identical."""
    remote = tmp_path / "remote"
    _run([*_dvc(), "remote", "add", "-d", "shared", str(remote)], origin)
    _git(origin, "commit", "-q", "-am", "remote")
    _run([*_dvc(), "push", "-q"], origin)
    assert any(p.is_file() for p in remote.rglob("*")), "push wrote nothing to the remote"

    clone = tmp_path / "clone"
    _git(tmp_path, "clone", "-q", str(origin), str(clone))
    assert not (clone / "reports" / "index.html").exists()  # outputs come from DVC, not git
    # A fresh clone has an empty cache: pull must fetch from the remote, not from origin's cache.
    shutil.rmtree(origin / ".dvc" / "cache")
    _run([*_dvc(), "pull", "-q"], clone)

    status = _run([*_dvc(), "status"], clone)
    assert "up to date" in status, status
    repro = _run([*_dvc(), "repro"], clone)
    assert "didn't change, skipping" in repro and "Running stage" not in repro, repro
    for rel in ("data/table.csv", "reports/index.html", "reports/summary.json"):
        assert (clone / rel).read_bytes() == (origin / rel).read_bytes(), rel
    assert (clone / "reports/index.html").read_text() == "<p>sum 30 of 4</p>\n"
    assert _git(clone, "status", "--porcelain").strip() == ""


def test_changed_param_reruns_only_downstream(origin: Path) -> None:
    """A changed param re-runs its stage and the stage that reads its output, nothing else stale."""
    (origin / "params.yaml").write_text("make:\n  scale: 5\n")
    status = _run([*_dvc(), "status"], origin)
    assert "modified:           make.scale" in status, status
    out = _run([*_dvc(), "repro"], origin)
    assert "Running stage 'make'" in out and "Running stage 'summarise'" in out, out
    assert (origin / "reports/index.html").read_text() == "<p>sum 50 of 4</p>\n"
