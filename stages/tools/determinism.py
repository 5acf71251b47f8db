"""`make determinism`: run the whole pipeline twice from scratch and compare every output's bytes.

Full variant (`python -m stages.tools.determinism [TARGET ...]`, for a person): in this
repository, on params.yaml as it is. Persisted per-recording outputs (and their stamps) are deleted
before each run, so the second run recomputes everything instead of skipping up-to-date recordings.

Small variant (`python -m stages.tools.determinism --small`, what `make test` runs): two
copies of the working tree in two temporary folders, each made a fresh git repository, with
params.yaml overridden by SMALL (and `--override FILE`, a YAML mapping merged on top). Each run
starts with no outputs, no dvc.lock and no DVC cache; afterwards every stage's dvc.lock entry and
every output file are compared.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from stages import cpu

PERSISTED = ("data/interim", "data/features")
# A sample small enough for two complete runs in a few minutes on 2 cores: 2 participants, 6
# trials, 2 poses x 2 repetitions; a few epochs per model, one training process, few bootstrap
# draws (timings stay on, so the check also shows they reach no versioned output).
SMALL: dict[str, Any] = {
    "sample": {"participants": 2, "trials": 6, "poses": 2, "repetitions": 2},
    "split": {"motion_poses": [1, 2]},
    "train": {"reach": {"workers": 1}, "motion": {"workers": 1}, "models": {
        **{m: {"epochs": 10} for m in ("gaze_mlp", "traj_mlp", "fusion_mlp", "fusion_mlp_oof")},
        **{m: {"epochs": 3} for m in ("var", "stable_var", "gru", "lstm", "transformer")},
    }},
    "evaluate": {"bootstrap": 50, "latency_repeats": 50},
}
# Merged only where params.yaml has the key: the clean sample keeps every reach of so few trials
# (the lab preset drops about half of them, and a fold with no reach cannot be trained).
SMALL_WHERE_PRESENT: dict[str, Any] = {"sample": {"preset": "clean"}}
# Untracked inputs the pipeline needs besides the working tree (fetched by `make setup`).
EXTRA_INPUTS = (".assets",)


def outputs(lock: Path = Path("dvc.lock")) -> list[Path]:
    """Return every output path named in dvc.lock (files and folders), relative to its folder."""
    data = yaml.safe_load(lock.read_text())
    paths = {Path(o["path"]) for st in data["stages"].values() for o in st.get("outs", [])}
    return sorted(paths)


def digests(paths: list[Path], root: Path = Path(".")) -> dict[str, str]:
    """Return {file: sha256} for every file under the given paths (relative to root)."""
    out: dict[str, str] = {}
    for rel in paths:
        p = root / rel
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
        for f in files:
            out[f.relative_to(root).as_posix()] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def lock_outs(lock: Path) -> dict[str, list[tuple[str, str]]]:
    """Return {stage: [(out path, hash)]} from a dvc.lock."""
    data = yaml.safe_load(lock.read_text()) or {}
    return {name: sorted((o["path"], str(o.get("md5") or o.get("hash")))
                         for o in st.get("outs", []))
            for name, st in (data.get("stages") or {}).items()}


def compare(first: dict[str, str], second: dict[str, str]) -> list[str]:
    """Return the keys whose values differ (or that only one side has), sorted."""
    return sorted(k for k in first.keys() | second.keys() if first.get(k) != second.get(k))


def run_once(targets: list[str]) -> dict[str, str]:
    """Clear persisted outputs, run `dvc repro --force`, and hash what it wrote."""
    for d in PERSISTED:
        shutil.rmtree(d, ignore_errors=True)
    subprocess.run(["dvc", "repro", "--force", *targets], check=True)
    return digests(outputs())


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Return base with over merged in, mapping by mapping."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def merge_existing(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Return base with those keys of over merged in that base already has."""
    out = dict(base)
    for k, v in over.items():
        if k in out:
            out[k] = merge_existing(out[k], v) if isinstance(v, dict) and isinstance(
                out[k], dict) else v
    return out


