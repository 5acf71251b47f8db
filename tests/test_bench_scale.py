"""The scale table: wall time per cell from bench figures, the bound named, the README's markers."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.bench_scale import BEGIN, END, Assumptions, cell, per_hour, put_in_readme, table
from stages.core.errors import ReachcastError

BENCH = {"benchmarks": {
    "vision": {"cores_available": 2, "head_pose": {"stage_fps_per_core": 100.0},
               "hand_track": {"stage_1_worker_fps": 1000.0}},
    "ingest": {"ingest_mb_per_s": 100.0},
    "glove_parse": {"parse_convert_frames_per_s": 10000.0, "frame_bytes_mean": 10000.0},
    "kinematics_fk": {"ee_table_configs_per_s": 1e6},
    "training": {"train_total_s": 60.0},
}}  # fmt: skip


def test_per_hour_costs_follow_the_measured_rates() -> None:
    a = Assumptions(jpeg_kb=50.0, joint_bytes=0.0)
    c = per_hour(BENCH, a)
    assert c["head_pose"] == pytest.approx(108000 / 100.0)  # 30 fps for an hour
    assert c["hand_track"] == pytest.approx(108.0)
    assert c["glove"] == pytest.approx(36.0)
    assert c["mb"] == pytest.approx((2 * 108000 * 50e3 + 360000 * 1e4) / 1e6)  # 14,400 MB
    assert c["ingest"] == pytest.approx(144.0)


def test_cells_name_their_bound_and_more_nodes_never_take_longer() -> None:
    a = Assumptions(sample_hours=0.5, storage_read_mb_s=1e9, node_read_mb_s=1e9)
    c = per_hour(BENCH, a)
    work_h = sum(v for k, v in c.items() if k != "mb")  # core-seconds per hour
    wall, bound = cell(1000, 1, c, 0.0, a)  # 6,000 ten-minute recordings on 16 cores
    assert bound == "per-frame compute"
    assert wall == pytest.approx(375 * work_h / 6)  # 6000 / 16 = 375 waves of one recording each
    wall64, _ = cell(1000, 64, c, 0.0, a)
    assert wall64 == pytest.approx(6 * work_h / 6)  # 6000 / 1024 -> 6 waves
    slow = Assumptions(storage_read_mb_s=10.0)
    assert cell(10, 4, per_hour(BENCH, slow), 0.0, slow)[1] == "reading the files"
    assert cell(10, 4, c, 120.0 / 0.5, a)[1] == "all-session stages"  # 60 s train / 0.5 h
    text = table(BENCH)
    assert text.count("\n| ") == 5 and "1,000 h" in text and "64 nodes (1024 cores)" in text
    assert "bench training.train_total_s" in text


def test_missing_figures_and_markers_are_errors(tmp_path: Path) -> None:
    with pytest.raises(ReachcastError, match="run `make bench`"):
        table({"benchmarks": {}})
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{BEGIN}\nold\n{END}\nb\n")
    put_in_readme(readme, "new")
    assert readme.read_text() == f"a\n{BEGIN}\nnew\n{END}\nb\n"
    readme.write_text("no markers\n")
    with pytest.raises(ReachcastError, match="markers"):
        put_in_readme(readme, "new")
