"""motion_dataset: repetitions cut from /trial windows, normalization, books, determinism."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages.core.errors import ParamsError
from stages.core.folds import SplitParams, motion_folds
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.pipeline.motion_dataset import (
    MotionDatasetParams,
    PoseSession,
    build_motion,
    run,
    zscore_stats,
)

NS = 1_000_000_000
STEP = NS // 10
TRIAL_SCHEMA = {
    "time_ns": pl.Int64,
    "trial": pl.Int64,
    "event": pl.String,
    "pose": pl.Int64,
    "repetition": pl.Int64,
}


def make_session(name: str, *, seed: int, reps: int = 5, gap_after: int | None = None):
    """Return a poses session: 5 poses x `reps` repetitions of 1.5 s, 0.5 s apart, at 10 fps."""
    rng = np.random.default_rng(seed)
    ev, k, t0 = [], 0, 1 * NS
    for pose in range(1, 6):
        for rep in range(1, reps + 1):
            k += 1
            ev += [(t0, k, "start", pose, rep), (t0 + 15 * STEP, k, "end", None, None)]
            t0 += 20 * STEP
    t = np.arange(0, t0 + NS, STEP, dtype=np.int64)
    deg = {
        f"{j}_deg": 30 * np.sin(t / NS + i) + rng.normal(0, 1, len(t))
        for i, j in enumerate(SHADOW_JOINTS)
    }
    deg["LF5_deg"] = np.zeros(len(t))
    seg = np.zeros(len(t), np.int32)
    if gap_after is not None:  # drop 1 s of samples in the middle of the trial `gap_after`
        start = ev[2 * (gap_after - 1)][0]
        keep = (t < start + 5 * STEP) | (t > start + 10 * STEP)
        seg = np.where(t > start + 10 * STEP, 1, 0).astype(np.int32)
        t, seg = t[keep], seg[keep]
        deg = {c: v[keep] for c, v in deg.items()}
    glove = pl.DataFrame({"time_ns": t, "segment": seg, **deg})
    glove = glove.with_columns((pl.col(f"{j}_deg") / 360).alias(j) for j in SHADOW_JOINTS)
    trials = pl.DataFrame(ev, schema=TRIAL_SCHEMA, orient="row")
    return PoseSession(name, trials, glove)


def test_repetitions_steps_and_divide360():
    s = make_session("p01-poses", seed=0)
    df, norm, m = build_motion([s], MotionDatasetParams(), SplitParams())
    assert m["repetitions_in"] == 25 and m["kept"] == 25 and sum(m["dropped"].values()) == 0
    assert df.height == 25 * 16  # 16 samples from start to end inclusive
    one = df.filter((pl.col("pose") == 3) & (pl.col("repetition") == 2))
    assert one["step"].to_list() == list(range(16))
    assert one["time_ns"].diff().drop_nulls().unique().to_list() == [STEP]
    raw = s.glove.filter(pl.col("time_ns").is_in(one["time_ns"].implode()))
    np.testing.assert_allclose(one["FF3"].to_numpy(), raw["FF3_deg"].to_numpy() / 360)
    assert (
        norm["method"] == "divide360" and norm["std"]["WR2"] == 360.0 and norm["mean"]["FF1"] == 0
    )
    assert df["participant"].unique().to_list() == ["p01"]


def test_zscore_is_fitted_on_the_training_fold_only():
    sessions = [make_session(f"p0{i}-poses", seed=i) for i in range(1, 4)]
    p = MotionDatasetParams(normalization="zscore")
    df, norm, _ = build_motion(sessions, p, SplitParams())
    assert norm["fold"] == "seed/poses1-5" and "lpo/lpo-p02" in norm["folds"]
    deg, _, _ = build_motion(sessions, MotionDatasetParams(), SplitParams())
    deg = deg.with_columns(pl.col(j) * 360 for j in SHADOW_JOINTS)  # back to degrees
    (fold,) = [f for f in motion_folds(deg, SplitParams())["seed"] if f["name"] == "poses1-5"]
    key = pl.format("{}/{}/{}", "session", "pose", "repetition")
    train = deg.filter(key.is_in(fold["train"]))
    assert norm["mean"]["MF2"] == pytest.approx(train["MF2"].mean())
    assert norm["mean"]["MF2"] != pytest.approx(deg["MF2"].mean(), abs=1e-9)  # not all the data
    assert norm["std"]["LF5"] == 1.0  # constant joint
    z = df.filter(key.is_in(fold["train"]))["MF2"]
    assert z.mean() == pytest.approx(0.0, abs=1e-9) and z.std(ddof=0) == pytest.approx(1.0)
    back = df["TH4"].to_numpy() * norm["std"]["TH4"] + norm["mean"]["TH4"]
    np.testing.assert_allclose(back, deg["TH4"].to_numpy())


def test_windows_that_cannot_be_sequences_are_counted():
    s = make_session("p01-poses", seed=0, gap_after=4)
    extra = pl.DataFrame(
        [(10**15, 99, "start", None, None), (10**15 + NS, 99, "end", None, None)],
        schema=TRIAL_SCHEMA,
        orient="row",
    )
    s = s._replace(trials=pl.concat([s.trials, extra]))
    _, _, m = build_motion([s], MotionDatasetParams(min_steps=2), SplitParams())
    assert "spans_gap" not in m["dropped"] and m["dropped"]["no_pose_ids"] == 1
    assert m["repetitions_in"] == 26 and m["kept"] == 25  # the repetition with a gap is kept
    assert m["repetitions_with_gaps"] == 1 and m["gaps"] == 1


def test_a_gap_splits_the_repetition_into_pieces_no_window_crosses():
    """Trial 4 (pose 1, repetition 4) loses steps 5..10 of 16: kept, pieces of 5 and 5 steps."""
    from stages.models import motion as M

    s = make_session("p01-poses", seed=0, gap_after=4)
    df, _, _ = build_motion([s], MotionDatasetParams(), SplitParams())
    rep = df.filter((pl.col("pose") == 1) & (pl.col("repetition") == 4))
    assert rep["segment"].to_list() == [0] * 5 + [1] * 5
    assert rep["step"].to_list() == list(range(10))
    assert (df.filter(pl.col("repetition") != 4)["segment"] == 0).all()
    pieces = M.sequences(df, ["p01-poses/1/4", "p01-poses/1/3"])
    assert [len(p) for p in pieces] == [16, 5, 5]  # keys sorted: 1/3 whole, then 1/4's pieces
    np.testing.assert_allclose(pieces[2][0], rep.filter(pl.col("segment") == 1)
                               .select(M.JOINTS).row(0), rtol=1e-6)
    # horizon 2 from origin 1: 10 steps give 7 windows, the pieces 2 + 2; 3 are masked
    assert M.masked_windows(df, ["p01-poses/1/4"], 2, 1) == 3
    assert M.masked_windows(df, ["p01-poses/1/3"], 2, 1) == 0
    assert M.masked_windows(df, ["p01-poses/1/4"], 1, 0) == 1  # one next-step pair


def test_zscore_bad_fold_is_an_error():
    with pytest.raises(ParamsError, match="zscore_fold"):
        build_motion(
            [make_session("p01-poses", seed=0)],
            MotionDatasetParams(normalization="zscore", zscore_fold="seed/nope"),
            SplitParams(),
        )
    with pytest.raises(Exception, match="no glove rows"):
        zscore_stats(
            pl.DataFrame(schema={"session": pl.String, "pose": pl.Int64, "repetition": pl.Int64}),
            [],
        )


def test_stage_writes_identical_bytes(tmp_path: Path):
    for i in (1, 2):
        s = make_session(f"p0{i}-poses", seed=i, reps=2)
        (tmp_path / "interim" / s.session).mkdir(parents=True)
        s.trials.write_parquet(tmp_path / "interim" / s.session / "trials.parquet")
        (tmp_path / "glove").mkdir(exist_ok=True)
        s.glove.write_parquet(tmp_path / "glove" / f"{s.session}.parquet")
    (tmp_path / "glove" / "p01-reach.parquet").write_bytes(
        (tmp_path / "glove" / "p01-poses.parquet").read_bytes()
    )  # a reaching session with a glove but no trial events: skipped
    (tmp_path / "params.yaml").write_text(
        "motion_dataset:\n  normalization: zscore\nsplit:\n  seed: 1\n"
    )
    outs = []
    for k in range(2):
        args = argparse.Namespace(
            params=tmp_path / "params.yaml",
            interim=tmp_path / "interim",
            glove=tmp_path / "glove",
            output=tmp_path / f"hm{k}.parquet",
            norm=tmp_path / f"n{k}.json",
            metrics=tmp_path / f"m{k}.json",
        )
        assert run(args) == 0
        outs.append([x.read_bytes() for x in (args.output, args.norm, args.metrics)])
    assert outs[0] == outs[1]
    m = json.loads(outs[0][2])
    assert m["kept"] == 20 and m["skipped_sessions"] == ["p01-reach"]
    df = pl.read_parquet(tmp_path / "hm0.parquet")
    assert df.columns[7:] == list(SHADOW_JOINTS)
