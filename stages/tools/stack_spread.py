"""How far a forecaster's metrics move from float rounding alone: train it in several stackings.

`python -m stages.tools.stack_spread --model gru` trains the model's settings as params.yaml
says (the default stacks), each setting alone, and all settings in one stack, on the same data
with the same seeds, evaluates each, and prints (and with -o writes) the mean over settings and
horizons of each metric. A member's weights do not depend on its stack beyond rounding (the
padding changes the inner length of a batched product), and hundreds of Adam steps amplify the
rounding, so the spread is the model's run-to-run tolerance: a change that only regroups or
reorders arithmetic should land inside it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from stages.core.params import load_section
from stages.core.schema import read_json
from stages.models import motion as M
from stages.models.registry import spec
from stages.pipeline.evaluate import EvalParams, evaluate_model
from stages.pipeline.train import load_train_params, train_model

METRICS = ("mae_deg", "fingertip_mm")


def _means(metrics: dict[str, Any], protocol: str) -> dict[str, float]:
    settings = metrics["protocols"][protocol]["settings"]
    return {k: statistics.mean(statistics.mean(s[k].values()) for s in settings.values())
            for k in METRICS if all(k in s for s in settings.values())}


def spread(model: str, params: Path, datasets: Path, protocol: str = "seed") -> dict[str, Any]:
    """Train and evaluate `model` per stacking; return each one's means and the range."""
    s = spec(model)
    if s.problem != "motion" or not s.torch:
        raise SystemExit(f"error: {model} is not a trained forecaster")
    tp = load_train_params(params)
    ep = load_section(EvalParams, "evaluate", params)
    n = len(M.settings(read_json(datasets / "splits.json"), tp.motion.protocols))
    out: dict[str, Any] = {"model": model, "protocol": protocol, "stackings": {}}
    for label, group in (("default", 0), ("alone", 1), ("one stack", n)):
        with tempfile.TemporaryDirectory(prefix="stack-spread-") as tmp:
            work = Path(tmp)
            train_model(model, tp, datasets, work / "models", str(params), group=group)
            evaluate_model(model, ep, datasets, work / "models", work, work / "plots")
            got = _means(read_json(work / f"{model}.json"), protocol)
        out["stackings"][label] = got
        print(f"stack_spread {model} {label}: " +
              ", ".join(f"{k} {v:.4f}" for k, v in got.items()), file=sys.stderr, flush=True)
    for k in METRICS:
        vals = [s[k] for s in out["stackings"].values() if k in s]
        if vals:
            lo, hi = min(vals), max(vals)
            out[k] = {"min": lo, "max": hi, "range_pct": 100.0 * (hi - lo) / lo if lo else None}
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point: print the JSON summary (and write it with -o)."""
    ap = argparse.ArgumentParser(prog="python -m stages.tools.stack_spread", description=__doc__)
    ap.add_argument("--model", required=True, help="a trained forecaster: var, stable_var, gru, "
                    "lstm, transformer")  # fmt: skip
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--datasets", type=Path, default=Path("data/datasets"))
    ap.add_argument("-o", "--output", type=Path, default=None, help="JSON file to write")
    args = ap.parse_args(argv)
    res = spread(args.model, args.params, args.datasets)
    text = json.dumps(res, indent=2, sort_keys=True)
    if args.output is not None:
        args.output.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
