"""The HTML report: contents, escaping, determinism, missing inputs, and --against a revision."""

from __future__ import annotations

import argparse
import html
import json
import math
import re
import subprocess
from pathlib import Path

import polars as pl
import pytest

from stages import cli
from stages.cli import main
from stages.pipeline import report
from stages.plots.scatter3d import SCRIPT, project
from stages.plots.svg import heatmap, line_chart, nice_ticks, num
from stages.report.inputs import gather
from stages.report.sections import diff_rows

EVIL = "<script>alert(1)</script>"
FRACTIONS = [round(0.1 * i, 1) for i in range(1, 11)]
HORIZONS = ["100", "200", "300", "400", "500"]
SETTINGS = ["poses1", "poses1-2", "poses1-3", "poses1-4", "poses1-5"]
# Model names and file layouts as stages/pipeline/evaluate.py writes them.
DIFFICULTY = (("never_lost", 0.8, 15), ("gap_bridged", 1.5, 12), ("lost_at_end", 2.5, 3))
REACH_MODELS = {"gaze_mlp": 30.0, "traj_mlp": 2.0, "fusion_mlp": 3.0, "last_point": 12.0}
FORECASTERS = {"zero_velocity": 20.0, "var": 14.0, "stable_var": 15.0, "gru": 11.0}


def _reach_metrics(name: str, base: float) -> dict:
    """Metrics of one reach model in evaluate's format: error falls as more is observed."""
    protos = {}
    for k, proto in enumerate(("seed", "lpo")):
        fr = {}
        for f in FRACTIONS:
            mean = round(base * (1.6 - f) * (1 + 0.3 * k), 4)
            fr[f"{f:.1f}"] = {
                "train": {"mean_cm": round(mean * 0.6, 4), "max_cm": round(mean * 2.1, 4),
                          "mean_cm_ci95": [round(mean * 0.5, 4), round(mean * 0.7, 4)], "n": 9},
                "test": {"mean_cm": mean, "max_cm": round(mean * 3.2, 4), "n": 3,
                         "mean_cm_ci95": [round(mean * 0.9, 4), round(mean * 1.1, 4)],
                         "per_participant_mean_cm": {EVIL: mean}},
            }
        protos[proto] = {"fractions": fr, "difficulty": {
            k: {"all": {**v["test"], "n": 30},
                **{g: {"mean_cm": round(v["test"]["mean_cm"] * m, 4), "n": c,
                       "mean_cm_ci95": [round(v["test"]["mean_cm"] * m * 0.9, 4),
                                        round(v["test"]["mean_cm"] * m * 1.1, 4)]}
                   for g, m, c in DIFFICULTY},
                "head_turned": {"n": 0}}
            for k, v in fr.items()}}
    return {"problem": "reach", "model": name, "baseline": name == "last_point",
            "protocols": protos}


def _forecast_metrics(name: str, base: float) -> dict:
    """Metrics of one forecaster: MAE grows with horizon and with the number of poses."""
    settings = {}
    for i, s in enumerate(SETTINGS):
        mae = {h: round(base * (0.4 + 0.15 * j) * (1 + 0.05 * i), 3)
               for j, h in enumerate(HORIZONS)}
        settings[s] = {"mae_deg": mae, "n_origins": 40, "n_sequences": 4,
                       "mae_vs_zero_velocity": {h: round(base / 20.0, 3) for h in HORIZONS},
                       "fingertip_mm": {h: round(v * 1.7, 3) for h, v in mae.items()}}
        if "var" in name:
            settings[s]["spectral_radius"] = round((0.7 if "stable" in name else 1.5) - 0.05 * i,
                                                   3)
    m = {"problem": "forecast", "model": name, "baseline": name == "zero_velocity",
         "protocols": {"seed": {"settings": settings}}}
    if "var" in name:
        m["spectral_radius"] = {s: settings[s]["spectral_radius"] for s in SETTINGS}
    return m


