"""Hand-motion forecasting: sequences per repetition, pose settings trained as stacks, roll-outs."""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from stages.core.errors import ReachcastError
from stages.core.parallel import parallel_map
from stages.core.params import at_least, param
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.models.forecast import Forecaster, next_step_l1, pad_sequences, rollout
from stages.models.loop import FitSpec, History, fit, setup_torch
from stages.models.stacked import fit_stacked, member_history
from stages.models.stacked_forecast import StackedForecaster

JOINTS: tuple[str, ...] = SHADOW_JOINTS  # the 24 Shadow joints, report Table 2 order
# Members per stack where a stack saves nothing (stages/bench/training.py measures it): the
# LSTM's stack of one runs torch's fused LSTM (oneDNN on CPU), whose step for one member costs
# about what the grouped cell's costs per member in a stack of five; the transformer is bound by
# arithmetic, not per-op overhead, so five members cost five times one. A stack also runs every
# member for as many steps as its largest needs, so these train one setting a stack.
GROUP = {"lstm": 1, "transformer": 1}


@dataclass(frozen=True)
class MotionTrainParams:
    """params.yaml train.motion: which split protocols to train (seed: the report's 5 settings)."""

    protocols: tuple[str, ...] = param(("seed",), choices=("seed", "lpo"))
    workers: int = at_least(0, default=2)  # processes the settings are trained in on CPU


@dataclass(frozen=True)
class Setting:
    """One data setting of a protocol: poses 1..k at 60/20/20, or one participant left out."""

    protocol: str
    name: str
    train: list[str]
    val: list[str]
    test: list[str]

    @property
    def tag(self) -> str:
        """Return 'protocol/name', the setting's path under data/models/<model>/."""
        return f"{self.protocol}/{self.name}"


def settings(splits: dict[str, Any], protocols: tuple[str, ...]) -> list[Setting]:
    """Return the motion settings of splits.json for the given protocols, in file order."""
    out = []
    for p in protocols:
        folds = splits.get("motion", {}).get(p)
        if not folds:
            raise ReachcastError(f"splits.json: no motion folds for protocol '{p}'")
        out += [Setting(p, f["name"], f["train"], f.get("val", []), f["test"]) for f in folds]
    for st in out:
        if not st.train:  # a dataset with no usable pose session: nothing to fit
            raise ReachcastError(
                f"splits.json: motion fold {st.protocol}/{st.name} has no training repetitions: "
                "hand_motion.parquet holds none it can use (reports/metrics/motion_dataset.json "
                "says why; check roles.glove and roles.trials)")
    return out


