"""The report's benchmark section: one table per area, each figure beside its same-run reference.

reports/bench.json (`make bench`) keeps every raw figure; this module picks the ones a person
asks about: what was measured, our figure, the reference measured in the same run (the library's
bare loop, json.loads, the other runtime), the ratio, the target and whether it is met. Figures
a bench did not produce are left out, never guessed. The raw keys stay available, folded away.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stages.plots.svg import bar_chart, esc, finite, num


@dataclass(frozen=True)
class Row:
    """One benchmark line: keys are dotted paths under bench.json's `benchmarks`."""

    what: str
    ours: str
    unit: str = ""
    reference: str | None = None  # key of the same-run reference figure
    ref_name: str = ""  # what the reference is
    ratio: str | None = None  # key of ours / reference (computed when absent)
    target: float | str | None = None  # a number, or the key of one
    higher_is_better: bool = True
    target_of: str = "ratio"  # "ratio" or "ours": which figure the target bounds


AREAS: dict[str, list[Row]] = {
    "First run": [
        Row("dvc repro of the default sample, from scratch", "repro.total_s", "s",
            target="repro.target_s", higher_is_better=False, target_of="ours"),
        Row("reachcast --help", "cli_start.top_level_help_s", "s", "cli_start.python_floor_s",
            "python -c pass", target="cli_start.target_s", higher_is_better=False,
            target_of="ours"),
        Row("slowest command's start (COMMAND --help)", "cli_start.slowest_command_help_s", "s",
            "cli_start.python_floor_s", "python -c pass", target="cli_start.target_s",
            higher_is_better=False, target_of="ours"),
        Row("heaviest stage module's import (paid once a command runs)",
            "cli_start.heaviest_stage_import_s", "s", "cli_start.python_floor_s",
            "python -c pass", higher_is_better=False),
    ],
    "Simulating the sample": [
        Row("simulator per camera image, whole session (CPU)", "simulate.session_ms_per_image",
            "ms", "simulate.floor_imencode_ms_per_image", "cv2.imencode of the same images",
            "simulate.ratio", "simulate.ratio_target", higher_is_better=True),
        Row("simulator per camera image, camera streams only (CPU)",
            "simulate.camera_streams_ms_per_image", "ms", "simulate.floor_imencode_ms_per_image",
            "cv2.imencode of the same images", "simulate.ratio_camera_streams"),
    ],
    "Reading recordings": [
        Row("ingest throughput (1 GB recording)", "ingest.ingest_mb_per_s", "MB/s",
            "ingest.reference_mb_per_s", "mcap's decode loop", "ingest.throughput_ratio",
            "ingest.throughput_ratio_target"),
        Row("ingest peak memory (1 GB recording)", "ingest.ingest_peak_rss_mb", "MB",
            target="ingest.peak_rss_target_mb", higher_is_better=False, target_of="ours"),
        Row("ingest peak memory (2 GB recording)", "growth_memory.ingest.peak_rss_mb", "MB",
            target="growth_memory.target_peak_rss_mb", higher_is_better=False, target_of="ours"),
        Row("glove peak memory (2 GB recording)", "growth_memory.glove.peak_rss_mb", "MB",
            target="growth_memory.target_peak_rss_mb", higher_is_better=False, target_of="ours"),
        Row("ee-labels peak memory (2 GB recording)", "growth_memory.ee-labels.peak_rss_mb", "MB",
            target="growth_memory.target_peak_rss_mb", higher_is_better=False, target_of="ours"),
        Row("glove frames parsed and converted", "glove_parse.parse_convert_frames_per_s",
            "frames/s", "glove_parse.json_loads_frames_per_s", "json.loads alone",
            "glove_parse.ratio_to_json_loads", "glove_parse.target_ratio"),
    ],
    "Vision": [
        Row("head pose, stage on 2 workers (wall, shared machine)",
            "vision.head_pose.stage_2_workers_fps", "frames/s"),
        Row("head pose on 2 idle cores, from CPU-seconds (a sample recording)",
            "vision.head_pose.stage_2_core_fps_projected_sample_recording", "frames/s",
            target=250.0, target_of="ours"),
        Row("head pose, stage per CPU-second", "vision.head_pose.stage_fps_per_cpu_second",
            "frames/s", "vision.head_pose.bare_decode_landmarks_per_cpu_second",
            "decode + landmarks, bare loop", "vision.head_pose.cpu_throughput_vs_bare_1_worker"),
        Row("face landmarks per CPU-second, OpenVINO (the default)",
            "vision.head_pose.runtimes.openvino_landmarks_per_cpu_second", "crops/s",
            "vision.head_pose.runtimes.litert_landmarks_per_cpu_second", "LiteRT, same crops",
            "vision.head_pose.runtimes.openvino_over_litert_cpu", 1.0),
        Row("face landmarks per CPU-second, LiteRT",
            "vision.head_pose.runtimes.litert_landmarks_per_cpu_second", "crops/s",
            "vision.head_pose.runtimes.cv2_landmarks_per_cpu_second", "cv2.dnn, same crops",
            "vision.head_pose.runtimes.litert_over_cv2_cpu", 1.0),
        Row("OpenVINO vs cv2.dnn landmark disagreement",
            "vision.head_pose.runtimes.openvino_max_landmark_disagreement_px", "px", target=0.5,
            higher_is_better=False, target_of="ours"),
        Row("LiteRT vs cv2.dnn landmark disagreement",
            "vision.head_pose.runtimes.litert_max_landmark_disagreement_px", "px", target=0.5,
            higher_is_better=False, target_of="ours"),
        Row("head pose, 2 workers over 1", "vision.head_pose.speedup_2_over_1_workers", "x"),
        Row("head pose per CPU-second, 2 workers, chunks' crops batched",
            "vision.head_pose.stage_2_workers_frames_per_cpu_second", "frames/s",
            "vision.head_pose.stage_2_workers_frames_per_cpu_second_landmark_batch_1",
            "one crop a model run (landmark_batch: 1)"),
        Row("hand track, stage on 1 worker", "vision.hand_track.stage_1_worker_fps", "frames/s",
            "vision.hand_track.bare_decode_detect_fps", "decode + ArUco detect, bare loop",
            "vision.hand_track.throughput_vs_bare_1_worker"),
        Row("hand track, 2 workers over 1", "vision.hand_track.speedup_2_over_1_workers", "x"),
    ],
    "Kinematics": [
        Row("UR5 forward kinematics", "kinematics_fk.fk_configs_per_s", "configs/s",
            "kinematics_fk.numpy_dh_configs_per_s", "numpy DH loop, vectorised",
            "kinematics_fk.ratio_fk_to_numpy_dh"),
        Row("UR5 FK against pinocchio", "kinematics_fk.max_abs_diff_fk_vs_pinocchio_m", "m",
            target=1e-9, higher_is_better=False, target_of="ours"),
    ],
    "Running many recordings": [
        Row("head pose, 2 local processes over 1", "executor.speedup_2_over_1_processes", "x",
            target=1.7, target_of="ours"),
        Row("Ray overhead per task", "executor.ray_overhead_share_of_task", "of a task",
            target=0.05, higher_is_better=False, target_of="ours"),
        Row("adding one recording to N, time over a full run",
            "growth_incremental.ratio_added_over_full", "", higher_is_better=False),
        Row("dvc repro with nothing to do", "dvc_noop.seconds", "s"),
    ],
    "Models": [
        *(Row(f"{m} step latency p99 (batch 1, CPU)", f"models_latency.{m}.p99", "ms",
              target=f"models_latency.{m}.target_p99_ms", higher_is_better=False,
              target_of="ours") for m in ("var", "stable_var", "gru", "lstm", "transformer")),
        Row("training, all 13 models", "training.train_total_s", "s", target=180.0,
            higher_is_better=False, target_of="ours"),
        Row("GRU's slower stack per epoch, stacks balanced by cost (2 workers)",
            "training.step_gru.slowest_stack_epoch_ms_balanced", "ms",
            "training.step_gru.slowest_stack_epoch_ms_round_robin", "round-robin stacks",
            "training.step_gru.balanced_over_round_robin", higher_is_better=False),
    ],
}


