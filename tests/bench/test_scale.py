"""The scale table: wall time per cell from bench figures, the bound named, the README's markers."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import pytest

from stages.bench.scale import BEGIN, END, Assumptions, cell, costs, main, put_in_readme, table
from stages.core.errors import ReachcastError

RATES = {"fps": 30.0, "glove_rate_hz": 100.0, "joint_rate_hz": 125.0}
BENCH = {"benchmarks": {
    "vision": {"cores_available": 2, "head_pose": {"stage_fps_per_core": 100.0},
               "hand_track": {"stage_1_worker_fps": 1000.0}},
    "ingest": {"ingest_mb_per_s": 100.0},
    "glove_parse": {"parse_convert_frames_per_s": 10000.0},
    "kinematics_fk": {"ee_table_configs_per_s": 1e6},
    "executor": {"recording_cpu_s": 60.0, "recording_length_s_mean": 270.0,
                 "recording_mb_per_hour": 6500.0, "sample_recorded_s": 1800.0,
                 "ray_overhead_per_task_s": 1.5, "ray_startup_s": 0.7},
    "repro": {"from_scratch": True, "stage_s": {
        "sample": 100.0, "head_pose": 300.0, "ingest": 10.0, "reach_dataset": 20.0,
        "train_motion@gru": 50.0, "train_motion@lstm": 40.0, "report": 10.0}},
    "training": {"train_total_s": 60.0},
}}  # fmt: skip


def test_per_hour_costs_follow_the_measured_figures() -> None:
    c = costs(BENCH, RATES)
    assert c.core_s["head pose"] == pytest.approx(3600 * 60 / 270)  # the executor's sessions
    assert c.core_s["hand track"] == pytest.approx(108.0)  # 108,000 frames at 1,000 /s
    assert c.core_s["ingest"] == pytest.approx(65.0)  # 6,500 MB at 100 MB/s
    assert c.core_s["glove"] == pytest.approx(36.0) and c.core_s["ee labels"] == 0.45
    # all-session: every stage but the sample and the five per-recording ones, over 0.5 h
    assert c.all_session_s == pytest.approx(120.0 / 0.5) and c.all_session_top == "train_motion"
    assert (c.ray_task_s, c.ray_stage_s) == (1.5, 0.7)
    no_executor = copy.deepcopy(BENCH)
    del no_executor["benchmarks"]["executor"]["recording_length_s_mean"]
    assert costs(no_executor, RATES).core_s["head pose"] == pytest.approx(1080.0)  # 100 fps
    training_only = copy.deepcopy(BENCH)
    training_only["benchmarks"]["repro"]["from_scratch"] = False  # a partial run: not a cost
    c2 = costs(training_only, RATES)
    assert c2.all_session_s == pytest.approx(120.0) and c2.all_session_top == "training"


def test_cells_name_their_bound_and_ray_costs_only_beyond_one_node() -> None:
    a = Assumptions(storage_read_mb_s=1e9, node_read_mb_s=1e9)
    c = dataclasses.replace(costs(BENCH, RATES), all_session_s=24.0)  # 12 s for the sample
    work_h = sum(c.core_s.values())  # core-seconds per recorded hour
    wall, bound = cell(1000, 1, c, a)  # 6,000 ten-minute recordings on 16 cores, no Ray
    assert bound == "per-frame compute, head pose"
    assert wall == pytest.approx(375 * work_h / 6 + 1000 * 24.0)  # 375 waves, then all-session
    wall64, _ = cell(1000, 64, c, a)  # 6000 / 1024 -> 6 waves, each task paying Ray's 1.5 s
    assert wall64 == pytest.approx(6 * (work_h / 6 + 5 * 1.5) + 5 * 0.7 + 1000 * 24.0)
    walls = [cell(100, n, c, a)[0] for n in (1, 4, 16, 64)]  # 600 recordings
    assert walls == sorted(walls, reverse=True) and walls[0] > walls[1]
    # 6 recordings fit one node's cores: more nodes only add Ray's overhead
    assert cell(1, 4, c, a)[0] - cell(1, 1, c, a)[0] == pytest.approx(5 * 1.5 + 5 * 0.7)
    slow = Assumptions(storage_read_mb_s=10.0)
    assert cell(10, 4, c, slow)[1] == "reading the files"  # 5 x 65 GB at 10 MB/s
    assert cell(10, 64, c, a)[1] == "all-session stages, train_motion"  # 240 s > one wave's 180 s
    assert cell(1000, 1, costs(BENCH, RATES), a)[1] == "all-session stages, train_motion"


def test_the_table_says_what_is_measured_and_what_is_assumed() -> None:
    text = table(BENCH, RATES)
    assert text.count("\n| ") == 5 and "1,000 h" in text and "6.5 TB" in text
    assert "64 nodes (1024 cores, shared FS or DVC remote)" in text
    assert "1 node (16 cores, local disk)" in text
    assert "the last from-scratch make repro" in text and "0.50 h recorded" in text
    assert "Assumed (flags of `Assumptions`, not measured here): cores_per_node 16" in text
    missing = copy.deepcopy(BENCH)
    del missing["benchmarks"]["repro"], missing["benchmarks"]["training"]
    text = table(missing, RATES)
    assert "not in bench.json (make repro, then make bench), so left out of every cell" in text
    assert "all-session stages," not in text.split("\n\n")[0]  # no cell is bounded by them


def test_missing_figures_and_markers_are_errors(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ReachcastError, match="run `make bench`"):
        table({"benchmarks": {}}, RATES)
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{BEGIN}\nold\n{END}\nb\n")
    put_in_readme(readme, "new")
    assert readme.read_text() == f"a\n{BEGIN}\nnew\n{END}\nb\n"
    readme.write_text("no markers\n")
    with pytest.raises(ReachcastError, match="markers"):
        put_in_readme(readme, "new")
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"benchmarks": {"vision": {}}}))
    assert main(["--bench", str(bench)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: bench.json lacks a figure")
