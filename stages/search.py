"""Random hyperparameter search (report 5.1.1) as DVC experiments: one queued `dvc exp run` a trial.

    python -m stages.search --model gru              # print the 20 trials' commands
    python -m stages.search --model gru --queue      # queue them (dvc exp run --queue ...)
    dvc exp run --run-all                            # run the queue
    dvc exp show --only-changed --sort-order asc \
        --sort-by reports/metrics/gru.json:protocols.seed.settings.poses1-5.val_l1_best

The report picks the configuration with the lowest validation error; every trial's metrics hold
the best validation L1 per setting (val_l1_best) beside the test MAE.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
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


def trial_commands(model: str, trials: int, seed: int) -> list[list[str]]:
    """Return one `dvc exp run --queue` command per trial, seeded and in order."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        cfg = sample_trial(model, rng)
        sets = [f"train.models.{model}.{k}={float(f'{v:.3g}') if isinstance(v, float) else v}"
                for k, v in cfg.items()]
        cmd = ["dvc", "exp", "run", "--queue", "-n", f"search-{model}-{i:02d}"]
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
    parser.add_argument("--queue", action="store_true", help="run the dvc commands")
    args = parser.parse_args(argv)
    for cmd in trial_commands(args.model, args.trials, args.seed):
        print(shlex.join(cmd))
        if args.queue:
            res = subprocess.run(cmd, check=False)
            if res.returncode:
                print(f"error: {shlex.join(cmd)} exited {res.returncode}", file=sys.stderr)
                return res.returncode
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
