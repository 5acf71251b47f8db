"""Random hyperparameter search (report 5.1.1) as DVC experiments: one queued `dvc exp run` a trial.

    python -m stages.tools.search --model gru              # print the 20 trials' commands
    python -m stages.tools.search --model gru --queue      # queue them (dvc exp run --queue ...)
    dvc queue start -j 2                             # run the queue, two trials at a time
    dvc queue status                                 # until no trial is Queued or Running
    dvc exp show --csv                               # each trial's params and metrics (README)
    python -m stages.tools.search --model gru --collect  # reports/search/gru.json (the report)
    dvc queue stop

Each trial runs `dvc repro evaluate@MODEL` in a copy of the last commit with the trial's params
(and the ignored COPY_PATHS copied in): commit dvc.lock first (with its outputs in the DVC
cache), so only training and evaluation run. Trial names are search-MODEL-NN: queue a second
search under new names with --seed/--prefix. The best trial is the one with the lowest
validation L1 on SELECT's setting; every trial's metrics hold the best validation L1 per setting
(val_l1_best) beside the test MAE, and --collect keeps both, without revisions or times."""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.errors import ReachcastError
from stages.core.schema import write_json

LINEAR = ("var", "stable_var")
# git-ignored deps of the sample and head_pose stages (`make assets`): a trial's temporary copy of
# the commit lacks them, so DVC would see those stages changed and re-run the pipeline from sample
COPY_PATHS = (".assets",)
METRICS = "reports/metrics/{model}.json"  # evaluate's metrics file, as dvc.yaml names it
SELECT = ("seed", "poses1-5")  # the trial with the lowest validation L1 trained on every pose wins
RECURRENT = ("gru", "lstm")


def sample_trial(model: str, rng: np.random.Generator) -> dict[str, Any]:
    """Draw one configuration from the report's search space (5.1.1) for `model`."""
    if model in LINEAR:
        return {"lag": int(rng.integers(1, 11)), "lr": float(rng.uniform(0.0001, 0.1))}
    if model in RECURRENT:
        return {"hidden": int(rng.choice([16, 32, 48])), "layers": int(rng.choice([1, 2, 3])),
                "lr": float(rng.uniform(0.00001, 0.001)), "dropout": float(rng.uniform(0.0, 0.3))}
    raise ReachcastError(f"no search space for model '{model}'; choose one of "
                         f"{', '.join(LINEAR + RECURRENT)}")


def trial_sets(model: str, trials: int, seed: int,
               prefix: str = "search") -> list[tuple[str, dict[str, Any]]]:
    """Return (name, {param: value as queued}) per trial, seeded and in order."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        cfg = sample_trial(model, rng)
        sets = {k: float(f"{v:.3g}") if isinstance(v, float) else v for k, v in cfg.items()}
        out.append((f"{prefix}-{model}-{i:02d}", sets))
    return out


def trial_commands(model: str, trials: int, seed: int,
                   prefix: str = "search") -> list[list[str]]:
    """Return one `dvc exp run --queue` command per trial, seeded and in order."""
    out = []
    for name, sets in trial_sets(model, trials, seed, prefix):
        cmd = ["dvc", "exp", "run", "--queue", "-n", name]
        for path in COPY_PATHS:
            cmd += ["-C", path]
        for k, v in sets.items():
            cmd += ["-S", f"train.models.{model}.{k}={v}"]
        out.append([*cmd, f"evaluate@{model}"])
    return out


def _revs(shown: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Return (the baseline commit, {experiment name: its entry}) of `dvc exp show --json`.

    An entry's `state` is its queue task's (queued, running, failed, success), or done for an
    experiment the queue has finished with.
    """
    base: dict[str, Any] = {}
    exps: dict[str, dict[str, Any]] = {}
    for entry in shown:
        if entry.get("rev") != "workspace" and not base:
            base = entry
        for exp in entry.get("experiments") or []:
            state = (exp.get("executor") or {}).get("state") or "done"
            for rev in exp.get("revs") or []:
                if rev.get("name"):
                    exps[rev["name"]] = {**rev, "state": "done" if state == "success" else state}
    return base, exps


def _settings(entry: dict[str, Any], model: str) -> dict[str, dict[str, Any]]:
    """Return {setting: {val_l1_best, mae_deg}} of the model's metrics in one exp show entry."""
    data = (entry.get("data") or {}).get("metrics", {}).get(METRICS.format(model=model), {})
    settings = (data.get("data") or {}).get("protocols", {}).get(SELECT[0], {}).get("settings")
    return {s: {k: v[k] for k in ("val_l1_best", "mae_deg") if k in v}
            for s, v in sorted((settings or {}).items())}


def _params(entry: dict[str, Any], model: str) -> dict[str, Any]:
    params = (entry.get("data") or {}).get("params", {}).get("params.yaml", {}).get("data", {})
    return dict(params.get("train", {}).get("models", {}).get(model, {}))


