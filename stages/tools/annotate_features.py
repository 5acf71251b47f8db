"""Read annotate's tables from data/features when the pipeline's copy is this recording's, now.

The per-recording stages write `<session>.parquet`, its `.metrics.json` and a `.stamp.json`
(stages/core/incremental.py) naming the recording's bytes, the params sections the stage reads
and its code. A stored table is used only when that stamp is the one the stage would write for
this recording with these params and this code, and the bytes are the ones the stamp recorded:
the same test that lets `dvc repro` skip the recording. Anything else (no table, another
recording, params or code changed since, a stamp edited or missing) recomputes.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any, NamedTuple

import polars as pl
import yaml

from stages.core.incremental import stamp_of, up_to_date
from stages.core.outputs import metrics_path
from stages.core.params import load_yaml
from stages.core.recordings import session_name


class Wiring(NamedTuple):
    """How dvc.yaml runs one per-recording command: its output folder, sections and extra code."""

    out: Path
    sections: list[str]
    code: list[str]
    suffix: str


def _options(words: list[str], name: str) -> list[str]:
    """Return the values after `name` up to the next option."""
    if name not in words:
        return []
    rest = words[words.index(name) + 1:]
    end = next((i for i, w in enumerate(rest) if w.startswith("--")), len(rest))
    return rest[:end]


def wiring(command: str, dvc_yaml: Path = Path("dvc.yaml")) -> Wiring | None:
    """Return how dvc.yaml's stage runs `per_recording COMMAND`; None when no stage does."""
    try:
        stages = (yaml.safe_load(dvc_yaml.read_text()) or {}).get("stages") or {}
    except (OSError, yaml.YAMLError):
        return None
    for entry in stages.values():
        cmd = entry.get("cmd") if isinstance(entry, dict) else None
        if not isinstance(cmd, str):
            continue
        words = shlex.split(cmd)
        if "stages.per_recording" not in words:
            continue
        at = words.index("stages.per_recording")
        if words[at + 1: at + 2] != [command]:
            continue
        out = _options(words, "--out")
        if not out:
            return None
        suffix = _options(words, "--suffix")
        return Wiring(Path(out[0]), _options(words, "--sections"), _options(words, "--code"),
                      suffix[0] if suffix else ".parquet")
    return None


def stored(recording: Path, params_path: str, command: str, *,
           dvc_yaml: Path = Path("dvc.yaml")) -> tuple[pl.DataFrame, dict[str, Any]] | None:
    """Return the stage's (table, metrics) for `recording` when data/features holds them
    up to date for these params and this code; None when they must be computed."""
    from stages.per_recording import _without_speed_keys, code_version

    w = wiring(command, dvc_yaml)
    if w is None or w.suffix != ".parquet":
        return None
    out = w.out / f"{session_name(recording)}{w.suffix}"
    if not out.is_file():
        return None
    params = load_yaml(params_path)
    config = {s: _without_speed_keys(params.get(s)) for s in w.sections}
    if not up_to_date(out, stamp_of(recording, config, code_version(command, w.code))):
        return None
    try:
        table = pl.read_parquet(out)
        metrics = json.loads(metrics_path(out).read_text())
    except (OSError, ValueError, pl.exceptions.PolarsError):
        return None
    return (table, metrics) if isinstance(metrics, dict) else None