def write_fixture(root: Path, *, participant: str = EVIL, n_points: int = 24) -> None:
    """Write small but realistically shaped pipeline outputs under `root`."""
    met = root / "reports" / "metrics"
    met.mkdir(parents=True)
    for name, base in REACH_MODELS.items():
        (met / f"{name}.json").write_text(json.dumps(_reach_metrics(name, base)))
        recs = []
        for i in range(n_points):
            a = [0.3 + 0.02 * i, -0.2 + 0.015 * (i % 7), 0.1 + 0.01 * (i % 5)]
            e = base / 100 * math.sin(i + 1)
            recs.append({"protocol": "seed", "split": "test", "fraction": 1.0, "key": f"s/{i}",
                         "actual_x": a[0], "actual_y": a[1], "actual_z": a[2],
                         "pred_x": a[0] + e, "pred_y": a[1] - e / 2, "pred_z": a[2] + e / 3})
        plots = root / "reports" / "plots" / name
        plots.mkdir(parents=True)
        (plots / "endpoints.json").write_text(json.dumps(recs))
        gap = [{"protocol": p, "fraction": 1.0, "gap_lo_s": lo, "gap_hi_s": lo + 0.1,
                "mean_gap_s": lo + 0.05, "mean_cm": round(base * (1 + lo), 4), "ci_lo": 0.0,
                "ci_hi": 99.0, "n": 5} for p in ("seed", "lpo") for lo in (0.0, 0.2, 0.4)]
        (plots / "error_vs_gap.json").write_text(json.dumps(gap))
        if name == "last_point":
            continue  # a baseline: nothing trained, no loss
        loss = [{"epoch": e + 1, "train": 1.0 / (e + 1), "test": 1.3 / (e + 1) + 0.01}
                for e in range(40)]
        (plots / "loss.json").write_text(json.dumps(loss))
        hist = {f"seed/seed/f{round(f * 100):03d}": {"train": [1.0 / (e + 1) for e in range(30)],
                                                     "val": [], "test": []} for f in FRACTIONS}
        (root / "data" / "models" / name).mkdir(parents=True)
        (root / "data" / "models" / name / "history.json").write_text(json.dumps(hist))
    for name, base in FORECASTERS.items():
        (met / f"{name}.json").write_text(json.dumps(_forecast_metrics(name, base)))
    (met / "reach_dataset.json").write_text(json.dumps(
        {"trials_in": 12, "kept": 11, "dropped": {"no_label": 1, "gaze_missing": 0}, "rows": 108,
         "participants": {participant: {"trials_in": 12, "kept": 11}},
         "fractions": {"0.1": {"kept": 9, "dropped": {"too_few_hand_samples": 2}},
                       "1.0": {"kept": 11, "dropped": {"too_few_hand_samples": 0}}},
         "end_source": {"hand": 10, "minimum_jerk": 1, "trial_end": 0, "label_arrival": 0}}))
    session = "s01"
    (root / "data" / "interim" / session).mkdir(parents=True)
    (root / "data" / "interim" / session / "manifest.json").write_text(json.dumps({
        "session": session, "recording": f"data/raw/{session}.mcap",
        "roles": {"face_image": {"topic": f"/cam{EVIL}", "msgtype": "sensor_msgs/msg/Image",
                                 "messages": 301, "rows": 300, "dropped": {"corrupt JPEG": 1},
                                 "out_of_order": 0, "duplicates": 0, "rate_hz": 30.0, "gaps": 0},
                  "glove": {"topic": "/glove/rokoko", "messages": 1000, "rows": 1000,
                            "dropped": {}, "out_of_order": 2, "duplicates": 1, "rate_hz": 100.0}},
        "roles_missing": ["hand_image"], "other_topics": {},
        "roles_undecodable": {"joints": {"topic": "/joint_states", "encoding": "protobuf"}},
        "salvage": {"damaged": True, "truncated": False, "messages_read": 1459,
                    "skipped_chunks": 2, "skipped_by_reason": {"crc_mismatch": 2},
                    "lost_time_ranges": [[5, 9]], "bytes_unread": 4108, "bytes_total": 90000,
                    "problems": [], "problems_total": 0}}))
    feats = root / "data" / "features" / "head_pose"
    feats.mkdir(parents=True)
    (feats / f"{session}.metrics.json").write_text(json.dumps(
        {"rows_in": 300, "rows_kept": 299, "dropped": {"corrupt_jpeg": 1}}))
    ds = root / "data" / "datasets"
    ds.mkdir(parents=True)
    pl.DataFrame({"session": [session] * 4, "participant": [participant] * 4,
                  "trial": [1, 1, 2, 2], "fraction": [0.5, 1.0, 0.5, 1.0]}
                 ).write_parquet(ds / "reach.parquet")
    pl.DataFrame({"session": [session] * 3, "participant": ["p02"] * 3, "pose": [1, 1, 2],
                  "repetition": [1, 1, 1]}).write_parquet(ds / "hand_motion.parquet")
    (root / "dvc.lock").write_text(
        "schema: '2.0'\nstages:\n  ingest:\n    cmd: x\n    outs:\n    - path: data/interim\n"
        "      hash: md5\n      md5: 0123456789abcdef0123456789abcdef.dir\n      size: 42\n"
        "      nfiles: 3\n")
    (root / "params.yaml").write_text(f"report:\n  title: test report\nsample:\n  note: '{EVIL}'\n")
    lat = {n: {"p50": 0.2 + i, "p99": 0.4 + i, "mean": 0.25 + i, "target_p99_ms": 1.0}
           for i, n in enumerate(("gru", "var"))}
    (root / "reports" / "bench.json").write_text(json.dumps(
        {"machine": {"cpus": 2, "platform": "linux"},
         "benchmarks": {"models_latency": {**lat, "bench_wall_s": 0.5, "peak_rss_mb": 300.0}}}))


