"""The kinematics benchmarks measure what they claim, on small inputs."""

from __future__ import annotations

from stages.bench.kinematics import bench_fk, bench_glove, sample_frames


def test_bench_fk_small() -> None:
    out = bench_fk(2000, repeats=1)
    assert out["configs"] == 2000 and out["fk_configs_per_s"] > 0
    assert out["max_abs_diff_fk_vs_dh_m"] < 1e-9 and out["max_abs_diff_fk_vs_pinocchio_m"] < 1e-12


def test_bench_glove_small() -> None:
    frames = sample_frames(40)
    out = bench_glove(frames, repeats=1)
    assert out["frames"] == out["frames_kept"] == 40 and out["frames_dropped"] == 0
    assert out["ratio_to_json_loads"] > 0
