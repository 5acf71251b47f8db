"""The simulate bench: the simulator's time per image against cv2.imencode of the same images."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.bench.ingest import FULL_SAMPLE_ENV, bench_simulate

ROOT = Path(__file__).resolve().parents[2]


def test_bench_simulate_reports_the_ratio_to_the_jpeg_floor(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)  # params.yaml
    monkeypatch.delenv(FULL_SAMPLE_ENV, raising=False)
    out = bench_simulate(tmp_path, trials=1)
    assert "full_sample" not in out  # minutes: only on request
    assert out["images"] > 100 and out["jpeg_quality"] == 85
    floor, session = out["floor_imencode_ms_per_image"], out["session_ms_per_image"]
    assert 0.05 < floor < 50 and session > floor  # the session encodes every image, and more
    assert out["ratio"] == pytest.approx(floor / session, abs=2e-3)
    cams = out["stream_ms_per_image"]
    assert cams["face"] + cams["hand"] == pytest.approx(
        out["camera_streams_ms_per_image"], abs=2e-3
    )
    # the camera streams are timed apart from the session, so on a shared machine either may come
    # out larger: check the arithmetic, not an order between two timings
    assert out["ratio_camera_streams"] == pytest.approx(
        floor / out["camera_streams_ms_per_image"], abs=2e-3
    )
    assert out["camera_streams_ms_per_image"] > floor and out["ratio_target"] == 0.5
    assert (tmp_path / "short" / "p01-reach.mcap").stat().st_size > 1_000_000