def build(root: Path, *extra: str) -> str:
    """Run the report command's module on `root` and return the page."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--params")
    cli.configure("report", parser)
    args = parser.parse_args(["--params", str(root / "params.yaml"), "--root", str(root), *extra])
    assert report.run(args) == 0
    against = "--against" in extra
    return (root / "reports" / ("compare" if against else "") / "index.html").read_text()


@pytest.fixture
def page(tmp_path: Path) -> str:
    write_fixture(tmp_path)
    return build(tmp_path)


def test_page_carries_thesis_and_our_numbers(page: str) -> None:
    """Table 5.1's published numbers sit beside ours, per protocol; every section is filled."""
    for v in ("41.2", "109.8", "7.98", "48.3", "37", "14.8"):
        assert f'<td class="n seed">{v}</td>' in page
    # traj_mlp, seed protocol, fraction 1.0: test mean = 2.0 * 0.6 = 1.2 cm, CI [1.08, 1.32]
    assert '<td class="n">1.2 <span class="ci">[1.08, 1.32]</span></td>' in page
    assert "leave one participant out (lpo)" in page
    seed_table = page.split("random split (seed)</h3>")[1].split("</thead>")[0]
    assert re.findall(r"<th>(.*?)</th>", seed_table) == [
        "Errors", "thesis Gaze-EE", "gaze_mlp", "thesis Traj-EE", "traj_mlp",
        "thesis Gaze, Traj-EE", "fusion_mlp", "last_point"]  # Table 5.1's order, then baselines
    assert page.count('data-figure="endpoints-') == len(REACH_MODELS)
    assert page.count('data-figure="mae-seed-') == len(FORECASTERS)
    assert page.count('data-figure="loss-') == len(REACH_MODELS) - 1  # baselines have no loss
    spectral = page.split('id="spectral"')[1].split("</section>")[0]
    assert '<td class="n seed">1.73</td>' in spectral  # the report's Table 3
    assert '<td class="n">1.5</td>' in spectral  # ours
    assert "Not available" not in page.split('id="against"')[0].split('id="bench"')[0]
    assert "0123456789abcdef0123456789abcdef.dir" in page
    assert "no_label: 1" in page and "corrupt JPEG: 1" in page
    assert "damaged recording, salvaged" in page
    assert "1459 message(s) read; 2 chunk(s) skipped (crc_mismatch 2)" in page
    assert "unknown message encoding" in page and "protobuf" in page


def test_trials_kept_and_errors_by_difficulty(page: str) -> None:
    """Trials in/kept per participant and fraction; each group's error, CI and n per model."""
    t51 = page.split('id="reach-table"')[1].split("</section>")[0]
    assert "Computed on the 11 of 12 trials the reach dataset kept" in t51
    assert re.search(r"<td>Test rows \(n\)</td>(<td[^>]*>[^<]*</td>)+", t51)
    assert t51.count('<td class="n">3</td>') >= len(REACH_MODELS)  # test n beside each model
    trials = page.split('id="trials"')[1].split("</section>")[0]
    assert "11 of 12 trials kept; trials dropped: no_label: 1." in trials
    assert f"<td>{html.escape(EVIL)}</td><td class=\"n\">12</td><td class=\"n\">11</td>" \
        in trials  # escaped participant id
    assert "too_few_hand_samples: 2" in trials and "minimum_jerk: 1" in trials
    diff = page.split('id="difficulty"')[1].split("</section>")[0]
    # traj_mlp, seed, fraction 1.0: all = 1.2 cm; lost at the end = 2.5 x 1.2 = 3 cm, n 3
    assert '1.2 <span class="ci">[1.08, 1.32]</span> (n 30)' in diff
    assert '3 <span class="ci">[2.7, 3.3]</span> (n 3)' in diff
    assert "– (n 0)" in diff  # no head turned past 45 degrees: said, not hidden
    assert diff.count('data-figure="gap-') == 2


