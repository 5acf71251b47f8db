"""reach_dataset on synthetic sessions of minimum-jerk reaches with known onsets and ends."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages.core.schema import write_table
from stages.core.trials import minimum_jerk
from stages.pipeline.reach_dataset import (
    Reach,
    ReachDatasetParams,
    SessionTables,
    build_reach,
    cut_reaches,
    run,
    trajectory,
    valid_hand,
)

NS = 1_000_000_000
REST = np.array([0.35, -0.30, 0.05])  # m, base_link
P = ReachDatasetParams()


def make_session(
    name: str = "p01-reach",
    *,
    n_trials: int = 6,
    seed: int = 0,
    noise_m: float = 0.002,
    events: bool = True,
    fps: float = 30.0,
    corrective: float = 0.0,
) -> tuple[SessionTables, list[dict]]:
    """Return a synthetic session (hand 30 fps, head 30 fps, tool0 125 Hz) and its truth.

    A share `corrective` of the reaches misses by 2.5 to 5 cm and ends with a corrective
    sub-movement that starts before the primary one ends, as the simulator's do.
    """
    rng = np.random.default_rng(seed)
    t_end = 2.0 + n_trials * 6.0
    th = np.arange(0.0, t_end, 1.0 / fps)
    te = np.arange(0.0, t_end, 1.0 / 125.0)
    hand = np.tile(REST, (len(th), 1))
    tool = np.tile(REST + np.array([0.3, 0.4, 0.3]), (len(te), 1))
    head = np.zeros((len(th), 3))
    truth, ev = [], []
    t0 = 1.5
    for k in range(n_trials):
        dur = rng.uniform(0.8, 1.4)
        dwell = rng.uniform(0.6, 1.0)
        back = rng.uniform(0.8, 1.2)
        target = REST + [0.3, 0.2, 0.15] + rng.uniform(-1, 1, 3) * [0.15, 0.2, 0.08]
        prev = tool[np.searchsorted(te, t0 - 1.2)].copy()
        move = (te >= t0 - 1.0) & (te < t0 + dur + dwell + 0.3)
        ramp = minimum_jerk((te - (t0 - 1.0)) / 0.6)[:, None]
        tool[move] = (prev + (target - prev) * ramp)[move]
        tool[te >= t0 + dur + dwell + 0.3] = target
        end = target - [0.0, 0.0, 0.015]  # the hand stops 1.5 cm below tool0
        a = minimum_jerk((th - t0) / dur)[:, None]
        b = minimum_jerk((th - t0 - dur - dwell) / back)[:, None]
        seg = (th >= t0) & (th < t0 + dur + dwell + back + 0.2)
        reach_end = t0 + dur
        if rng.random() < corrective:
            err = rng.normal(0.0, 1.0, 3)
            err *= rng.uniform(0.025, 0.05) / np.linalg.norm(err)
            c_on, c_s = t0 + rng.uniform(0.75, 0.9) * dur, rng.uniform(0.25, 0.4)
            hand += err * (a - minimum_jerk((th - c_on) / c_s)[:, None])
            reach_end = max(reach_end, c_on + c_s)
        hand += (end - REST) * (a - b)
        yaw = 25.0 * np.clip((th - (t0 - 0.4)) / 0.3, 0, 1) * (th < t0 + dur + dwell)
        head[:, 2] = np.where(seg | ((th >= t0 - 0.4) & (th < t0)), yaw, head[:, 2])
        truth.append({"trial": k + 1, "onset_s": t0, "end_s": reach_end, "label": target})
        ev += [
            (round((t0 - 0.4) * NS), k + 1, "start"),
            (round((t0 + dur + dwell) * NS), k + 1, "end"),
        ]
        t0 = reach_end + dwell + back + rng.uniform(1.5, 2.5)
    hand = hand + rng.normal(0.0, noise_m, hand.shape)
    ht = np.round(th * NS).astype(np.int64)
    hand_df = pl.DataFrame(
        {
            "time_ns": ht,
            "x": hand[:, 0],
            "y": hand[:, 1],
            "z": hand[:, 2],
            "detected": np.ones(len(th), bool),
            "rejected": np.zeros(len(th), bool),
            "reproj_err_px": np.full(len(th), 0.3),
        }
    )
    head_df = pl.DataFrame(
        {
            "time_ns": ht,
            "roll": head[:, 0],
            "pitch": head[:, 1],
            "yaw": head[:, 2],
            "face_found": np.ones(len(th), bool),
            "jump": np.zeros(len(th), bool),
        }
    )
    ee_df = pl.DataFrame(
        {
            "time_ns": np.round(te * NS).astype(np.int64),
            "x": tool[:, 0],
            "y": tool[:, 1],
            "z": tool[:, 2],
        }
    )
    trials = (
        pl.DataFrame(
            {
                "time_ns": [e[0] for e in ev],
                "trial": [e[1] for e in ev],
                "event": [e[2] for e in ev],
                "pose": [None] * len(ev),
                "repetition": [None] * len(ev),
            },
            schema={
                "time_ns": pl.Int64,
                "trial": pl.Int64,
                "event": pl.String,
                "pose": pl.Int64,
                "repetition": pl.Int64,
            },
        )
        if events
        else None
    )
    return SessionTables(name, trials, hand_df, head_df, ee_df), truth


def _errors_ms(rows: pl.DataFrame, truth: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    full = rows.filter(pl.col("fraction") == 1.0).sort("onset_ns")
    on = full["onset_ns"].to_numpy() / NS
    en = full["end_ns"].to_numpy() / NS
    d_on, d_en = [], []
    for tr in truth:
        k = int(np.argmin(np.abs(on - tr["onset_s"])))
        d_on.append(on[k] - tr["onset_s"])
        d_en.append(en[k] - tr["end_s"])
    return np.abs(d_on) * 1e3, np.abs(d_en) * 1e3


def test_speed_cut_agrees_with_truth_within_100ms():
    s, truth = make_session(n_trials=20, seed=3, noise_m=0.003, events=False, corrective=0.3)
    df, metrics = build_reach([s], P)
    book = metrics["sessions"]["p01-reach"]
    assert book["cut"] == "speed"
    assert book["trials_in"] == 20 and book["kept"] == 20  # the 20 returns are not reaches
    e_on, e_en = _errors_ms(df, truth)
    assert np.mean((e_on < 100) & (e_en < 100)) >= 0.95
    assert np.median(e_on) < 20 and np.median(e_en) < 20


def test_event_cut_rows_books_and_labels():
    s, truth = make_session(n_trials=5, seed=1)
    df, metrics = build_reach([s], P)
    assert df.height == 5 * len(P.fractions)
    assert (
        metrics["trials_in"] == 5 and metrics["kept"] == 5 and sum(metrics["dropped"].values()) == 0
    )
    assert sorted(df["trial"].unique().to_list()) == [1, 2, 3, 4, 5]
    full = df.filter(pl.col("fraction") == 1.0).sort("trial")
    lab = full.select("label_x", "label_y", "label_z").to_numpy()
    want = np.array([t["label"] for t in truth])
    np.testing.assert_allclose(lab, want, atol=1e-9)
    assert not full["robot_moved"].any()
    assert full["participant"].unique().to_list() == ["p01"]
    # gaze: the head has turned to 25 degrees yaw by onset; the window mean is below that
    np.testing.assert_allclose(full["gaze_yaw"].to_numpy(), 25.0, atol=1e-9)
    assert (full["gaze_mean_yaw"].to_numpy() < 25.0).all()


def test_trajectory_is_the_observed_part_resampled():
    s, truth = make_session(n_trials=3, seed=2, noise_m=0.0)
    df, _ = build_reach([s], P)
    for tr in truth:
        for f in (0.3, 1.0):
            row = df.filter((pl.col("trial") == tr["trial"]) & (pl.col("fraction") == f)).row(
                0, named=True
            )
            pts = np.array(row["traj"]).reshape(P.n_points, 3)
            dur = (row["end_ns"] - row["onset_ns"]) / NS
            assert row["t_obs_s"] == pytest.approx(f * dur)
            t = row["onset_ns"] / NS + np.linspace(0, row["t_obs_s"], P.n_points)
            end = tr["label"] - [0.0, 0.0, 0.015]
            want = (
                REST
                + (end - REST)
                * minimum_jerk((t - tr["onset_s"]) / (tr["end_s"] - tr["onset_s"]))[:, None]
            )
            assert np.abs(pts - want).max() < 0.004  # m


def test_fraction_does_not_see_the_future():
    s, truth = make_session(n_trials=1, seed=4)
    hand = valid_hand(s.hand)
    r = Reach(1, round(truth[0]["onset_s"] * NS), round(truth[0]["end_s"] * NS))
    pts, t_obs = trajectory(hand, r, 0.5, P)[:2]
    stop = r.onset_ns + round(t_obs * NS)
    late = hand.with_columns(
        pl.when(pl.col("time_ns") > stop).then(pl.col("x") + 0.5).otherwise(pl.col("x")).alias("x")
    )
    pts_late = trajectory(late, r, 0.5, P)[0]
    np.testing.assert_array_equal(pts, pts_late)
    pts_full = trajectory(late, r, 1.0, P)[0]
    assert np.abs(pts_full[-1, 0] - pts[-1, 0]) > 0.4  # the change is seen once observed


def _without(hand: pl.DataFrame, lo_s: float, hi_s: float) -> pl.DataFrame:
    """Return the hand track with every sample in [lo_s, hi_s] removed (a marker gap)."""
    t = pl.col("time_ns")
    return hand.filter((t < round(lo_s * NS)) | (t > round(hi_s * NS)))


def _truth_path(tr: dict, t_s: np.ndarray) -> np.ndarray:
    end = tr["label"] - [0.0, 0.0, 0.015]
    tau = (t_s - tr["onset_s"]) / (tr["end_s"] - tr["onset_s"])
    return REST + (end - REST) * minimum_jerk(tau)[:, None]


def _books_add_up(m: dict) -> None:
    assert m["trials_in"] == m["kept"] + sum(m["dropped"].values())
    for f, b in m["fractions"].items():
        assert b["kept"] + sum(b["dropped"].values()) == m["kept"] + sum(
            m["dropped"][r] for r in b["dropped"]), f


def test_drops_are_counted_by_reason():
    s, truth = make_session(n_trials=6, seed=5)
    on1, end2 = truth[1]["onset_s"], truth[2]["end_s"]
    head = s.head.filter((pl.col("time_ns") - round(on1 * NS)).abs() > round(0.2 * NS))
    ee = s.ee.filter((pl.col("time_ns") - round(end2 * NS)).abs() > round(0.1 * NS))
    t3, t4 = truth[3], truth[4]
    hand = _without(s.hand, t4["onset_s"] - 0.5, t4["end_s"] + 1.2)  # trial 5: no hand at all
    hand = _without(hand, t3["end_s"] - 0.25, t3["end_s"] + 0.2)  # trial 4: lost at its end
    df, m = build_reach([s._replace(head=head, ee=ee, hand=hand)], P)
    assert m["dropped"]["gaze_missing"] == 1
    assert m["dropped"]["no_label"] == 1
    assert m["dropped"]["no_hand_detections"] == 1
    assert m["kept"] == 3 and m["trials_in"] == 6
    assert sorted(df["trial"].unique().to_list()) == [1, 4, 6]  # trial 4 is kept
    _books_add_up(m)
    assert m["participants"] == {"p01": {"trials_in": 6, "kept": 3}}
    assert all(b["kept"] == 3 and not any(b["dropped"].values()) for b in m["fractions"].values())


def test_gap_in_the_middle_is_bridged_and_said():
    """A 0.4 s marker gap from 30 % of trial 2's reach: every row kept, the gap in its columns."""
    s, truth = make_session(n_trials=3, seed=2, noise_m=0.0)
    tr = truth[1]
    dur = tr["end_s"] - tr["onset_s"]
    g0, g1 = tr["onset_s"] + 0.3 * dur, tr["onset_s"] + 0.3 * dur + 0.4
    hand = _without(s.hand, g0, g1)
    t = hand["time_ns"].to_numpy()
    before, after = t[t < round(g0 * NS)][-1], t[t > round(g1 * NS)][0]  # ns: the gap's edges
    df, m = build_reach([s._replace(hand=hand)], P)
    assert m["kept"] == 3 and sum(m["dropped"].values()) == 0
    assert all(not any(b["dropped"].values()) for b in m["fractions"].values())
    rows = df.filter(pl.col("trial") == 2).sort("fraction")
    assert rows.height == len(P.fractions)
    assert set(rows["end_source"]) == {"hand"} and not rows["lost_at_end"].any()
    assert rows["longest_gap_s"][0] == pytest.approx((after - before) / NS, abs=1e-9)
    for row in rows.iter_rows(named=True):
        stop = row["onset_ns"] + round(row["t_obs_s"] * NS)
        inside = t[(t >= row["onset_ns"]) & (t <= stop)]
        assert row["samples"] == len(inside)
        if before < stop < after:  # the part ends inside the gap: stale since `before`
            assert row["staleness_s"] == pytest.approx((stop - before) / NS, abs=1e-9)
            stale = (stop - before) / NS
            assert row["gap_s"] == pytest.approx(stale if stale > P.hand_edge_tolerance_s else 0.0)
        elif stop >= after:  # the whole gap is inside the part: bridged
            assert row["gap_s"] == pytest.approx((after - before) / NS, abs=1e-9)
            assert row["staleness_s"] < 1 / 30 + 1e-9
        else:
            assert row["gap_s"] == 0.0
    full = rows.row(-1, named=True)
    pts = np.array(full["traj"]).reshape(P.n_points, 3)
    ts = full["onset_ns"] / NS + np.linspace(0, full["t_obs_s"], P.n_points)
    assert np.abs(pts - _truth_path(tr, ts)).max() < 0.01  # m: the spline bridges the gap
    others = df.filter(pl.col("trial") != 2)
    assert (others["gap_s"] == 0.0).all() and (others["longest_gap_s"] < 0.07).all()


