"""The LeRobot v3.0 export: the validator passes on it and fails on each broken copy; values,
the grid's books, a damaged recording, a session without cameras, the same bytes on re-run."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lerobot_inputs import (
    DROPPED,
    EXTRA,
    JOINT_NAMES,
    N_FRAMES,
    ROOT,
    T0,
    TRIALS,
    S,
    build_inputs,
    export,
    frame_time,
    jpeg,
    params_file,
)
from validate import MIN_PSNR_DB, problems, psnr

from stages.export.grid import grid_ns

KEYS = {"observation.images.face": 0, "observation.images.hand": 1}


def _frames() -> tuple[np.ndarray, np.ndarray]:
    """Return the recorded frames' times (sorted) and their picture numbers."""
    pairs = [(frame_time(i), i) for i in range(N_FRAMES) if i not in DROPPED]
    pairs.append((frame_time(EXTRA) + 15_000_000, EXTRA))
    pairs.sort()
    return np.array([t for t, _ in pairs]), np.array([i for _, i in pairs])


def _episodes(root: Path) -> list[dict]:
    return pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()


def reference(root: Path):
    """Return the source JPEG (decoded, RGB) that frame k of episode i must show."""
    times, pictures = _frames()
    eps = _episodes(root)
    fps = json.loads((root / "meta/info.json").read_text())["fps"]

    def ref(key: str, i: int, k: int) -> np.ndarray:
        t = grid_ns(eps[i]["reachcast/start_ns"], eps[i]["reachcast/start_ns"] + 2 * S, fps)[k]
        n = pictures[int(np.argmin(np.abs(times - t)))]
        bgr = cv2.imdecode(np.frombuffer(jpeg(int(n), KEYS[key]), np.uint8), cv2.IMREAD_COLOR)
        return bgr[..., ::-1]

    return ref


def test_the_export_passes_the_validator(export_folder: Path) -> None:
    reach = export_folder / "reach"
    assert problems(reach, reference(reach)) == []
    assert problems(export_folder / "hand_motion") == []


def test_reach_values(export_folder: Path) -> None:
    root = export_folder / "reach"
    info = json.loads((root / "meta/info.json").read_text())
    assert info["total_episodes"] == 3 and info["fps"] == 30
    assert info["total_frames"] == sum(round((b - a) * 30) + 1 for a, b in TRIALS) == 78
    assert "action" not in info["features"]
    assert info["features"]["observation.state"]["names"] == list(JOINT_NAMES)
    assert info["features"]["observation.images.face"]["shape"] == [64, 96, 3]
    data = pl.read_parquet(root / "data/chunk-000/file-000.parquet")
    ep0 = data.filter(pl.col("episode_index") == 0)
    # the grid starts at the trial's start event (its log time, 2 ns after the stamp)
    eps = _episodes(root)
    assert eps[0]["reachcast/start_ns"] == T0 + round(TRIALS[0][0] * S) + 2
    assert eps[1]["reachcast/end_point"] == pytest.approx([0.5, -0.2, 0.2])
    assert eps[0]["tasks"] == ["reach to the robot's end-effector"]
    # the marker table has a row per camera frame (unseen on rows 10..13, before trial 1); camera
    # frames 40 and 41 were never recorded, so the slots at 1.333 and 1.367 s have no marker
    # within tolerance (25 ms): NaN and not seen, the others the nearest row's position
    seen = ep0["observation.hand_seen"].to_numpy()
    slot_s = (grid_ns(eps[0]["reachcast/start_ns"], T0 + 2 * S, 30)[:28] - T0) / S
    assert np.round(slot_s[~seen], 3).tolist() == [1.333, 1.367]
    hand = np.array(ep0["observation.hand_position"].to_list())
    assert np.isnan(hand[~seen]).all() and not np.isnan(hand[seen]).any()
    assert np.all(np.diff(hand[seen, 0]) > 0) and hand[seen, 1] == pytest.approx(0.2)
    # tool0 (ee y = joint 2 + 1) from the nearest joint state
    ee = np.array(ep0["observation.ee_position"].to_list())
    state = np.array(ep0["observation.state"].to_list())
    assert ee[:, 1] == pytest.approx(state[:, 1] + 1.0, abs=1e-6)
    assert state[0, 0] == pytest.approx(0.15, abs=0.011)  # joint 1 is 0.01 x frame number


def test_hand_motion_has_actions_and_no_video(export_folder: Path) -> None:
    root = export_folder / "hand_motion"
    info = json.loads((root / "meta/info.json").read_text())
    assert info["fps"] == 10 and info["total_episodes"] == 4 and info["video_path"] is None
    assert not [k for k, f in info["features"].items() if f["dtype"] == "video"]
    assert not (root / "videos").exists()
    data = pl.read_parquet(root / "data/chunk-000/file-000.parquet")
    state = np.array(data["observation.state"].to_list())
    action = np.array(data["action"].to_list())
    ep = data["episode_index"].to_numpy()
    same = ep[1:] == ep[:-1]
    assert np.array_equal(action[:-1][same], state[1:][same])  # the next step's angles
    assert state[0, 0] == pytest.approx(10.0)  # pose 1, step 0, FF1: degrees, not normalized
    tasks = pq.read_table(root / "meta/tasks.parquet").column("task").to_pylist()
    assert tasks == ["hold glove pose 1", "hold glove pose 2"]