def _get(bench: dict[str, Any], key: str | None) -> Any:
    if key is None:
        return None
    node: Any = bench.get("benchmarks", {})
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _fmt(v: Any, unit: str = "") -> str:
    if not finite(v):
        return "–"
    x = abs(float(v))
    text = f"{float(v):.2e}" if 0 < x < 1e-3 else num(v, 3) if x < 1e4 else f"{float(v):,.0f}"
    return f"{text} {esc(unit)}".strip()


def rows_of(bench: dict[str, Any], area: list[Row]) -> list[tuple[str, ...]]:
    """Return the cells (escaped HTML) of each row whose figure the bench produced."""
    out: list[tuple[str, ...]] = []
    for r in area:
        ours = _get(bench, r.ours)
        if not finite(ours):
            continue
        ref = _get(bench, r.reference)
        ratio = _get(bench, r.ratio)
        if not finite(ratio) and finite(ref) and float(ref) != 0.0:
            ratio = float(ours) / float(ref)
        target: Any = _get(bench, r.target) if isinstance(r.target, str) else r.target
        bounded = ours if r.target_of == "ours" else ratio
        if finite(target) and finite(bounded):
            ok = float(bounded) >= float(target) if r.higher_is_better else \
                float(bounded) <= float(target)  # fmt: skip
            met = '<span class="met">met</span>' if ok else '<span class="unmet">not met</span>'
            sign = "≥" if r.higher_is_better else "≤"
            tgt = f"{sign} {_fmt(target, r.unit if r.target_of == 'ours' else 'x')}"
        else:
            met, tgt = "–", "–"
        out.append((esc(r.what), _fmt(ours, r.unit),
                    f"{_fmt(ref, r.unit)} ({esc(r.ref_name)})" if finite(ref) else "–",
                    _fmt(ratio, "x") if finite(ratio) else "–", tgt, met))
    return out


