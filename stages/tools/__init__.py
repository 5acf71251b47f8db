"""Tools around the pipeline, not stages of it: annotate, inspect, roles, search,
determinism, a timed `dvc repro`, and the stacking spread of a forecaster's metrics."""