def test_metrics_count_repeated_and_dropped_frames(export_folder: Path) -> None:
    m = json.loads((export_folder.parent / "lerobot.metrics.json").read_text())
    for key in KEYS:
        # frames 40, 41 (trial 1) and 77 (trial 2) missing: 3 slots repeat a neighbour; the extra
        # frame after frame 100 (trial 3) is not shown
        assert m["reach"]["cameras"][key] | {"max_gap_s": 0} == {
            "repeated": 3, "dropped": 1, "undecodable": 0, "height": 64, "width": 96,
            "max_gap_s": 0}
    assert m["reach"]["episodes"] == 3 and m["hand_motion"]["episodes"] == 4
    assert m["reach"]["dropped"] == {"camera_gap": 0} and m["reach"]["salvaged"] == {}


def _rewrite(path: Path, edit) -> None:
    t = pq.read_table(path)
    pq.write_table(edit(t), path)


def test_the_validator_catches_a_wrong_total(copy_of: Path) -> None:
    p = copy_of / "meta/info.json"
    info = json.loads(p.read_text())
    info["total_frames"] += 1
    p.write_text(json.dumps(info))
    assert any("total_frames" in x for x in problems(copy_of))


def test_the_validator_catches_a_missing_video(copy_of: Path) -> None:
    (copy_of / "videos/observation.images.hand/chunk-000/file-000.mp4").unlink()
    assert any("is missing" in x for x in problems(copy_of))


def test_the_validator_catches_a_misplaced_from_timestamp(copy_of: Path) -> None:
    def shift(t: pa.Table) -> pa.Table:
        for end in ("from", "to"):  # the span stays right: only the frame times are off
            col = f"videos/observation.images.face/{end}_timestamp"
            v = t.column(col).to_pylist()
            v[1] += 0.5 / 30  # half a frame: every frame of episode 1 falls between two
            t = t.set_column(t.column_names.index(col), col, pa.array(v))
        return t

    _rewrite(copy_of / "meta/episodes/chunk-000/file-000.parquet", shift)
    got = problems(copy_of)
    assert got == ["videos/observation.images.face/chunk-000/file-000.mp4: episode 1: 25 frame "
                   "times farther than 0.0001 s from from_timestamp + timestamp"]


def test_the_validator_catches_tasks_without_pandas_index(copy_of: Path) -> None:
    _rewrite(copy_of / "meta/tasks.parquet", lambda t: t.replace_schema_metadata(None))
    assert any("pandas index metadata" in x for x in problems(copy_of))


def test_the_validator_catches_a_wrong_frame_and_an_undeclared_column(copy_of: Path) -> None:
    ref = reference(copy_of)
    got = problems(copy_of, lambda key, i, k: ref(key, i, k + 6))  # 6 frames later
    assert len(got) == 12 and all("differs from its source" in x for x in got)
    _rewrite(copy_of / "data/chunk-000/file-000.parquet",
             lambda t: t.append_column("extra", pa.array(np.zeros(t.num_rows))))
    assert any("undeclared ['extra']" in x for x in problems(copy_of))


def test_the_same_bytes_on_re_run_with_other_workers(inputs: Path, export_folder: Path,
                                                     tmp_path: Path) -> None:
    out = tmp_path / "lerobot"
    assert export(inputs, out, params_file(inputs, workers=2)) == 0
    a = {f.relative_to(export_folder): f.read_bytes() for f in export_folder.rglob("*")
         if f.is_file()}
    b = {f.relative_to(out): f.read_bytes() for f in out.rglob("*") if f.is_file()}
    assert sorted(a) == sorted(b) and len(a) == 12  # reach 7 files (2 videos), hand_motion 5
    assert [k for k in a if a[k] != b[k]] == []


def test_h264_downscaled(inputs: Path, tmp_path: Path) -> None:
    out = tmp_path / "lerobot"
    assert export(inputs, out, params_file(inputs, codec="h264", preset=2, downscale=2)) == 0
    info = json.loads((out / "reach/meta/info.json").read_text())
    assert info["features"]["observation.images.hand"]["info"]["video.codec"] == "h264"
    assert info["features"]["observation.images.hand"]["shape"] == [32, 48, 3]
    got = problems(out / "reach", lambda key, i, k: cv2.resize(
        reference(out / "reach")(key, i, k), (48, 32), interpolation=cv2.INTER_AREA))
    assert got == []


