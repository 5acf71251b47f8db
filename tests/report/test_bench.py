"""The report's benchmark tables: our figure beside its same-run reference, target, met or not."""

from __future__ import annotations

from stages.report.bench import AREAS, bench_tables, rows_of

BENCH = {
    "machine": {"cpus": 2},
    "benchmarks": {
        "ingest": {"ingest_mb_per_s": 143.6, "reference_mb_per_s": 161.1,
                   "throughput_ratio": 0.891, "throughput_ratio_target": 0.8,
                   "ingest_peak_rss_mb": 600.0, "peak_rss_target_mb": 500},
        "vision": {"head_pose": {"stage_2_core_fps_projected_sample_recording": 212.0}},
        "kinematics_fk": {"max_abs_diff_fk_vs_pinocchio_m": 3.3e-16},
    },
}  # fmt: skip


def test_each_row_shows_ours_reference_ratio_target_and_whether_met() -> None:
    rows = rows_of(BENCH, AREAS["Reading recordings"])
    assert rows[0] == ("ingest throughput (1 GB recording)", "143.6 MB/s",
                       "161.1 MB/s (mcap&#x27;s decode loop)", "0.891 x", "≥ 0.8 x",
                       '<span class="met">met</span>')  # fmt: skip
    assert rows[1][4:] == ("≤ 500 MB", '<span class="unmet">not met</span>')  # 600 MB > 500
    assert len(rows) == 2  # figures the bench did not produce are left out, not guessed
    vision = rows_of(BENCH, AREAS["Vision"])
    assert vision == [("head pose on 2 idle cores, from CPU-seconds (a sample recording)",
                       "212 frames/s", "–", "–", "≥ 250 frames/s",
                       '<span class="unmet">not met</span>')]  # fmt: skip
    fk = rows_of(BENCH, AREAS["Kinematics"])
    assert fk[0][1] == "3.30e-16 m" and fk[0][5] == '<span class="met">met</span>'


def test_tables_only_for_areas_with_figures() -> None:
    html = bench_tables(BENCH)
    assert "<h3>Reading recordings</h3>" in html and "<h3>Models</h3>" not in html
    assert html.count("<table") == 3 and "cpus 2" in html


def test_stage_time_chart_draws_each_stage_longest_first() -> None:
    bench = {"benchmarks": {"repro": {"total_s": 655.0, "target_s": 600.0,
                                      "stage_s": {"ingest": 30.0, "sample": 120.5,
                                                  "train@gru": 61.25}}}}
    html = bench_tables(bench)
    first = rows_of(bench, AREAS["First run"])
    assert first[0][1] == "655 s"
    assert first[0][4:] == ("≤ 600 s", '<span class="unmet">not met</span>')
    assert "Where a first run" in html and html.count('<g class="bar">') == 3
    order = [html.index(f">{s}</text>") for s in ("sample", "train@gru", "ingest")]
    assert order == sorted(order)  # longest first
    assert "<title>sample: 120.5 seconds" in html and "655 s in all" in html
    # bars scale to the last tick (150 s here) over the 475 px plot: 120.5 s is 381.58 px
    assert ">150</text>" in html and 'width="381.58" height="16"' in html


def test_no_stage_chart_without_a_repro_record() -> None:
    assert "Where a first run" not in bench_tables(BENCH)
