"""The models of both studies and their training: `registry.MODELS` names every model; `loop.fit`
and `stacked` train them; `reach_eval` and `motion_eval` score them.

Modules:
- `baselines`: Baselines: last point and minimum-jerk extrapolation (reach); hold and constant
  velocity.
- `forecast`: The forecaster interface (next-step model, recursive roll-out) and its sequence
  batching.
- `grouped_rnn`: GRU and LSTM layers over M members at once: batched weights (M, ...), hand-written
  BPTT.
- `latency`: Latency of one forecaster roll-out step: batch 1, CPU, one thread (evaluate and make
  bench).
- `linear`: Linear VAR(P) forecasters (report eq. 1) and a stable variant, spectral radius < 1 built
  in.
- `loop`: The one training loop every torch model uses: seeded, deterministic on CPU, early
  stopping.
- `metrics`: Error metrics: thesis eq. 4.1/4.2 (cm), bootstrap intervals, forecast MAE (degrees,
  mm).
- `mlp`: The thesis's end-point MLPs: a plain MLP for inference, a stacked ensemble for training
  many.
- `motion`: Hand-motion forecasting: sequences per repetition, pose settings trained as stacks,
  roll-outs.
- `motion_eval`: Forecast metrics: roll-out MAE in degrees per horizon, setting and joint;
  fingertips; rho.
- `reach`: Reach end-point models over (protocol, fold, fraction) members: features, fits,
  predictions.
- `reach_eval`: Reach metrics from predictions: thesis eq. 4.1/4.2 per protocol, fraction,
  participant.
- `reach_run`: Train one reach model over every member; return its predictions, member MLPs and
  histories.
- `reach_table`: The reach_predictions table's label and prediction columns, and the seeds drawn
  per member.
- `registry`: Model name -> (family, config dataclass, problem): the DVC train/evaluate matrix.
- `rnn`: GRU and LSTM forecasters: a recurrent cell, a linear read-out to 24 joints (report 3.2.2).
- `stacked`: Train M independent members at once: each keeps its own seed, rows, Adam state and
  early stop.
- `stacked_forecast`: M forecasters of one family with stacked weights (M, ...): one vectorised
  forward for all.
- `transformer`: A small transformer encoder over the last K steps (the report's 6.2 direction).
"""

__all__ = [
    "baselines", "forecast", "grouped_rnn", "latency", "linear", "loop", "metrics", "mlp",
    "motion", "motion_eval", "reach", "reach_eval", "reach_run", "reach_table", "registry", "rnn",
    "stacked", "stacked_forecast", "transformer",
]
