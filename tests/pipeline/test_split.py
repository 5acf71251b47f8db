"""split: fold sizes, disjointness, grouping by trial and repetition, determinism."""

from __future__ import annotations

import argparse
from pathlib import Path

import polars as pl
import pytest

from stages.core.errors import ParamsError
from stages.pipeline.split import SplitParams, build_splits, run

P = SplitParams()


def reach_table(n_part: int = 3, n_trials: int = 110, fractions: int = 3) -> pl.DataFrame:
    rows = [
        {"session": f"p{i:02d}-reach", "participant": f"p{i:02d}", "trial": t, "fraction": f / 10}
        for i in range(1, n_part + 1)
        for t in range(1, n_trials + 1)
        for f in range(1, fractions + 1)
    ]
    return pl.DataFrame(rows)


def motion_table(n_part: int = 5, steps: int = 2) -> pl.DataFrame:
    rows = [
        {
            "session": f"p{i:02d}-poses",
            "participant": f"p{i:02d}",
            "pose": pose,
            "repetition": rep,
            "step": k,
        }
        for i in range(1, n_part + 1)
        for pose in range(1, 6)
        for rep in range(1, 6)
        for k in range(steps)
    ]
    return pl.DataFrame(rows)


def _check_fold(fold: dict, universe: set[str]) -> None:
    parts = [set(fold["train"]), set(fold["val"]), set(fold["test"])]
    assert sum(len(x) for x in parts) == len(universe)
    assert set().union(*parts) == universe
    for a in range(3):
        for b in range(a + 1, 3):
            assert not parts[a] & parts[b]
    for name in ("train", "val", "test"):
        assert fold[name] == sorted(fold[name])


def test_reach_seed_is_thesis_ratio_and_lpo_holds_out_one_participant():
    s = build_splits(reach_table(), motion_table(), P)["reach"]
    universe = {f"p{i:02d}-reach/{t}" for i in (1, 2, 3) for t in range(1, 111)}
    (seed,) = s["seed"]
    _check_fold(seed, universe)
    assert (len(seed["train"]), len(seed["test"])) == (300, 30)  # 330 trials: the thesis's split
    assert [f["name"] for f in s["lpo"]] == ["lpo-p01", "lpo-p02", "lpo-p03"]
    for f in s["lpo"]:
        _check_fold(f, universe)
        part = f["name"][4:]
        assert all(k.startswith(part + "-") for k in f["test"]) and len(f["test"]) == 110
        assert not any(k.startswith(part + "-") for k in f["train"])


def test_reach_seed_scales_to_the_data():
    s = build_splits(reach_table(n_part=2, n_trials=22), motion_table(), P)["reach"]["seed"][0]
    assert (len(s["train"]), len(s["test"])) == (40, 4)


def test_motion_folds_by_pose_prefix_and_participant():
    s = build_splits(reach_table(), motion_table(), P)["motion"]
    assert [f["name"] for f in s["seed"]] == [
        "poses1",
        "poses1-2",
        "poses1-3",
        "poses1-4",
        "poses1-5",
    ]
    for k, f in enumerate(s["seed"], start=1):
        assert f["poses"] == list(range(1, k + 1))
        universe = {
            f"p{i:02d}-poses/{pose}/{rep}"
            for i in range(1, 6)
            for pose in range(1, k + 1)
            for rep in range(1, 6)
        }
        _check_fold(f, universe)
        n = 25 * k
        assert (len(f["train"]), len(f["val"])) == (round(0.6 * n), round(0.2 * n))
    everything = {
        f"p{i:02d}-poses/{pose}/{rep}"
        for i in range(1, 6)
        for pose in range(1, 6)
        for rep in range(1, 6)
    }
    assert len(s["lpo"]) == 5
    for f in s["lpo"]:
        _check_fold(f, everything)
        assert len(f["test"]) == 25 and len(f["val"]) == 20 and f["poses"] == [1, 2, 3, 4, 5]
        assert all(k.startswith(f["name"][4:] + "-") for k in f["test"])


def test_seeded_and_deterministic():
    a = build_splits(reach_table(), motion_table(), P)
    b = build_splits(
        reach_table().reverse(), motion_table().sample(fraction=1.0, shuffle=True, seed=1), P
    )
    c = build_splits(reach_table(), motion_table(), SplitParams(seed=1))
    assert a == b
    assert a["reach"]["seed"][0]["test"] != c["reach"]["seed"][0]["test"]
    assert a["motion"]["seed"][4]["test"] != c["motion"]["seed"][4]["test"]


def test_bad_params_are_errors():
    with pytest.raises(ParamsError, match="sum to 1"):
        build_splits(reach_table(), motion_table(), SplitParams(motion_fractions=(0.6, 0.3, 0.2)))


def test_stage_writes_sorted_json(tmp_path: Path):
    reach_table().write_parquet(tmp_path / "reach.parquet")
    motion_table().write_parquet(tmp_path / "motion.parquet")
    (tmp_path / "params.yaml").write_text("split:\n  seed: 3\n")
    outs = []
    for k in range(2):
        args = argparse.Namespace(
            params=tmp_path / "params.yaml",
            reach=tmp_path / "reach.parquet",
            motion=tmp_path / "motion.parquet",
            output=tmp_path / f"s{k}.json",
        )
        assert run(args) == 0
        outs.append(args.output.read_bytes())
    assert outs[0] == outs[1]
    text = outs[0].decode()
    assert text.index('"motion"') < text.index('"reach"')  # keys sorted
