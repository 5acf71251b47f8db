"""Tools around the pipeline, not stages of it: timed `dvc repro`."""