def test_gap_at_the_end_takes_the_end_from_the_fit():
    """The marker lost for the last 250 ms of trial 1: kept, end from the minimum-jerk fit."""
    s, truth = make_session(n_trials=2, seed=5, noise_m=0.0)
    tr = truth[0]
    hand = _without(s.hand, tr["end_s"] - 0.25, tr["end_s"] + 0.2)
    t = hand["time_ns"].to_numpy()
    last = t[t < round((tr["end_s"] - 0.25) * NS)][-1]
    df, m = build_reach([s._replace(hand=hand)], P)
    assert m["kept"] == 2 and sum(m["dropped"].values()) == 0
    assert m["end_source"] == {"hand": 1, "minimum_jerk": 1, "trial_end": 0, "label_arrival": 0}
    rows = df.filter(pl.col("trial") == 1).sort("fraction")
    assert rows.height == len(P.fractions)
    full = rows.row(-1, named=True)
    assert full["end_source"] == "minimum_jerk" and full["lost_at_end"]
    assert abs(full["end_ns"] / NS - tr["end_s"]) < 0.05  # s: the fit still knows the end
    assert full["staleness_s"] == pytest.approx((full["end_ns"] - last) / NS, abs=1e-9)
    assert 0.2 < full["staleness_s"] < 0.3 and full["gap_s"] == full["staleness_s"]
    np.testing.assert_allclose(
        [full["label_x"], full["label_y"], full["label_z"]], tr["label"], atol=1e-9)
    pts = np.array(full["traj"]).reshape(P.n_points, 3)
    ts = full["onset_ns"] / NS + np.linspace(0, full["t_obs_s"], P.n_points)
    assert np.abs(pts - _truth_path(tr, ts)).max() < 0.02  # m: held at the last seen position
    assert df.filter(pl.col("trial") == 2)["end_source"].unique().to_list() == ["hand"]