def collect(shown: list[dict[str, Any]], model: str, trials: int, seed: int,
            prefix: str = "search") -> dict[str, Any]:
    """Summarise the search's trials from `dvc exp show --json` (no revs, no times: same bytes).

    Each trial: its params, its state (done; queued, running or failed in the queue; missing
    from exp show; no metrics) and, once done, per setting the best validation L1 and the test
    MAE per horizon; `best` is the done trial
    with the lowest validation L1 on SELECT's setting. A trial whose params differ from the
    ones this seed queues is an error: it belongs to another search.
    """
    base, exps = _revs(shown)
    out: list[dict[str, Any]] = []
    queued = trial_sets(model, trials, seed, prefix)
    for name, sets in queued:
        entry = exps.get(name)
        params = _params(entry, model) if entry else {}
        wrong = {k: v for k, v in sets.items() if k in params and params[k] != v}
        if wrong:
            raise ReachcastError(f"experiment {name} has {model} params {params}, not the "
                                 f"{sets} of --seed {seed}: another search, name it with --prefix")
        settings = _settings(entry, model) if entry else {}
        state = entry["state"] if entry else "missing"
        if state == "done" and "val_l1_best" not in settings.get(SELECT[1], {}):
            state = "no metrics"
        out.append({"name": name, "searched": sets, "params": params, "state": state,
                    "settings": settings if state == "done" else {}})
    done_trials = [t for t in out if t["state"] == "done"]
    if not done_trials:
        raise ReachcastError(f"no {prefix}-{model}-NN experiment with metrics in `dvc exp show`: "
                             "queue the trials (--queue) and run them (`dvc queue start`) first")
    best = min(done_trials, key=lambda t: (t["settings"][SELECT[1]]["val_l1_best"], t["name"]))
    return {"model": model, "seed": seed, "prefix": prefix, "searched": list(queued[0][1]),
            "selection": {"protocol": SELECT[0], "setting": SELECT[1], "metric": "val_l1_best"},
            "baseline": {"params": _params(base, model), "settings": _settings(base, model)},
            "trials": out, "best": best["name"]}


def exp_show(model: str) -> list[dict[str, Any]]:
    """Return `dvc exp show --json` of the repository in the current directory."""
    try:
        res = subprocess.run([dvc_executable(), "exp", "show", "--json", "--no-fetch"],
                             capture_output=True, text=True, check=False)
    except OSError as err:
        raise ReachcastError(f"cannot run dvc ({err})") from err
    if res.returncode:
        raise ReachcastError(f"dvc exp show exited {res.returncode}: "
                             f"{(res.stderr.strip().splitlines() or [''])[-1]}")
    try:
        return list(json.loads(res.stdout))
    except json.JSONDecodeError as err:
        raise ReachcastError(f"dvc exp show --json gave no JSON ({err})") from err


def queue(cmds: list[list[str]], run: bool) -> int:
    """Print each trial's command; with `run`, queue it, stopping at the first that fails."""
    for cmd in cmds:
        print(shlex.join(cmd))
        if run:
            try:
                res = subprocess.run([dvc_executable(), *cmd[1:]], check=False)
            except OSError as err:
                raise ReachcastError(f"cannot run dvc ({err})") from err
            if res.returncode:
                print(f"error: {shlex.join(cmd)} exited {res.returncode}", file=sys.stderr)
                return res.returncode
    if run:
        print("queued; run them with `dvc queue start -j 2`, then `dvc exp show`", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Print, queue or collect the trials."""
    from stages.cli import guarded

    parser = argparse.ArgumentParser(prog="python -m stages.tools.search", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, choices=LINEAR + RECURRENT)
    parser.add_argument("--trials", type=int, default=20, help="report 5.1: 20 trials per model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prefix", default="search", help="trial names: PREFIX-MODEL-NN")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--queue", action="store_true", help="run the dvc commands")
    what.add_argument("--collect", action="store_true",
                      help="write the trials' params and metrics from `dvc exp show` to -o")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="--collect's file (default reports/search/MODEL.json)")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be at least 1")

    def go() -> int:
        if not args.collect:
            return queue(trial_commands(args.model, args.trials, args.seed, args.prefix),
                         args.queue)
        res = collect(exp_show(args.model), args.model, args.trials, args.seed, args.prefix)
        out = args.output or Path("reports/search") / f"{args.model}.json"
        write_json(res, out)
        done = sum(t["state"] == "done" for t in res["trials"])
        print(f"search: wrote {out} ({done} of {args.trials} trials done, best {res['best']})",
              file=sys.stderr)
        return 0

    return guarded(go)


def dvc_executable() -> str:
    """Return the dvc beside this Python (the project's venv), else the one on PATH."""
    here = Path(sys.executable).parent / "dvc"
    return str(here) if here.exists() else "dvc"


if __name__ == "__main__":
    raise SystemExit(main())
