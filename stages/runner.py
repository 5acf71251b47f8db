"""The one runner of the table-writing per-recording stages.

A stage module declares `STAGE = RecordingStage(...)`: its params section and class, the schema
of its output table, a pure `compute(recording, params, roles) -> (table, metrics)` and the
summary line it prints. The runner loads the params (strictly), calls `compute`, and writes
OUT.parquet and OUT.metrics.json; `reachcast CMD REC -o OUT` (stages.cli) and the DVC stages
(stages.per_recording) both come here, through stages.cli.run_on, which adds the output checks
and the all-or-nothing write.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from stages.core.outputs import metrics_path
from stages.core.params import load_section
from stages.core.schema import write_json, write_table
from stages.io.roles import Roles

Compute = Callable[[Path, Any, Roles], tuple[pl.DataFrame, dict[str, Any]]]


@dataclass(frozen=True)
class RecordingStage:
    """A per-recording stage that writes one table and its metrics."""

    section: str  # params.yaml section the stage reads (besides `roles`)
    params: type[Any]  # that section's dataclass
    table: str  # schemas/<table>.yaml: the output's contract
    compute: Compute
    summary: Callable[[pl.DataFrame, dict[str, Any], Any], str]  # stdout line, before "-> OUT"
    check: Callable[[Any, str], None] | None = None  # params checks beyond the dataclass's own

    def run(self, recording: Path, output: Path, params_path: str | Path) -> dict[str, Any]:
        """Compute one recording's table and write it with its metrics; return the metrics."""
        p = load_section(self.params, self.section, params_path)
        if self.check is not None:
            self.check(p, str(params_path))
        roles = load_section(Roles, "roles", params_path)
        df, metrics = self.compute(recording, p, roles)
        write_table(df, self.table, output)
        write_json(metrics, metrics_path(output))
        print(f"{self.summary(df, metrics, p)} -> {output}")
        return metrics