@pytest.mark.parametrize("events", [True, False])
def test_gap_at_the_end_without_a_fit(events: bool):
    """refine none, marker lost over the end: the end event, else when tool0 was at rest."""
    import dataclasses

    s, truth = make_session(n_trials=2, seed=5, noise_m=0.0)
    tr = truth[0]
    hand = _without(s.hand, tr["end_s"] - 0.25, tr["end_s"] + 0.2)
    t = hand["time_ns"].to_numpy()
    last = t[t < round((tr["end_s"] - 0.25) * NS)][-1]
    s = s._replace(hand=hand) if events else s._replace(hand=hand, trials=None)
    df, m = build_reach([s], dataclasses.replace(P, refine="none"))
    assert m["kept"] == 2 and sum(m["dropped"].values()) == 0
    row = df.filter((pl.col("trial") == 1) & (pl.col("fraction") == 1.0)).row(0, named=True)
    if events:
        assert row["end_source"] == "trial_end"
        ends = s.trials.filter((pl.col("trial") == 1) & (pl.col("event") == "end"))
        assert row["end_ns"] == ends["time_ns"][0]
    else:
        assert row["end_source"] == "label_arrival"
        assert last <= row["end_ns"] <= last + round(0.01 * NS)  # tool0 already at rest then
    np.testing.assert_allclose(  # the robot rests at its target: the label holds either way
        [row["label_x"], row["label_y"], row["label_z"]], tr["label"], atol=1e-9)


