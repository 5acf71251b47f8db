"""The 1/fps grid (nearest sample, repeats and drops), LeRobot's statistics and their sum, and
the layout's refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stages.core.errors import ReachcastError
from stages.export import stats
from stages.export.grid import frame_books, grid_ns, nearest
from stages.export.layout import Episode, tasks_table, write_dataset


def test_the_grid_is_exact_integer_ns_from_the_start() -> None:
    g = grid_ns(1_000, 1_000 + 1_000_000_000, 30)
    assert g.size == 31 and g[0] == 1_000 and g[-1] == 1_000 + 1_000_000_000
    assert set(np.diff(g).tolist()) == {33_333_333, 33_333_334}
    assert grid_ns(5, 4, 30).size == 0


def test_nearest_counts_repeats_and_drops() -> None:
    grid = np.array([0, 100, 200, 300, 400])
    times = np.array([0, 90, 110, 310, 390])  # nothing near 200; two frames near 100
    idx, dist = nearest(times, grid)
    assert idx.tolist() == [0, 1, 2, 3, 4]  # 100: a tie, the earlier; 200: 110 nearer than 310
    books = frame_books(times, grid, idx, dist)
    assert books.repeated == 0 and books.dropped == 0 and books.max_gap_ns == 90
    idx2, dist2 = nearest(np.array([0, 90, 110, 400]), grid)
    assert idx2.tolist() == [0, 1, 2, 3, 3]
    b2 = frame_books(np.array([0, 90, 110, 400]), grid, idx2, dist2)
    assert (b2.repeated, b2.dropped) == (1, 0)
    idx3, dist3 = nearest(np.array([0, 40, 60, 100, 200, 300, 400]), grid)
    b3 = frame_books(np.array([0, 40, 60, 100, 200, 300, 400]), grid, idx3, dist3)
    assert (b3.repeated, b3.dropped) == (0, 2)  # 40 and 60 are shown by no slot
    assert nearest(np.array([], np.int64), grid)[0].tolist() == [-1] * 5


def test_ties_go_to_the_earlier_frame() -> None:
    idx, _ = nearest(np.array([0, 100]), np.array([50]))
    assert idx.tolist() == [0]


def test_aggregate_matches_the_stats_of_all_frames() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(3.0, 2.0, size=(20, 3))
    got = stats.aggregate([stats.vector_stats(a), stats.vector_stats(b)])
    both = np.concatenate([a, b])
    assert got["mean"] == pytest.approx(both.mean(axis=0))
    assert got["std"] == pytest.approx(both.std(axis=0))
    assert got["min"] == pytest.approx(both.min(axis=0)) and got["count"].tolist() == [70]


def test_stats_ignore_nan_and_image_stats_are_per_channel_in_0_1() -> None:
    s = stats.vector_stats(np.array([[1.0, np.nan], [3.0, np.nan], [np.nan, np.nan]]))
    assert s["mean"].tolist() == [2.0, 0.0] and s["count"].tolist() == [3]
    img = np.zeros((2, 4, 4, 3), np.uint8)
    img[..., 0] = 255
    s = stats.image_stats(img, 10)
    assert s["mean"].shape == (3, 1, 1) and s["mean"].ravel().tolist() == [1.0, 0.0, 0.0]
    assert s["count"].tolist() == [10]


def test_a_feature_name_with_a_slash_is_refused(tmp_path: Path) -> None:
    ep = Episode("t", {"observation/state": np.zeros((2, 1), np.float32)}, {})
    with pytest.raises(ReachcastError, match="may not contain '/'"):
        write_dataset(tmp_path, fps=30, features={"observation/state": {
            "dtype": "float32", "shape": [1], "names": None}}, episodes=[ep], videos={},
            image_stats={}, robot_type=None)


def test_the_task_table_carries_pandas_index_metadata() -> None:
    import json

    t = tasks_table({"b": 1, "a": 0})
    meta = json.loads(t.schema.metadata[b"pandas"])
    assert meta["index_columns"] == ["task"] and t.column("task").to_pylist() == ["a", "b"]


def test_a_repetition_that_spans_a_glove_gap_is_one_episode_per_piece() -> None:
    """motion_dataset keeps a repetition across a glove gap (issue 28), its pieces numbered in
    `segment`; a LeRobot episode lies on one exact grid, so each piece is an episode."""
    import polars as pl

    from stages.export.episodes import motion_episodes, motion_fps
    from stages.kinematics.rokoko import SHADOW_JOINTS

    times = [0, 100, 200, 800, 900, 1000, 1100]  # ms: a 600 ms glove gap after the third step
    motion = pl.DataFrame({
        "session": ["p01-poses"] * 7, "participant": ["p01"] * 7, "pose": [1] * 7,
        "repetition": [1] * 7, "step": list(range(7)), "segment": [0, 0, 0, 1, 1, 1, 1],
        "time_ns": [t * 1_000_000 for t in times],
        **{j: [float(k) for k in range(7)] for j in SHADOW_JOINTS}})  # fmt: skip
    assert motion_fps(motion) == 10
    norm = {"mean": dict.fromkeys(SHADOW_JOINTS, 0.0), "std": dict.fromkeys(SHADOW_JOINTS, 1.0)}
    eps, dropped = motion_episodes(motion, norm, {}, max_frame_gap_s=0.2)
    assert not dropped
    assert [e.episode.meta["reachcast/segment"] for e in eps] == [0, 1]
    first, second = (e.episode.columns["observation.state"][:, 0].tolist() for e in eps)
    assert first == [0.0, 1.0, 2.0] and second == [3.0, 4.0, 5.0, 6.0]
    # the last step of each piece holds its own angles: no action reaches across the gap
    assert eps[0].episode.columns["action"][:, 0].tolist() == [1.0, 2.0, 2.0]