def _env(work: Path) -> dict[str, str]:
    """Environment for DVC in `work`: this interpreter's `python`, caches inside `work`.

    It is the machine's environment, without the CPU pins this process added: each process of
    the run must pin itself as it imports stages (that is part of what the check checks).
    """
    env = dict(cpu.machine_env(), DVC_NO_ANALYTICS="1",
               DVC_SITE_CACHE_DIR=str(work / ".dvc/site-cache"))
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _git(work: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=determinism", "-c", "user.email=determinism@localhost",
                    *args], cwd=work, check=True, capture_output=True)


def make_copy(src: Path, work: Path, override: dict[str, Any]) -> None:
    """Copy src's working tree (tracked and unignored files) to `work` as a fresh git repo."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            cwd=src, check=True, capture_output=True).stdout.decode()
    for rel in sorted(set(filter(None, listed.split("\0")))):
        f = src / rel
        if f.is_file() and not f.is_symlink():
            (work / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, work / rel)
    for rel in EXTRA_INPUTS:
        if (src / rel).is_dir():
            shutil.copytree(src / rel, work / rel, symlinks=False)
    params = yaml.safe_load((work / "params.yaml").read_text())
    params = merge(merge_existing(params, SMALL_WHERE_PRESENT), override)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    _git(work, "init", "-q")
    _git(work, "add", "-A")
    _git(work, "commit", "-qm", "determinism copy")


def declared_outputs(dvc_yaml: Path) -> list[str]:
    """Return every `outs` and `metrics` path of dvc.yaml, matrix stages expanded."""
    from stages.core.code_deps import expand

    stages = expand(yaml.safe_load(dvc_yaml.read_text())["stages"])
    paths = {str(next(iter(o)) if isinstance(o, dict) else o)
             for st in stages.values() for key in ("outs", "metrics", "plots")
             for o in st.get(key) or []}
    return sorted(p for p in paths if "${" not in p)


def clear(work: Path) -> None:
    """Delete every pipeline output, dvc.lock and the DVC cache, so the next run starts afresh."""
    for rel in [*declared_outputs(work / "dvc.yaml"), "reports/perf", "dvc.lock", ".dvc/cache",
                ".dvc/tmp", ".dvc/site-cache"]:
        p = work / rel
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def capped_env() -> dict[str, str]:
    """Return an environment standing for an AVX2-only machine: reachcast's pins off, and every
    CPU-dispatching library capped at AVX2 through its own switch (OPENBLAS_CORETYPE as set)."""
    env = {k: v for k, v in cpu.pin_env().items() if k != "OPENBLAS_CORETYPE"}
    return {**env, cpu.SWITCH: "0"}


def levels(env: dict[str, str]) -> dict[str, str]:
    """Return what each CPU-dispatching library runs at in a fresh process with `env` added."""
    code = ("import stages, numpy, cv2, torch, pyarrow, json; from stages.cpu import loaded_levels;"
            " print(json.dumps(loaded_levels()))")
    out = subprocess.run([sys.executable, "-c", code], env={**cpu.machine_env(), **env}, check=True,
                         capture_output=True, text=True).stdout
    return dict(json.loads(out))


def _start(work: Path, log: Path, extra: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Clear `work` and start `dvc repro` of the whole pipeline there, output to `log`."""
    clear(work)
    with log.open("wb") as f:
        return subprocess.Popen([sys.executable, "-m", "dvc", "repro"], cwd=work,
                                env={**_env(work), **(extra or {})}, stdout=f,
                                stderr=subprocess.STDOUT)


def _finish(proc: subprocess.Popen[bytes], work: Path, log: Path, t0: float
            ) -> tuple[dict[str, str], dict[str, list[tuple[str, str]]], float]:
    """Wait for a run; return its file digests, dvc.lock outs and seconds (raise if it failed)."""
    proc.wait()
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-30:])
        raise RuntimeError(f"dvc repro failed in {work} (log {log}):\n{tail}")
    lock = work / "dvc.lock"
    return digests(outputs(lock), work), lock_outs(lock), seconds