def test_latency_comes_from_bench_not_from_the_metrics(tmp_path: Path) -> None:
    """The latency table reads reports/bench.json and says so; metrics never carry a timing."""
    write_fixture(tmp_path)
    latency = build(tmp_path).split('id="latency"')[1].split("</section>")[0]
    assert "<code>make bench</code> on 2 CPUs (linux)" in latency
    assert "<code>reports/bench.json</code>" in latency and "reports/perf/" in latency
    rows = re.findall(r"<tr><td>(\w+)</td>(.*?)</tr>", latency)
    assert [r[0] for r in rows] == ["gru", "var"]  # bench_wall_s and peak_rss_mb are no models
    assert re.findall(r'<td class="n">([\d.]+)</td>', rows[1][1]) == ["1.2", "1.4", "1.25", "1"]
    (tmp_path / "reports" / "bench.json").unlink()
    assert "Not available: no forecaster latency in reports/bench.json" in build(tmp_path)


def test_page_names_no_commit_and_not_its_own_hash(tmp_path: Path) -> None:
    """A commit or the previous page's hash on the page would change its bytes on every re-run."""
    write_fixture(tmp_path)
    with (tmp_path / "dvc.lock").open("a") as f:
        f.write("  report:\n    cmd: y\n    outs:\n    - path: reports/index.html\n"
                "      hash: md5\n      md5: ffffeeeeddddccccbbbbaaaa99998888\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "add", "dvc.lock")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    first = build(tmp_path)
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "two",
         "--allow-empty")
    assert build(tmp_path) == first
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True,
                          text=True, check=True).stdout.strip()
    assert head[:12] not in first and "ffffeeeeddddccccbbbbaaaa99998888" not in first
    assert "0123456789abcdef0123456789abcdef.dir" in first


def test_strings_from_recordings_are_escaped(page: str) -> None:
    """A participant or topic named like a script tag is shown as text, never run."""
    assert EVIL not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    scripts = re.findall(r"<script\b[^>]*>", page)
    assert scripts.count("<script>") == 1  # ours, at the end
    assert all(s == "<script>" or 'type="application/json"' in s for s in scripts)


def test_offline_and_csp(page: str) -> None:
    """No URL leaves the page, and the CSP pins the one inline script by hash."""
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert all(h.startswith("#") or re.fullmatch(r"sessions/[\w.-]+\.html", h)  # session pages
               for h in re.findall(r'href="([^"]*)"', page))
    assert "default-src 'none'" in page
    assert report._csp_hash(SCRIPT) in page and f"<script>{SCRIPT}</script>" in page
    assert "@media print" in page


def test_same_inputs_same_bytes(tmp_path: Path) -> None:
    """Two runs over the same inputs, in two folders, write the same bytes."""
    a, b = tmp_path / "a", tmp_path / "b"
    write_fixture(a)
    write_fixture(b)
    assert build(a) == build(a) == build(b)


def test_missing_inputs_are_noted(tmp_path: Path) -> None:
    """An empty folder still gives a page, with a 'not available' note for each missing piece."""
    (tmp_path / "params.yaml").write_text("report: {}\n")
    text = build(tmp_path)
    for what in ("no reach model metrics", "no ingest manifests", "no forecasting model",
                 "no dvc.lock", "no loss history"):
        assert f"Not available: {what}" in text
    assert "<figure" not in text


def test_unreadable_metrics_are_listed(tmp_path: Path) -> None:
    """A corrupt metrics file is named on the page instead of stopping the report."""
    write_fixture(tmp_path)
    (tmp_path / "reports/metrics/gru.json").write_text("{not json")
    text = build(tmp_path)
    assert "reports/metrics/gru.json: cannot read" in text and 'class="problems"' in text


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", *args], cwd=root, check=True, capture_output=True)


