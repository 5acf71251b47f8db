"""The random search draws from the report's space, seeded, as queued DVC experiments."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core.errors import ReachcastError
from stages.tools.search import sample_trial, trial_commands


def test_trials_stay_in_the_reports_search_space() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        lin = sample_trial("stable_var", rng)
        assert 1 <= lin["lag"] <= 10 and 0.0001 <= lin["lr"] <= 0.1
        rnn = sample_trial("gru", rng)
        assert rnn["hidden"] in (16, 32, 48) and rnn["layers"] in (1, 2, 3)
        assert 1e-5 <= rnn["lr"] <= 1e-3 and 0 <= rnn["dropout"] <= 0.3
    with pytest.raises(ReachcastError, match="no search space"):
        sample_trial("traj_mlp", rng)


def test_commands_are_seeded_dvc_queue_runs() -> None:
    cmds = trial_commands("lstm", 20, seed=3)
    assert len(cmds) == 20 and cmds == trial_commands("lstm", 20, seed=3)
    assert cmds != trial_commands("lstm", 20, seed=4)
    assert cmds[0][:4] == ["dvc", "exp", "run", "--queue"]
    assert sum(a == "-S" for a in cmds[0]) == 4 and cmds[0][-1] == "evaluate@lstm"
    assert any(a.startswith("train.models.lstm.hidden=") for a in cmds[0])