def bench_tables(bench: dict[str, Any]) -> str:
    """Return one HTML table per area (only areas with figures)."""
    head = ["measured", "ours", "reference (same run)", "ratio", "target", ""]
    parts = []
    for name, area in AREAS.items():
        rows = rows_of(bench, area)
        if not rows:
            continue
        th = "".join(f"<th>{esc(h)}</th>" for h in head)
        body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
        parts.append(f"<h3>{esc(name)}</h3><table class=\"num bench\"><thead><tr>{th}</tr>"
                     f"</thead><tbody>{body}</tbody></table>")
    parts.append(stage_time_chart(bench))
    machine = bench.get("machine") or {}
    where = ", ".join(f"{esc(str(k))} {esc(str(v))}" for k, v in sorted(machine.items()))
    note = (f"<p>From <code>make bench</code> (reports/bench.json){': ' + where if where else ''}."
            " Ratios compare figures measured in the same run; the machine may have been shared."
            "</p>")
    return note + "".join(parts)


def stage_time_chart(bench: dict[str, Any]) -> str:
    """The last from-scratch `make repro`'s wall time per stage, longest first ('' if none)."""
    rec = _get(bench, "repro")
    stage_s = rec.get("stage_s") if isinstance(rec, dict) else None
    if not isinstance(stage_s, dict) or not stage_s:
        return ""
    items = sorted(((str(k), v) for k, v in stage_s.items() if finite(v)), key=lambda kv: -kv[1])
    total = rec.get("total_s")
    title = (f"Stage wall time, last from-scratch make repro ({_fmt(total, 's')} in all)"
             if finite(total) else "Stage wall time, last from-scratch make repro")
    chart = bar_chart([k for k, _ in items], [v for _, v in items], title=title,
                      unit="seconds (includes DVC's hashing of each stage's outputs)")
    return f"<h3>Where a first run's time goes</h3>{chart}" if chart else ""