def test_against_revision_shows_deltas(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """--against REV reads that revision's metrics with git show and lists what moved."""
    write_fixture(tmp_path)
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "add", "reports/metrics")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "base")
    path = tmp_path / "reports/metrics/traj_mlp.json"
    m = json.loads(path.read_text())
    m["protocols"]["seed"]["fractions"]["1.0"]["test"]["mean_cm"] = 1.5  # was 1.2
    path.write_text(json.dumps(m))
    text = build(tmp_path, "--against", "HEAD")
    # the comparison goes beside the stage's output, never over it: `dvc status` stays clean
    assert not (tmp_path / "reports" / "index.html").exists()
    assert (tmp_path / "reports" / "compare" / ".gitignore").read_text() == "*\n"
    section = text.split('id="against"')[1].split("</section>")[0]
    assert "protocols.seed.fractions.1.0.test.mean_cm" in section
    assert ('<td class="n">1.2</td><td class="n">1.5</td><td><span class="up">+0.3</span></td>'
            in section)
    assert section.count("<tr>") == 2  # header + the one changed metric of traj_mlp
    assert section.count("No metric changed.") == len(REACH_MODELS) + len(FORECASTERS) - 1
    assert main(["report", "--params", str(tmp_path / "params.yaml"), "--root", str(tmp_path),
                 "--against", "no-such-rev"]) == 1
    assert "error: --against no-such-rev: not a git revision" in capsys.readouterr().err


def test_diff_rows_and_number_format() -> None:
    """Flattened metric paths pair up; numbers format without trailing zeros or '-0'."""
    rows = diff_rows({"a": {"b": 1.0, "c": [1, 2]}, "g": 1}, {"a": {"b": 1.0, "c": [1, 3]}, "d": 4})
    assert rows == [("a.c[1]", 2.0, 3.0, 1.0), ("d", None, 4.0, None), ("g", 1.0, None, None)]
    assert [num(1.5), num(2.0), num(-0.001), num(1.23456, 3)] == ["1.5", "2", "0", "1.235"]
    assert nice_ticks(0.0, 9.3) == [0, 2.5, 5.0, 7.5, 10.0]


def test_figures_empty_without_data_and_heatmap_marks_gaps() -> None:
    """No finite point gives no figure; a missing heatmap cell reads 'n/a' and keeps the grid."""
    assert line_chart([], title="t", x_label="x", y_label="y") == ""
    svg = heatmap([[1.0, None], [2.0, 3.0]], rows=["1", "1,2"], cols=["100", "200"], title="t",
                  row_title="poses", col_title="ms", unit="deg", vmin=1.0, vmax=3.0)
    assert svg.count("<rect") == 4 and svg.count(">n/a<") == 1
    assert "#440154" in svg and "#fde725" in svg  # vmin and vmax ends of viridis


def test_projection_matches_the_script() -> None:
    """The static projection uses the same formula as the inline script (z up, turn then tilt)."""
    x, y, _ = project([1.0, 0.0, 0.0], 0.0, 0.0, 200.0, 100.0)
    assert (x, y) == (300.0, 200.0)
    x, y, _ = project([0.0, 0.0, 1.0], 0.3, 0.0, 200.0, 100.0)
    assert (x, y) == (200.0, 100.0)
    x, y, _ = project([0.0, 1.0, 0.0], math.pi / 2, 0.0, 200.0, 100.0)
    assert x == pytest.approx(100.0)
    assert "v[0] * ca - v[1] * sa" in SCRIPT and "(v[2] * ce - y1 * se)" in SCRIPT


def test_gather_sorts_dataset_books_from_model_metrics(tmp_path: Path) -> None:
    """reports/metrics/reach_dataset.json is a dataset's books, not a model."""
    write_fixture(tmp_path)
    inputs = gather(tmp_path)
    assert "reach_dataset" not in inputs.metrics
    assert ("reach_dataset", "all sessions") in [(s, i) for s, i, _ in inputs.stage_metrics]
    assert inputs.datasets["reach"]["trials"] == 2
    assert inputs.datasets["hand_motion"]["repetitions"] == 2


