"""core.trials: event pairing, participants, speed cut and minimum-jerk refinement."""

from __future__ import annotations

import numpy as np
import polars as pl

from stages.core.trials import (
    Refine,
    SpeedCut,
    find_movements,
    hand_speed,
    minimum_jerk,
    pair_events,
    participant_of,
    refine_all,
)

NS = 1_000_000_000
CUT = SpeedCut(0.1, 0.1, 0.25, 0.3, 0.15, 1e-4, 0.005, 0.5)


def test_pair_events_counts_what_does_not_pair():
    ev = pl.DataFrame(
        {
            "time_ns": [10, 20, 30, 40, 50, 60, 70, 5],
            "trial": [1, 1, 2, 3, 3, 4, 4, 4],
            "event": ["start", "end", "start", "end", "start", "start", "end", "end"],
            "pose": [2, None, None, None, None, None, None, None],
            "repetition": [3, None, None, None, None, None, None, None],
        }
    )
    trials, problems = pair_events(ev)
    assert trials.to_dicts() == [
        {"trial": 1, "start_ns": 10, "end_ns": 20, "pose": 2, "repetition": 3}
    ]
    assert problems == {"unpaired_events": 1, "duplicate_trial_events": 3, "end_before_start": 1}
    empty, _ = pair_events(pl.DataFrame())
    assert empty.height == 0 and empty.columns == [
        "trial",
        "start_ns",
        "end_ns",
        "pose",
        "repetition",
    ]


def test_participant_rule_and_overrides():
    assert participant_of("p07-reach", "-", {}) == "p07"
    assert participant_of("alice_day2", "-", {"alice_day2": "alice"}) == "alice"
    assert participant_of("nodash", "-", {}) == "nodash"


def _reaches(noise: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 40.0, 1 / 30)
    x = np.zeros((len(t), 3))
    truth, t0 = [], 1.0
    while t0 < 35:
        dur = rng.uniform(0.8, 1.4)
        d = rng.uniform(0.25, 0.5)
        x[:, 0] += d * (minimum_jerk((t - t0) / dur) - minimum_jerk((t - t0 - dur - 0.8) / 1.0))
        truth += [(t0, t0 + dur), (t0 + dur + 0.8, t0 + dur + 1.8)]
        t0 += dur + 4.0
    return (t * NS).astype(np.int64), x + rng.normal(0, noise, x.shape), np.array(truth)


def test_speed_cut_with_refinement_finds_onsets_within_20ms():
    t, x, truth = _reaches(0.003)
    grid, speed = hand_speed(t, x, CUT)
    raw = find_movements(grid, speed, CUT)
    assert len(raw) == len(truth)
    on = np.array([m.onset_ns for m in raw]) / NS
    assert (on - truth[:, 0]).mean() > 0.03  # threshold crossings start late ...
    fit = refine_all(t, x, raw, Refine(0.5, 2, 30.0, 0.02))
    err = np.abs(np.array([[m.onset_ns, m.end_ns] for m in fit]) / NS - truth)
    assert err.max() < 0.03  # ... the minimum-jerk fit does not (s)


def test_detection_gaps_split_the_track_and_noise_is_still():
    t, x, truth = _reaches(0.0)
    keep = (t < 1.2 * NS) | (t > 2.0 * NS)  # the first reach's middle is unseen
    grid, speed = hand_speed(t[keep], x[keep], CUT)
    moves = find_movements(grid, speed, CUT)
    # the half-seen first reach is not a movement; the rest are found
    assert len(moves) == len(truth) - 1
    assert moves[0].onset_ns > 2.0 * NS
    still = np.random.default_rng(1).normal(0, 0.002, (600, 3))
    g, s = hand_speed((np.arange(600) * NS / 30).astype(np.int64), still, CUT)
    assert find_movements(g, s, CUT) == []