def small(src: Path, override: dict[str, Any], keep: Path | None = None,
          serial: bool = False, capped: bool = False) -> dict[str, Any]:
    """Run the small variant: two copies of src, each run from scratch; return the comparison.

    The copies live in two folders (so an output that names its folder shows up as a difference,
    as in two colleagues' clones) and run at the same time unless `serial`. With `capped` the
    first runs as this machine dispatches (reachcast's own pins only) and the second in
    capped_env(), standing for an AVX2-only machine.
    """
    envs: list[dict[str, str]] = [{}, capped_env() if capped else {}]
    tmp = Path(tempfile.mkdtemp(prefix="reachcast-determinism-")) if keep is None else keep
    runs = []
    try:
        works = [tmp / "a" / "work", tmp / "b" / "clone"]
        for work in works:
            work.mkdir(parents=True)
            make_copy(src, work, merge(SMALL, override))
        procs: list[tuple[subprocess.Popen[bytes], Path, Path, float]] = []
        for work, extra in zip(works, envs, strict=True):
            log = work.parent / "repro.log"
            procs.append((_start(work, log, extra), work, log, time.perf_counter()))
            if serial:
                runs.append(_finish(*procs.pop()))
        runs += [_finish(*p) for p in procs]
    finally:
        if keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    (files1, lock1, s1), (files2, lock2, s2) = runs
    return {"stages": len(lock1 | lock2), "stages_differ": compare(
                {k: json.dumps(v) for k, v in lock1.items()},
                {k: json.dumps(v) for k, v in lock2.items()}),
            "files": len(files1), "files_differ": compare(files1, files2),
            "run_seconds": [round(s1, 1), round(s2, 1)], "serial": serial,
            "capped": capped, "levels": [levels(e) for e in envs] if capped else []}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Compare two complete runs; exit 1 and list the stages and files that differ."""
    ap = argparse.ArgumentParser(prog="python -m stages.tools.determinism", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("targets", nargs="*", help="full variant: dvc repro targets (default all)")
    ap.add_argument("--small", action="store_true", help="small sample, in a temporary copy")
    ap.add_argument("--override", type=Path, help="--small: YAML merged over params.yaml and SMALL")
    ap.add_argument("--keep", type=Path, help="--small: work in this new folder and keep it")
    ap.add_argument("--json", type=Path, help="--small: also write the result here")
    ap.add_argument("--serial", action="store_true", help="--small: one run after the other")
    ap.add_argument("--capped", action="store_true",
                    help="--small: the second run with every library capped at AVX2 by its own "
                         "switch and reachcast's pins off (an AVX2-only machine, on this one)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.small:
        first = run_once(args.targets)
        second = run_once(args.targets)
        differ = compare(first, second)
        if differ:
            print(f"error: {len(differ)} of {len(first)} output files differ between runs:")
            for k in differ[:50]:
                print(f"  {k}")
            return 1
        print(f"determinism: {len(first)} output files byte-identical across two full runs")
        return 0
    override = yaml.safe_load(args.override.read_text()) if args.override else {}
    res = small(Path.cwd(), override or {}, args.keep, args.serial, args.capped)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    print(f"determinism --small: {len(res['stages_differ'])} of {res['stages']} stages and "
          f"{len(res['files_differ'])} of {res['files']} output files differ; runs took "
          f"{res['run_seconds'][0]} s and {res['run_seconds'][1]} s")
    if args.capped:
        print(f"  CPU levels: first run {res['levels'][0]}, capped run {res['levels'][1]}")
    for k in res["stages_differ"] + res["files_differ"][:50]:
        print(f"  {k}")
    return 1 if res["stages_differ"] or res["files_differ"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