def load_norm(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read hand_motion.norm.json; return mean and std (24,) so that degrees = value*std + mean."""
    try:
        norm = json.loads(Path(path).read_text())
        mean = np.array([float(norm["mean"][j]) for j in JOINTS])
        std = np.array([float(norm["std"][j]) for j in JOINTS])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReachcastError(f"{path}: not a usable normalization file ({err})") from err
    return mean, std


def sequences(df: pl.DataFrame, keys: list[str]) -> list[np.ndarray]:
    """Return the (T, 24) normalized gap-free pieces of the keys '{session}/{pose}/{repetition}'.

    Keys sorted; a repetition that spans glove gaps (its `segment` changes) gives one array per
    piece, so no next-step pair or forecast window crosses a gap (a piece of one step has none
    and is left out). Without a `segment` column, one array per key.
    """
    return [p for k in _by_key(df, keys) for p in _pieces(k)]


def masked_windows(df: pl.DataFrame, keys: list[str], horizon: int, first_origin: int) -> int:
    """Count the forecast windows of the keys that cross a glove gap (left out of scoring)."""
    def windows(n: int) -> int:
        return max(0, n - horizon - first_origin)

    parts = _by_key(df, keys)
    return sum(windows(len(k)) - sum(windows(len(p)) for p in _pieces(k)) for k in parts)


def _pieces(rows: pl.DataFrame) -> list[np.ndarray]:
    x = rows.select(JOINTS).to_numpy().astype(np.float32)
    if "segment" not in rows.columns:
        return [x]
    seg = rows["segment"].to_numpy()
    cuts = np.flatnonzero(np.diff(seg) != 0) + 1
    return [p for p in np.split(x, cuts) if len(p) >= 2]


def _by_key(df: pl.DataFrame, keys: list[str]) -> list[pl.DataFrame]:
    """Return each key's rows in step order, keys sorted; a key without rows is an error."""
    df = df.with_columns(key=pl.col("session") + "/" + pl.col("pose").cast(pl.String) + "/"
                         + pl.col("repetition").cast(pl.String))
    wanted = sorted(set(keys))
    parts = df.filter(pl.col("key").is_in(wanted)).sort("key", "step").partition_by(
        "key", as_dict=True, maintain_order=True)
    missing = [k for k in wanted if (k,) not in parts]
    if missing:
        raise ReachcastError(f"hand_motion.parquet lacks {len(missing)} split key(s), e.g. "
                             f"{missing[0]}")
    return [parts[(k,)] for k in wanted]


def train_forecaster(model: Forecaster, cfg: Any, train: list[np.ndarray], val: list[np.ndarray],
                     *, seed: int, device: torch.device, label: str,
                     progress_s: float = 30.0) -> History:
    """Fit `model` in place: next-step L1 (report eq. 3), Adam, cfg.batch_size sequences a step."""
    x, m = pad_sequences(train)
    x, m = x.to(device), m.to(device)
    model.to(device)

    def loss_fn(mod: torch.nn.Module, idx: torch.Tensor) -> torch.Tensor:
        idx = idx.to(device)
        return next_step_l1(mod, x[idx], m[idx])

    val_fn = None
    if val:
        vx, vm = pad_sequences(val)
        vx, vm = vx.to(device), vm.to(device)
        val_fn = lambda mod: next_step_l1(mod, vx, vm)  # noqa: E731
    spec = FitSpec(cfg.epochs, cfg.lr, cfg.batch_size, cfg.patience)
    hist = fit(model, len(train), loss_fn, spec, seed=seed, val_fn=val_fn, label=label,
               progress_s=progress_s)
    model.cpu()
    return hist


def forecast(model: Forecaster, seqs: list[np.ndarray], horizon: int, first_origin: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Roll `model` out from every origin of every sequence; return preds, truths (n, H, F)."""
    preds, truths = [], []
    for s in seqs:
        p, t = rollout(model, torch.as_tensor(s), horizon, first_origin)
        preds.append(p.double().numpy())
        truths.append(t.double().numpy())
    return np.concatenate(preds), np.concatenate(truths)


def _fit_stack(job: tuple[Any, ...]) -> list[tuple[dict[str, torch.Tensor], History]]:
    """Build every member's forecaster (its own seed) and train them as one stack.

    Runs in a worker process when workers > 1. Member i keeps its own init, shuffling, dropout
    masks, Adam steps and early stop (stacked.fit_stacked), so its weights do not depend on
    which members share its stack.
    """
    from stages.models.registry import build_forecaster, config_dict

    family, cfg, members, device_name, label = job
    if mp.parent_process() is not None:  # a CPU worker process: one thread, deterministic
        setup_torch(1)
    device = torch.device(device_name)
    models = []
    for _, _, seed, _ in members:
        torch.manual_seed(seed)  # the initial weights a single fit of this seed starts from
        models.append(build_forecaster(family, config_dict(cfg), len(JOINTS)))
    seeds = [seed for _, _, seed, _ in members]
    # dropout masks from a generator seeded as loop.fit seeds torch's for a single model
    stack = StackedForecaster(models, seeds).to(device)
    x, m = _pad_members([tr for tr, _, _, _ in members], device)
    n_rows = [len(tr) for tr, _, _, _ in members]
    rows = torch.arange(len(members), device=device)[:, None]

    def loss_fn(idx: torch.Tensor | None, ok: torch.Tensor | None) -> torch.Tensor:
        if idx is None or ok is None:  # one full batch: every member's own rows
            xb, mb, counts = x, m, n_rows
        else:
            idx, ok = idx.to(device), ok.to(device)
            xb, mb = x[rows, idx], m[rows, idx] & ok[..., None]
            counts = ok.sum(dim=1).tolist()
        own = (mb.sum(dim=-1).amax(dim=1) - 1).clamp_min(0).tolist()  # each one's own trim
        stack.drop.set_batch(counts, own)
        return next_step_l1(stack, xb, mb)

    val_fn = None
    if members[0][1]:  # stacks hold members that all have, or all lack, validation data
        vx, vm = _pad_members([va for _, va, _, _ in members], device)
        val_fn = lambda: next_step_l1(stack, vx, vm)  # noqa: E731
    spec = FitSpec(cfg.epochs, cfg.lr, cfg.batch_size, cfg.patience)
    hist = fit_stacked(stack, n_rows, loss_fn, spec, seeds=seeds, val_fn=val_fn, label=label)
    stack.cpu()
    return [(stack.export(i), member_history(hist, i)) for i in range(len(members))]


def _pad_members(seqs: list[list[np.ndarray]], device: torch.device
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad each member's sequences and the members to (M, N_max, T_max, F) with masks."""
    x, m = pad_sequences([s for member in seqs for s in member])
    out_x = x.new_zeros(len(seqs), max(len(s) for s in seqs), *x.shape[1:])
    out_m = m.new_zeros(out_x.shape[:3])
    start = 0
    for i, member in enumerate(seqs):
        out_x[i, : len(member)] = x[start: start + len(member)]
        out_m[i, : len(member)] = m[start: start + len(member)]
        start += len(member)
    return out_x.to(device), out_m.to(device)


# What one more member adds to a stack's step, as a share of one member's step alone: `make
# bench` (training, step_gru / step_var / step_stable_var) measured a stack of five stepping in
# 1.5-1.8x one member's time on CPU, so 0.15 to 0.2 a member; the stacks are balanced with it.
MEMBER_STEP_COST = 0.15


def stack_cost(sizes: list[int], batch_size: int) -> float:
    """A stack's cost per epoch, in one member's steps: its largest member's steps (a stack steps
    as often as its largest member needs), times the per-step growth with its member count."""
    steps = max(-(-n // batch_size) if batch_size > 0 else 1 for n in sizes)
    return steps * (1.0 + MEMBER_STEP_COST * (len(sizes) - 1))


def stack_groups(jobs: list[tuple[list[np.ndarray], list[np.ndarray], int, str]], stacks: int,
                 group: int = 0, batch_size: int = 0) -> list[list[int]]:
    """Return which jobs train together: members with and without validation apart, then
    `group` members a stack (0: `stacks` stacks, balanced by stack_cost).

    Balancing takes the members largest first and puts each in the stack whose cost then leaves
    the costliest stack cheapest (fewer members on a tie): with the default sample's five GRU
    settings on two workers the largest trains beside the smallest, the middle three together
    (105 ms an epoch for the slower stack, against 125 ms for round-robin stacks).
    """
    out = []
    for has_val in (True, False):
        ids = sorted((i for i, j in enumerate(jobs) if bool(j[1]) == has_val),
                     key=lambda i: (-len(jobs[i][0]), i))
        if not ids:
            continue
        if group > 0:
            out += [ids[k: k + group] for k in range(0, len(ids), group)]
            continue
        sizes = {i: len(jobs[i][0]) for i in ids}
        out += _balance(ids, sizes, max(1, min(stacks, len(ids))), batch_size)
    return out


def _balance(ids: list[int], sizes: dict[int, int], stacks: int, batch_size: int
             ) -> list[list[int]]:
    """Deal ids (largest first) into `stacks` stacks, each to where the costliest stack ends
    cheapest."""
    bins: list[list[int]] = [[] for _ in range(stacks)]

    def cost(b: list[int]) -> float:
        return stack_cost([sizes[i] for i in b], batch_size) if b else 0.0

    for i in ids:
        costs = [cost(b) for b in bins]

        def after(k: int, i: int = i, costs: list[float] = costs) -> tuple[float, int, int]:
            rest = [c for j, c in enumerate(costs) if j != k]
            return max([cost([*bins[k], i]), *rest]), len(bins[k]), k

        bins[min(range(stacks), key=after)].append(i)
    return [b for b in bins if b]


def train_settings(family: str, cfg: Any, jobs: list[tuple[list[np.ndarray], list[np.ndarray],
                                                            int, str]], *, device: torch.device,
                   workers: int, group: int = 0
                   ) -> list[tuple[dict[str, torch.Tensor], History]]:
    """Train one forecaster per (train, val, seed, label) job, stacked across jobs.

    The jobs train as `workers` stacks (processes on CPU; one stack on other devices), or as
    stacks of `group` members when group > 0 (default: GROUP's for the family); each member's
    result is the same either way.
    """
    n = max(1, workers if device.type == "cpu" else 1)
    groups = stack_groups(jobs, n, group or GROUP.get(family, 0), cfg.batch_size)
    full = [(family, cfg, [jobs[i] for i in g], str(device),
             f"{family}[{','.join(jobs[i][3].split(':')[-1] for i in g)}]") for g in groups]
    if len(full) == 1 or n == 1:
        results = [_fit_stack(j) for j in full]
    else:
        results = list(parallel_map(_fit_stack, full, workers=min(n, len(full))))
    done = {i: r for g, res in zip(groups, results, strict=True)
            for i, r in zip(g, res, strict=True)}
    return [done[i] for i in range(len(jobs))]
