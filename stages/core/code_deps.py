"""The project code a stage runs: the `stages.*` import closure of its module, read with `ast`.

Every `import stages...` and `from stages... import ...` anywhere in a module counts (top level or
inside a function; relative imports too), and a module's packages count with it (their
`__init__.py` runs on import). Used by tests/core/test_code_deps.py to check that each dvc.yaml
stage lists all of it in `deps`, and by stages/per_recording.py for the code digest in each
output's stamp.
"""

from __future__ import annotations

import ast
import shlex
from collections.abc import Iterable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]  # the repository: stages/ lives here
PACKAGE = "stages"
# modules whose first positional argument names a command of stages.cli.COMMANDS
DISPATCHERS = ("stages.cli", "stages.per_recording")


def module_file(name: str, root: Path = ROOT) -> Path | None:
    """Return the file of module `name` under root (module.py or package/__init__.py), or None."""
    base = root.joinpath(*name.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def _module_name(f: Path, root: Path) -> str:
    parts = list(f.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(f: Path, root: Path = ROOT) -> set[str]:
    """Return the names of the `stages.*` modules file f imports anywhere (candidates included)."""
    name = _module_name(f, root)
    package = name if f.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(f.read_bytes(), filename=str(f))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                up = package.split(".")
                base = ".".join(up[: len(up) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # `from pkg import submodule`
    return {m for m in out if m == PACKAGE or m.startswith(f"{PACKAGE}.")}


def closure(modules: Iterable[str], root: Path = ROOT) -> list[Path]:
    """Return every project file the modules reach through imports, relative to root, sorted."""
    seen: set[Path] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a and a.b first
            f = module_file(".".join(parts[:i]), root)
            if f is None or f in seen:
                continue
            seen.add(f)
            todo += sorted(imported(f, root))
    return sorted(f.relative_to(root) for f in seen)


def cmd_modules(cmd: str) -> list[str]:
    """Return the modules a dvc.yaml `cmd` runs: `python -m MOD`, and a dispatcher's command."""
    from stages.cli import COMMANDS

    words = shlex.split(cmd)
    if "-m" not in words or words.index("-m") + 1 >= len(words):
        return []
    i = words.index("-m")
    mod, rest = words[i + 1], words[i + 2 :]
    if mod in DISPATCHERS and rest and rest[0] in COMMANDS:
        return [mod, COMMANDS[rest[0]]]
    return [mod]


def expand(stages: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Return dvc.yaml `stages` with each matrix stage expanded to NAME@VALUE entries."""
    out: dict[str, dict[str, Any]] = {}
    for name, st in stages.items():
        if "matrix" not in st:
            out[name] = st
            continue
        ((key, values),) = st["matrix"].items()
        for v in values:
            out[f"{name}@{v}"] = _subst({k: w for k, w in st.items() if k != "matrix"},
                                        f"${{item.{key}}}", str(v))
    return out


def _subst(node: Any, old: str, new: str) -> Any:
    if isinstance(node, str):
        return node.replace(old, new)
    if isinstance(node, list):
        return [_subst(v, old, new) for v in node]
    if isinstance(node, dict):
        return {_subst(k, old, new): _subst(v, old, new) for k, v in node.items()}
    return node


def _dep_paths(deps: list[Any]) -> list[str]:
    return [Path(str(next(iter(d)) if isinstance(d, dict) else d)).as_posix().rstrip("/")
            for d in deps]


def uncovered(stages: dict[str, Any], root: Path = ROOT) -> dict[str, list[str]]:
    """Return {stage: [reached files under no dep]} for every stage with such files.

    Only files with content count: an empty package `__init__.py` need not be listed.
    """
    out: dict[str, list[str]] = {}
    for name, st in expand(stages).items():
        deps = _dep_paths(st.get("deps") or [])
        # an empty __init__.py holds no code (and DVC warns about an empty dep): it may stay out
        files = [f for f in closure(cmd_modules(str(st.get("cmd", ""))), root)
                 if (root / f).stat().st_size > 0]
        missing = [f.as_posix() for f in files
                   if not any(f.as_posix() == d or f.as_posix().startswith(f"{d}/") for d in deps)]
        if missing:
            out[name] = missing
    return out


def unneeded(stages: dict[str, Any], root: Path = ROOT) -> dict[str, list[str]]:
    """Return {stage: [listed .py deps its code never imports]}: each one re-runs it for nothing.

    Only single Python files count; a folder dep (stages/models) may hold modules not reached.
    """
    out: dict[str, list[str]] = {}
    for name, st in expand(stages).items():
        reached = {f.as_posix() for f in closure(cmd_modules(str(st.get("cmd", ""))), root)}
        extra = [d for d in _dep_paths(st.get("deps") or [])
                 if d.startswith("stages/") and d.endswith(".py") and d not in reached]
        if extra:
            out[name] = extra
    return out
