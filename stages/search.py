"""Random hyperparameter search (report 5.1.1) as DVC experiments: one queued `dvc exp run` a trial.

    python -m stages.search --model gru              # print the 20 trials' commands
    python -m stages.search --model gru --queue      # queue them (dvc exp run --queue ...)
    dvc queue start -j 2                             # run the queue, two trials at a time
    dvc queue status                                 # until no trial is Queued or Running
    dvc exp show --only-changed --sort-order asc \
        --sort-by reports/metrics/gru.json:protocols.seed.settings.poses1-5.val_l1_best
    dvc queue stop

Each trial runs `dvc repro evaluate@MODEL` in a copy of the last commit with the trial's params:
commit dvc.lock first (with its outputs in the DVC cache), so only training and evaluation run.
Trial names are search-MODEL-NN: queue a second search under new names with --seed/--prefix.
The report picks the configuration with the lowest validation error; every trial's metrics hold
the best validation L1 per setting (val_l1_best) beside the test MAE.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.errors import ReachcastError

LINEAR = ("var", "stable_var")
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


def trial_commands(model: str, trials: int, seed: int,
                   prefix: str = "search") -> list[list[str]]:
    """Return one `dvc exp run --queue` command per trial, seeded and in order."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        cfg = sample_trial(model, rng)
        sets = [f"train.models.{model}.{k}={float(f'{v:.3g}') if isinstance(v, float) else v}"
                for k, v in cfg.items()]
        cmd = ["dvc", "exp", "run", "--queue", "-n", f"{prefix}-{model}-{i:02d}"]
        for s in sets:
            cmd += ["-S", s]
        out.append([*cmd, f"evaluate@{model}"])
    return out


def main(argv: list[str] | None = None) -> int:
    """Print or queue the trials."""
    parser = argparse.ArgumentParser(prog="python -m stages.search", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, choices=LINEAR + RECURRENT)
    parser.add_argument("--trials", type=int, default=20, help="report 5.1: 20 trials per model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prefix", default="search", help="trial names: PREFIX-MODEL-NN")
    parser.add_argument("--queue", action="store_true", help="run the dvc commands")
    args = parser.parse_args(argv)
    for cmd in trial_commands(args.model, args.trials, args.seed, args.prefix):
        print(shlex.join(cmd))
        if args.queue:
            try:
                res = subprocess.run([dvc_executable(), *cmd[1:]], check=False)
            except OSError as err:
                print(f"error: cannot run dvc ({err})", file=sys.stderr)
                return 1
            if res.returncode:
                print(f"error: {shlex.join(cmd)} exited {res.returncode}", file=sys.stderr)
                return res.returncode
    if args.queue:
        print("queued; run them with `dvc queue start -j 2`, then `dvc exp show`", file=sys.stderr)
    return 0


def dvc_executable() -> str:
    """Return the dvc beside this Python (the project's venv), else the one on PATH."""
    here = Path(sys.executable).parent / "dvc"
    return str(here) if here.exists() else "dvc"


if __name__ == "__main__":
    raise SystemExit(main())