def test_reads_what_evaluate_writes(tmp_path: Path) -> None:
    """Metrics and plot records made by evaluate's own reach_metrics land in the table and 3D."""
    from stages.core.schema import write_json
    from stages.models.reach_eval import reach_metrics

    rows = []
    for proto, split, n in (("seed", "train", 6), ("seed", "test", 4), ("lpo", "test", 4)):
        for i in range(n):
            for f in (0.5, 1.0):
                err = (0.02 if split == "test" else 0.01) * (i + 1) / f  # metres along x
                rows.append({"protocol": proto, "fold": "seed" if proto == "seed" else "lpo-p01",
                             "split": split, "fraction": f, "participant": "p01",
                             "session": "s01", "trial": i, "label_x": 0.4, "label_y": 0.1,
                             "label_z": 0.2, "pred_x": 0.4 + err, "pred_y": 0.1, "pred_z": 0.2})
    metrics, plots = reach_metrics(pl.DataFrame(rows), seed=0, n_boot=50, level=0.95)
    write_json({"model": "traj_mlp", "baseline": False, **metrics},
               tmp_path / "reports/metrics/traj_mlp.json")
    for name, recs in plots.items():
        write_json(recs, tmp_path / "reports/plots/traj_mlp" / name)
    (tmp_path / "params.yaml").write_text("report: {}\n")
    page = build(tmp_path)
    # seed test at fraction 1.0: errors 2, 4, 6, 8 cm -> mean 5, max 8; train 1..6 cm -> 3.5, 6
    t51 = page.split('id="reach-table"')[1].split("leave one participant out")[0]
    for v in ("5", "8", "3.5", "6"):
        assert re.search(rf'<td class="n">{v}( <span class="ci">\[[0-9.]+, [0-9.]+\]</span>)?'
                         r"</td>", t51), v
    assert page.count('class="p"') == 4  # the four seed test end-points at fraction 1.0


def test_reads_what_motion_evaluation_writes(tmp_path: Path) -> None:
    """Forecast metrics from evaluate's setting_metrics fill the heatmap and the ratio table."""
    import numpy as np

    from stages.core.schema import write_json
    from stages.models.baselines import ConstantVelocity
    from stages.models.motion import Setting
    from stages.models.motion_eval import setting_metrics

    t = np.arange(30)[:, None] / 10.0
    seq = np.sin(t * np.linspace(0.5, 2.0, 24)[None, :]) / 4  # (30, 24) normalized
    settings = {}
    for k in (1, 2):
        st = Setting("seed", f"poses1-{k}" if k > 1 else "poses1", [], [], ["s/1/1"])
        entry, _, _ = setting_metrics(ConstantVelocity(), st, [seq * k], horizon=5,
                                      first_origin=9, mean=np.zeros(24),
                                      std=np.full(24, 360.0), fingertips=None)
        settings[st.name] = entry
    write_json({"model": "constant_velocity", "baseline": True, "problem": "forecast",
                "protocols": {"seed": {"settings": settings}}},
               tmp_path / "reports/metrics/constant_velocity.json")
    (tmp_path / "params.yaml").write_text("report: {}\n")
    page = build(tmp_path)
    fig = page.split('data-figure="mae-seed-constant_velocity"')[1].split("</figure>")[0]
    assert fig.count('<g class="cell">') == 10 and ">n/a<" not in fig  # 2 settings x 5 horizons
    mae500 = settings["poses1-2"]["mae_deg"]["500"]
    assert f"horizon (ms) 500: {num(mae500, 1)} deg" in fig
    assert "MAE divided by the zero-velocity baseline" in page


def test_dvc_template_checks_integrity_and_placeholders(tmp_path: Path) -> None:
    """The committed template has the plot placeholder and no CDN tag; tarballs are checked."""
    import base64
    import hashlib

    from stages.core.errors import ReachcastError
    from stages.plots.dvc_template import PACKAGES, check_integrity

    page = (Path(__file__).resolve().parents[2] / "reports/plots_template.html").read_text()
    assert page.count("{plot_divs}") == 1 and "{scripts}" not in page
    assert "cdn.jsdelivr" not in page and "default-src 'none'" in page
    for package, version, member, _ in PACKAGES:
        assert f"/* {package} {version} ({member}) */" in page
    blob = tmp_path / "x.tgz"
    blob.write_bytes(b"vega")
    good = "sha512-" + base64.b64encode(hashlib.sha512(b"vega").digest()).decode()
    check_integrity(blob, good)
    with pytest.raises(ReachcastError, match="wrong or tampered"):
        check_integrity(blob, PACKAGES[0][3])
