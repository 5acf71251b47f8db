"""Each dvc.yaml stage's deps cover every project file its command imports (read with ast)."""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from stages.core.code_deps import closure, cmd_modules, expand, uncovered, unneeded
from stages.per_recording import code_version

ROOT = Path(__file__).resolve().parents[2]


def _stages() -> dict:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def test_every_stage_lists_the_code_it_imports() -> None:
    assert uncovered(_stages()) == {}
    assert len(expand(_stages())) == 37


def test_no_stage_lists_a_module_it_does_not_import() -> None:
    assert unneeded(_stages()) == {}  # such a dep would re-run the stage for nothing
    stages = copy.deepcopy(_stages())
    stages["split"]["deps"].append("stages/pipeline/train.py")
    assert unneeded(stages) == {"split": ["stages/pipeline/train.py"]}


def test_the_check_fails_when_a_dep_is_removed() -> None:
    stages = copy.deepcopy(_stages())
    stages["evaluate"]["deps"].remove("stages/core/perf.py")  # imported at the top of evaluate
    stages["report"]["deps"].remove("stages/cli.py")  # imported inside report.main only
    stages["train_motion"]["deps"].remove("stages/models")
    got = uncovered(stages)
    assert sorted(got) == sorted(["report", *(f"evaluate@{m}" for m in
                                              stages["evaluate"]["matrix"]["model"]),
                                  *(f"train_motion@{m}" for m in
                                    stages["train_motion"]["matrix"]["model"])])
    assert got["evaluate@gru"] == ["stages/core/perf.py"]
    assert got["report"] == ["stages/cli.py"]
    assert {"stages/models/loop.py", "stages/models/rnn.py", "stages/models/motion.py"} <= set(
        got["train_motion@lstm"])
    assert all(f.startswith("stages/models/") for f in got["train_motion@lstm"])


def test_commands_resolve_to_the_modules_they_run() -> None:
    st = expand(_stages())
    assert cmd_modules(st["glove"]["cmd"]) == ["stages.per_recording", "stages.pipeline.glove"]
    assert cmd_modules(st["sample"]["cmd"]) == ["stages.cli", "stages.pipeline.sample"]
    assert cmd_modules(st["evaluate@gru"]["cmd"]) == ["stages.pipeline.evaluate"]
    assert cmd_modules(st["report"]["cmd"]) == ["stages.pipeline.report"]
    assert cmd_modules("echo hi") == []


def test_closure_follows_function_level_relative_and_from_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "stages"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "import os\n\ndef f():\n    from stages.b import thing\n    return thing\n",
        "b.py": "from . import c\nfrom .sub import d\nthing = 1\n",
        "c.py": "import stages.sub.e\n",
        "sub/__init__.py": "",
        "sub/d.py": "from ..c import x\n",
        "sub/e.py": "",
        "unused.py": "",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    got = [p.as_posix() for p in closure(["stages.a"], tmp_path)]
    assert got == ["stages/__init__.py", "stages/a.py", "stages/b.py", "stages/c.py",
                   "stages/sub/__init__.py", "stages/sub/d.py", "stages/sub/e.py"]
    stage = {"s": {"cmd": "python -m stages.a --x 1", "deps": ["stages/a.py", "stages/b.py"]}}
    assert uncovered(stage, tmp_path) == {"s": ["stages/c.py", "stages/sub/d.py"]}  # e.py empty
    (pkg / "sub" / "__init__.py").write_text("X = 1\n")  # a package's code counts once it has any
    assert uncovered(stage, tmp_path)["s"] == ["stages/c.py", "stages/sub/__init__.py",
                                               "stages/sub/d.py"]
    stage["s"]["deps"].append("stages/sub/")
    assert uncovered(stage, tmp_path) == {"s": ["stages/c.py"]}


def test_code_version_covers_the_import_closure(tmp_path: Path) -> None:
    """Editing a file the command imports, but the old --code list missed, changes the digest."""
    reached = {p.as_posix() for p in closure(["stages.per_recording", "stages.pipeline.glove"])}
    assert {"stages/cli.py", "stages/pipeline/glove.py", "stages/kinematics/rokoko.py",
            "stages/per_recording.py"} <= reached
    assert "stages/pipeline/head_pose.py" not in reached
    shutil.copytree(ROOT / "stages", tmp_path / "stages",
                    ignore=shutil.ignore_patterns("__pycache__"))
    probe = ("from stages.per_recording import code_version; "
             "print(code_version('glove'), code_version('head-pose'))")

    def versions() -> list[str]:
        res = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True,
                             text=True, check=True)
        return res.stdout.split()

    before = versions()
    assert before[0] == code_version("glove")  # paths relative to the root: any folder, same
    with (tmp_path / "stages" / "cli.py").open("a") as f:
        f.write("\n# edited\n")
    after = versions()
    assert after[0] != before[0] and after[1] != before[1]
    with (tmp_path / "stages" / "pipeline" / "head_pose.py").open("a") as f:
        f.write("\n# edited\n")
    again = versions()
    assert again[0] == after[0] and again[1] != after[1]  # glove does not import head_pose
    assert code_version("glove", ["stages/sim"]) != code_version("glove")