def test_trial_without_hand_is_dropped_and_counted():
    """No marker from before trial 2's start to after its end: that trial alone is dropped."""
    s, _ = make_session(n_trials=3, seed=1)
    ev = s.trials.filter(pl.col("trial") == 2)
    lo, hi = ev["time_ns"].min() / NS - 0.3, ev["time_ns"].max() / NS + 0.3
    df, m = build_reach([s._replace(hand=_without(s.hand, lo, hi))], P)
    assert m["dropped"]["no_hand_detections"] == 1 and sum(m["dropped"].values()) == 1
    assert m["kept"] == 2 and sorted(df["trial"].unique().to_list()) == [1, 3]
    assert df.height == 2 * len(P.fractions)
    _books_add_up(m)


def test_rows_that_cannot_be_built_say_why():
    """A 0.4 s gap with max_gap_s 0.3: parts ending in it are stale, parts spanning it too long."""
    import dataclasses

    p = dataclasses.replace(P, max_gap_s=0.3)
    s, truth = make_session(n_trials=1, seed=2, noise_m=0.0)
    tr = truth[0]
    r = Reach(1, round(tr["onset_s"] * NS), round(tr["end_s"] * NS))
    dur = tr["end_s"] - tr["onset_s"]
    g0 = tr["onset_s"] + 0.3 * dur
    hand = valid_hand(_without(s.hand, g0, g0 + 0.4))
    t = hand["time_ns"].to_numpy()
    before = t[t < round((tr["onset_s"] + 0.3 * dur) * NS)][-1]
    got = {}
    for f in p.fractions:
        w = trajectory(hand, r, f, p)
        stop = r.onset_ns + round(f * (r.end_ns - r.onset_ns))
        last_seen = t[t <= stop][-1]
        if stop <= before + 0.3 * NS and last_seen <= before:
            assert not isinstance(w, str), f
            assert w.staleness_s == pytest.approx((stop - last_seen) / NS)
            got[f] = "built"
        else:
            want = "hand_unseen_at_end" if last_seen == before else "gap_too_long"
            assert w == want, f
            got[f] = want
    assert set(got.values()) == {"built", "hand_unseen_at_end", "gap_too_long"}