def test_a_damaged_recording_exports_what_was_salvaged(tmp_path: Path) -> None:
    work = build_inputs(tmp_path / "work")
    rec = work / "raw/p01-reach.mcap"
    data = rec.read_bytes()
    rec.write_bytes(data[: int(len(data) * 0.6)])  # cut inside trial 3's frames
    shutil.rmtree(work / "interim/p01-reach")
    from stages.io.roles import Roles
    from stages.pipeline.ingest import IngestParams, ingest_to

    ingest_to(rec, work / "interim/p01-reach", Roles(), IngestParams())
    out = tmp_path / "lerobot"
    assert export(work, out, params_file(work), tmp_path / "m.json") == 0
    m = json.loads((tmp_path / "m.json").read_text())["reach"]
    assert m["episodes_in"] == 3 and m["episodes"] < 3
    assert m["dropped"]["camera_gap"] == 3 - m["episodes"]
    assert "truncated" in m["salvaged"]["p01-reach"] or "lost" in m["salvaged"]["p01-reach"]
    assert problems(out / "reach", reference(out / "reach")) == []


def test_hand_motion_takes_the_cameras_when_its_sessions_have_them(tmp_path: Path) -> None:
    work = build_inputs(tmp_path / "work", poses_cameras=True)
    out = tmp_path / "lerobot"
    assert export(work, out, params_file(work), tmp_path / "m.json") == 0
    root = out / "hand_motion"
    info = json.loads((root / "meta/info.json").read_text())
    assert [k for k, f in info["features"].items() if f["dtype"] == "video"] == list(KEYS)
    assert info["features"]["observation.images.face"]["info"]["video.fps"] == 10
    times = np.array([frame_time(i) for i in range(N_FRAMES)])
    eps = _episodes(root)

    def ref(key: str, i: int, k: int) -> np.ndarray:  # steps are 100 ms apart
        n = int(np.argmin(np.abs(times - (eps[i]["reachcast/start_ns"] + k * S // 10))))
        return cv2.imdecode(np.frombuffer(jpeg(n, KEYS[key]), np.uint8), cv2.IMREAD_COLOR)[
            ..., ::-1]

    assert problems(root, ref) == []
    cams = json.loads((tmp_path / "m.json").read_text())["hand_motion"]["cameras"]
    assert cams["observation.images.hand"]["repeated"] == 0
    # 30 fps frames on a 10 fps grid: two of every three frames inside an episode are not shown
    assert cams["observation.images.hand"]["dropped"] == 4 * 8


def test_bad_params_and_missing_input_are_one_error_line(inputs: Path, tmp_path: Path) -> None:
    params = params_file(inputs, codec="h265")
    cmd = [sys.executable, "-m", "stages.cli", "export", "lerobot", "--params", str(params),
           "--out", str(tmp_path / "o"), "--interim", str(inputs / "interim"),
           "--features", str(inputs / "features"), "--datasets", str(tmp_path / "none")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "export.codec" in r.stderr
    cmd[cmd.index("--params") + 1] = str(params_file(inputs))
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1 and r.stderr.startswith("error: ") and "reach.parquet" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_cli_exports_an_empty_selection_as_empty_datasets(inputs: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "stages.cli", "export", "lerobot", "--params",
           str(params_file(inputs, session_regex="^nothing$")), "--out", str(out),
           "--interim", str(inputs / "interim"), "--features", str(inputs / "features"),
           "--datasets", str(inputs / "datasets"), "--metrics", str(tmp_path / "m.json")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    for name in ("reach", "hand_motion"):
        info = json.loads((out / name / "meta/info.json").read_text())
        assert (info["total_episodes"], info["total_frames"]) == (0, 0)
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["reach"]["episodes_in"] == 0 and m["hand_motion"]["episodes"] == 0


def test_psnr_tells_neighbouring_frames_apart() -> None:
    a = cv2.imdecode(np.frombuffer(jpeg(10, 0), np.uint8), cv2.IMREAD_COLOR)
    b = cv2.imdecode(np.frombuffer(jpeg(11, 0), np.uint8), cv2.IMREAD_COLOR)
    assert psnr(a, a) == float("inf") and psnr(a, b) < MIN_PSNR_DB - 4  # one frame apart: ~21 dB


@pytest.mark.parametrize("name", ["reach", "hand_motion"])
def test_the_pipelines_own_export_passes_the_validator(name: str) -> None:
    """The datasets `dvc repro` (or `dvc pull`) put in data/export/lerobot, where present: every
    file read back as LeRobot's loader reads it (a fresh clone has none until then)."""
    import validate

    root = ROOT / "data" / "export" / "lerobot" / name
    if not (root / "meta" / "info.json").is_file():
        pytest.skip(f"{root} not built here (dvc repro export_lerobot, or dvc pull)")
    assert validate.problems(root) == []
    info = json.loads((root / "meta" / "info.json").read_text())
    metrics = json.loads((ROOT / "reports/metrics/export_lerobot.json").read_text())[name]
    assert info["total_episodes"] == metrics["episodes"]
    assert info["total_frames"] == metrics["frames"]
