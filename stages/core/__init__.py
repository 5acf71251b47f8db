"""What every stage stands on: errors, params, schemas, safe outputs, files and folds, geometry and
tf chains, time series and trials, parallel work, executors, incremental runs, progress, assets.

Modules:
- `assets`: Model files from PyPI wheels, extracted into .assets/ and verified by SHA-256.
- `code_deps`: The project code a stage runs: the `stages.*` import closure of its module, read with
  `ast`.
- `environment`: Stop a command at once, with one line naming the fix, when its Python lacks
  reachcast's libraries.
- `errors`: The reachcast error hierarchy: the CLI turns any of these into one `error:` line.
- `executor`: Run one unit of work per recording: here, recordings side by side, or as Ray tasks on
  a cluster.
- `folds`: Folds over reach trials and hand-motion repetitions: the seeds' random protocols and
  leave-one-participant-out (the split stage writes them; motion_dataset fits its z-score on them).
- `geometry`: Rotations and transforms shared by the simulator and the perception stages.
- `incremental`: Per-recording work that re-runs only for recordings whose inputs changed.
- `interrupts`: SIGINT and SIGTERM end a command cleanly at any moment, and never inside a
  library's work.
- `outputs`: Write outputs safely: never onto an input, never over foreign files, all or nothing.
- `parallel`: Ordered, bounded-memory parallel map over an iterator, across worker processes.
- `params`: Load params.yaml sections into frozen dataclasses; unknown, missing or impossible
  values: errors.
- `perf`: Wall-clock records: outside every DVC output (dvc.lock hashes those), untracked, no `out`.
- `progress`: Progress on stderr: a tqdm bar on a terminal, one plain line every few seconds
  elsewhere.
- `reading`: Read a small file someone handed us (params, a stamp, a cache entry): bounded,
  never blocking.
- `recordings`: Find recordings under a folder and name their sessions safely.
- `schema`: Table schemas from schemas/<table>.yaml, checked on every write; writes are atomic.
- `tf`: Frame transforms: chain /tf_static and /tf between two frames, once or at each frame time.
- `timeseries`: Time-series helpers: as-of joins with a tolerance, window means, smoothing-spline
  resampling.
- `trials`: Trial cutting: pair /trial events into windows, find reach onset and stop from hand
  speed.
"""

__all__ = [
    "assets", "code_deps", "environment", "errors", "executor", "folds", "geometry", "incremental",
    "interrupts", "outputs", "parallel", "params", "perf", "progress", "reading", "recordings",
    "schema", "tf", "timeseries", "trials",
]
