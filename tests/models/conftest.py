"""Fixtures of the model tests: small contract-shaped datasets (generators in model_data.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from model_data import make_motion, make_reach, write_datasets

# one thread, as the stages run (train.threads): two OpenMP threads on a busy 2-core machine spin
torch.set_num_threads(1)


@pytest.fixture
def tiny_datasets(tmp_path: Path) -> Path:
    """Return a datasets folder with small reach and motion tables."""
    return write_datasets(tmp_path, make_reach(n_participants=2, trials=12, fractions=[0.5, 1.0]),
                          make_motion(n_participants=2, poses=2, reps=5, steps=20))