def test_robot_moving_during_the_reach_is_flagged():
    s, truth = make_session(n_trials=2, seed=6)
    mid = round((truth[0]["onset_s"] + 0.3) * NS)
    ee = s.ee.with_columns(
        pl.when((pl.col("time_ns") > mid) & (pl.col("time_ns") < mid + NS // 5))
        .then(pl.col("x") + 0.05)
        .otherwise(pl.col("x"))
        .alias("x")
    )
    df, m = build_reach([s._replace(ee=ee)], P)
    moved = df.filter(pl.col("fraction") == 1.0).sort("trial")["robot_moved"].to_list()
    assert moved == [True, False] and m["robot_moved"] == 1


def test_stage_writes_identical_bytes_whatever_the_workers(tmp_path: Path):
    for name, seed in (("p01-reach", 7), ("p02-reach", 8)):
        s, _ = make_session(name, n_trials=2, seed=seed)
        (tmp_path / "interim" / name).mkdir(parents=True)
        s.trials.write_parquet(tmp_path / "interim" / name / "trials.parquet")
        for folder, df in (("hand_track", s.hand), ("head_pose", s.head), ("ee", s.ee)):
            (tmp_path / folder).mkdir(exist_ok=True)
            df.write_parquet(tmp_path / folder / f"{name}.parquet")
    outs = []
    for k in range(2):  # in this process, then the two sessions in two worker processes
        params = tmp_path / f"params{k}.yaml"
        params.write_text(
            f"reach_dataset:\n  n_points: 12\n  fractions: [0.5, 1.0]\n  workers: {k + 1}\n"
        )
        args = argparse.Namespace(
            params=params,
            interim=tmp_path / "interim",
            hand_track=tmp_path / "hand_track",
            head_pose=tmp_path / "head_pose",
            ee=tmp_path / "ee",
            output=tmp_path / f"reach{k}.parquet",
            metrics=tmp_path / f"m{k}.json",
        )
        assert run(args) == 0
        outs.append((args.output.read_bytes(), args.metrics.read_bytes()))
    assert outs[0] == outs[1]
    df = pl.read_parquet(tmp_path / "reach0.parquet")
    assert df.height == 2 * 2 * 2 and set(df["participant"]) == {"p01", "p02"}
    assert df["traj"].list.len().unique().to_list() == [36]
    assert json.loads(outs[0][1])["kept"] == 4
    write_table(df, "reach", tmp_path / "again.parquet")  # round trip through the schema


@pytest.mark.parametrize("events", [True, False])
def test_cut_agrees_with_the_simulators_truth(events: bool):
    """The simulator's own plans: reach onset and end (corrections included) within 100 ms."""
    from stages.sim.plan import PlanParams, plan_reach_session
    from stages.sim.session import participant_of as sim_participant

    rng = np.random.default_rng(21)
    n = 20
    plan = plan_reach_session(rng, sim_participant(21, 1), n, PlanParams(0.1, 0.3))
    th, te = np.arange(0, plan.t_end, 1 / 30), np.arange(0, plan.t_end, 1 / 125)
    pos = plan.hand_position(th) + rng.normal(0, 0.0015, (len(th), 3))  # hand_track's noise
    assert plan.robot is not None
    tool = plan.robot.tool0(te)
    hand = pl.DataFrame(
        {
            "time_ns": np.round(th * NS).astype(np.int64),
            "x": pos[:, 0],
            "y": pos[:, 1],
            "z": pos[:, 2],
            "detected": np.ones(len(th), bool),
            "rejected": np.zeros(len(th), bool),
            "reproj_err_px": np.zeros(len(th)),
        }
    )
    ee = pl.DataFrame(
        {
            "time_ns": np.round(te * NS).astype(np.int64),
            "x": tool[:, 0],
            "y": tool[:, 1],
            "z": tool[:, 2],
        }
    )
    ev = [
        (round(tr[k + "_s"] * NS), tr["trial"], k) for tr in plan.trials for k in ("start", "end")
    ]
    trials = pl.DataFrame(ev, schema=["time_ns", "trial", "event"], orient="row").with_columns(
        pl.lit(None, pl.Int64).alias("pose"), pl.lit(None, pl.Int64).alias("repetition")
    )
    s = SessionTables("p21-reach", trials if events else None, hand, pl.DataFrame(), ee)
    reaches, dropped, info = cut_reaches(s, valid_hand(hand), P)
    assert info["cut"] == ("events" if events else "speed") and not dropped
    assert len(reaches) == n
    err = np.array(
        [
            [r.onset_ns / NS - tr["onset_s"], r.end_ns / NS - tr["reach_end_s"]]
            for r, tr in zip(reaches, plan.trials, strict=True)
        ]
    )
    assert np.mean(np.all(np.abs(err) < 0.1, axis=1)) >= 0.95
    assert np.median(np.abs(err[:, 0])) < 0.01  # onset: 10 ms


def test_progress_counts_sessions_on_stderr(progress_lines: list[object],
                                           capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """Plain progress lines (not a terminal) count the sessions built, on stderr only."""
    import dataclasses

    a, _ = make_session(n_trials=4, seed=1)
    b, _ = make_session(n_trials=4, seed=2)
    build_reach([a, b._replace(session="p02-reach")], dataclasses.replace(P, workers=1))
    out = capsys.readouterr()
    assert out.out == ""
    lines = [x for x in out.err.splitlines() if x.startswith("reach_dataset: ")]
    assert [x.split(" (")[0] for x in lines] == [
        "reach_dataset: 1/2 sessions", "reach_dataset: 2/2 sessions"
    ]
