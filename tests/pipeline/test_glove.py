"""glove: frames -> 24 Shadow angles at 10 fps; accuracy on smooth trajectories; drops counted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stages import cli
from stages.core.errors import ParamsError
from stages.io.records import Text
from stages.io.writer import RecordingWriter
from stages.kinematics import rokoko
from stages.kinematics.rokoko import SHADOW_JOINTS, SHADOW_RANGES_DEG
from stages.pipeline.glove import GloveParams, glove_table, parse_frames, read_glove

NS = 1_000_000_000
T0 = 1_700_000_000 * NS + 3_456_789  # an epoch time, not on the grid
TPOSE_FILE = Path(__file__).resolve().parent.parent / "data/external/rokoko/tposeStudio.json"
LO = np.array([SHADOW_RANGES_DEG[j][0] for j in SHADOW_JOINTS], dtype=float)
HI = np.array([SHADOW_RANGES_DEG[j][1] for j in SHADOW_JOINTS], dtype=float)
DEG = [f"{j}_deg" for j in SHADOW_JOINTS]


def wrap(d: np.ndarray) -> np.ndarray:
    return (d + 180.0) % 360.0 - 180.0


def trajectory(seed: int, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Return waypoint times (s) and poses: minimum-jerk moves of 0.6 to 1.5 s with 0.2 s holds."""
    rng = np.random.default_rng(seed)
    times, poses, t = [0.0], [rng.uniform(LO, HI)], 0.0
    while t < seconds:
        t += rng.uniform(0.6, 1.5)
        times.append(t)
        poses.append(rng.uniform(LO, HI))
        t += 0.2
        times.append(t)
        poses.append(poses[-1])
    return np.array(times), np.array(poses)


def truth(t: np.ndarray, times: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Return the minimum-jerk trajectory (N, 24) degrees at times t (s)."""
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = np.clip((t - times[k]) / (times[k + 1] - times[k]), 0.0, 1.0)[:, None]
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return poses[k] + (poses[k + 1] - poses[k]) * s


def stream(seed: int, seconds: float) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """Return (times ns with +-1 ms jitter, frames, waypoint times s, waypoint poses)."""
    wt, wp = trajectory(seed, seconds)
    n = int(seconds * 100)
    jitter = np.random.default_rng(seed + 1).integers(-1_000_000, 1_000_000, n)
    t_ns = T0 + np.arange(n, dtype=np.int64) * 10_000_000 + jitter
    angles = truth((t_ns - T0) / NS, wt, wp)
    return t_ns, rokoko.encode_frames(angles, timestamps_s=(t_ns - T0) / NS), wt, wp


def test_accuracy_against_truth_at_100_and_10_fps() -> None:
    t_ns, frames, wt, wp = stream(3, 30.0)
    p = GloveParams()
    idx, deg, drops = parse_frames(frames, p)
    assert len(idx) == len(frames) and not drops
    rms_100 = np.sqrt(np.mean(wrap(deg - truth((t_ns - T0) / NS, wt, wp)) ** 2))
    assert rms_100 < 0.5  # degrees (it is ~1e-10: the encoder is the parser's exact inverse)
    df, drops = glove_table(t_ns, frames, p)
    assert not drops
    grid = df["time_ns"].to_numpy()
    assert np.all(grid % 100_000_000 == 0) and np.all(np.diff(grid) == 100_000_000)
    assert grid[0] >= t_ns[0] and grid[-1] <= t_ns[-1] and len(grid) == 299  # off-grid start
    err = wrap(df.select(DEG).to_numpy() - truth((grid - T0) / NS, wt, wp))
    rms_10 = np.sqrt(np.mean(err**2))
    print(f"glove accuracy: {rms_100:.2e} deg RMS at 100 fps, {rms_10:.3f} deg RMS at 10 fps")
    assert rms_10 < 1.0, rms_10  # degrees
    np.testing.assert_allclose(df.select(SHADOW_JOINTS).to_numpy(), df.select(DEG).to_numpy() / 360)


def test_anti_aliasing_removes_content_above_the_output_nyquist() -> None:
    t_ns = T0 + np.arange(1000, dtype=np.int64) * 10_000_000
    angles = np.zeros((1000, 24))
    angles[:, 0] = 30 + 10 * np.sin(2 * np.pi * 9.0 * (t_ns - T0) / NS)  # 9 Hz aliases to 1 Hz
    angles[:, 1] = 30 + 10 * np.sin(2 * np.pi * 0.5 * (t_ns - T0) / NS)  # 0.5 Hz passes
    df, _ = glove_table(t_ns, rokoko.encode_frames(angles, timestamps_s=np.zeros(1000)),
                        GloveParams())  # fmt: skip
    inner = df["FF1_deg"].to_numpy()[10:-10]
    assert np.abs(inner - 30).max() < 0.5  # an unfiltered decimation would swing by 10
    grid = df["time_ns"].to_numpy()[10:-10]
    slow = 30 + 10 * np.sin(2 * np.pi * 0.5 * (grid - T0) / NS)
    assert np.abs(df["MF1_deg"].to_numpy()[10:-10] - slow).max() < 0.1


def test_angles_are_unwrapped_across_180() -> None:
    t_ns = T0 + np.arange(400, dtype=np.int64) * 10_000_000
    angles = np.zeros((400, 24))
    angles[:, SHADOW_JOINTS.index("WR1")] = np.linspace(150, 210, 400)  # crosses 180
    df, _ = glove_table(t_ns, rokoko.encode_frames(angles, timestamps_s=np.zeros(400)),
                        GloveParams())  # fmt: skip
    wr1 = df["WR1_deg"].to_numpy()
    assert np.all(np.diff(wr1) > 0) and wr1.max() > 190  # continuous, not folded to -170


def test_drops_books_and_segments() -> None:
    t_ns, frames, _, _ = stream(5, 6.0)
    frames, t_ns = list(frames), t_ns.copy()
    doc = json.loads(frames[10])
    doc["scene"]["actors"][0]["meta"]["hasGloves"] = False
    frames[10] = json.dumps(doc)
    frames[11] = frames[11][:500]
    doc = json.loads(frames[12])
    del doc["scene"]["actors"][0]["body"]["rightThumbMedial"]
    frames[12] = json.dumps(doc)
    doc = json.loads(frames[13])
    doc["scene"]["actors"][0]["body"]["rightHand"]["rotation"]["w"] = 2.0
    frames[13] = json.dumps(doc)
    t_ns[20] = t_ns[19]  # duplicate time
    keep = np.ones(len(frames), bool)
    keep[200:300] = False  # a 1 s gap: two segments
    keep[303:400] = False  # leaves frames 300..302 alone: too short for a 10 fps sample
    t_ns, frames = t_ns[keep], [f for f, k in zip(frames, keep, strict=True) if k]
    df, drops = glove_table(t_ns, frames, GloveParams())
    assert drops == {"duplicate_time": 1, "malformed_json": 1, "missing_joint": 1,
                     "no_glove": 1, "non_unit_quaternion": 1, "short_segment": 3}  # fmt: skip
    assert sorted(set(df["segment"].to_list())) == [0, 1]
    gap = (df["time_ns"].to_numpy() > t_ns[199]) & (df["time_ns"].to_numpy() < t_ns[203])
    assert not gap.any()  # nothing interpolated across the gap


@pytest.mark.parametrize("n", [1, 2, 11])
def test_short_segments_on_the_grid_are_finite(n: int) -> None:
    t_ns = 17 * NS + np.arange(n, dtype=np.int64) * 10_000_000
    angles = np.full((n, 24), 12.5)
    angles[:, SHADOW_JOINTS.index("LF5")] = 0.0  # always 0, as in the report
    frames = rokoko.encode_frames(angles, timestamps_s=np.zeros(n))
    df, drops = glove_table(t_ns, frames, GloveParams())
    assert not drops and df.height == 1 + (n - 1) // 10
    expected = np.broadcast_to(angles[0], (df.height, 24))
    np.testing.assert_allclose(df.select(DEG).to_numpy(), expected, atol=1e-9)


def test_real_tpose_frames_give_neutral_rows() -> None:
    doc = json.loads(TPOSE_FILE.read_text())
    doc["scene"]["actors"][0]["meta"].update(hasGloves=True, hasRightGlove=True)
    t_ns = T0 + np.arange(50, dtype=np.int64) * 10_000_000
    df, drops = glove_table(t_ns, [json.dumps(doc)] * 50, GloveParams())
    assert not drops and df.height == 4  # T0 + 3.5 ms ... T0 + 493.5 ms: 100, 200, 300, 400 ms
    assert np.abs(df.select(DEG).to_numpy()).max() < 1e-6


def test_deterministic_and_params_checked() -> None:
    t_ns, frames, _, _ = stream(8, 2.0)
    a, _ = glove_table(t_ns, frames, GloveParams())
    b, _ = glove_table(t_ns[::-1].copy(), frames[::-1], GloveParams())
    assert a.equals(b)
    with pytest.raises(ParamsError):
        glove_table(t_ns, frames, GloveParams(output_rate_hz=30.0))


def test_command_on_a_recording(tmp_path: Path) -> None:
    t_ns, frames, _, _ = stream(9, 2.0)
    frames[5] = "{broken"
    with RecordingWriter(tmp_path / "rec.mcap") as w:
        for t, f in zip(t_ns, frames, strict=True):
            w.write("/glove/rokoko", Text(int(t), int(t), f))
    (tmp_path / "params.yaml").write_text(
        "roles: {glove: /glove/rokoko, time_source: header}\n"
        + "glove: {hand: right, scale_deg: 360.0}\n"
    )
    out = tmp_path / "g.parquet"
    argv = ["glove", str(tmp_path / "rec.mcap"), "-o", str(out)]
    assert cli.main([*argv, "--params", str(tmp_path / "params.yaml")]) == 0
    df = pl.read_parquet(out)
    m = json.loads((tmp_path / "g.metrics.json").read_text())
    assert m["frames_in"] == 200 and m["dropped"] == {"malformed_json": 1}
    assert m["frames_used"] + sum(m["dropped"].values()) == m["frames_in"]
    assert df.height == m["rows_out"] == 19
    assert df.columns[:3] == ["time_ns", "segment", "FF1_deg"]


def test_accuracy_on_the_simulators_five_poses() -> None:
    """The simulator's hand model (5 poses + natural variation), encoded as the sampler does."""
    from stages.sim.glove import OPEN, GloveSignal, add_pose
    from stages.sim.motion import Submovements

    rng = np.random.default_rng(11)
    sub, t = Submovements(start=OPEN.copy()), 0.3
    for pose in range(1, 6):
        t = add_pose(sub, rng, pose, t, 1.0) + 0.3
    signal = GloveSignal(sub, rng, t + 0.5)
    n = int(t * 100)
    t_ns = T0 + np.arange(n, dtype=np.int64) * 10_000_000 + rng.integers(1_000_000, 3_000_000, n)
    truth_at = lambda ns: signal.at((ns - T0) / NS)  # noqa: E731
    frames = rokoko.encode_frames(np.round(truth_at(t_ns), 4), timestamps_s=(t_ns - T0) / NS)
    _, deg, _ = parse_frames(frames, GloveParams())
    rms_100 = np.sqrt(np.mean(wrap(deg - truth_at(t_ns)) ** 2))
    df, drops = glove_table(t_ns, frames, GloveParams())
    grid = df["time_ns"].to_numpy()
    rms_10 = np.sqrt(np.mean(wrap(df.select(DEG).to_numpy() - truth_at(grid)) ** 2))
    print(f"simulator poses: {rms_100:.2e} deg RMS at 100 fps, {rms_10:.3f} deg RMS at 10 fps")
    assert not drops and rms_100 < 0.5 and rms_10 < 1.0


def test_end_to_end_against_a_simulated_poses_session(tmp_path: Path, root: Path) -> None:
    """`reachcast glove` on a recording from the simulator, against its truth/ table."""
    from stages.core.params import load_section
    from stages.io.roles import Roles
    from stages.pipeline.sample import SampleParams, config
    from stages.sim.session import SessionSpec, simulate_session

    sp = load_section(SampleParams, "sample", root / "params.yaml")
    cfg = config(sp, load_section(Roles, "roles", root / "params.yaml"))
    simulate_session(SessionSpec("p01-poses", "poses", 1, poses=2, repetitions=1), cfg, tmp_path)
    out = tmp_path / "glove.parquet"
    argv = ["glove", str(tmp_path / "p01-poses.mcap"), "-o", str(out)]
    assert cli.main([*argv, "--params", str(root / "params.yaml")]) == 0
    truth = pl.read_parquet(tmp_path / "truth/p01-poses.parquet")
    truth = truth.filter(pl.col("stream") == "glove").sort("time_ns")
    t_true = truth["time_ns"].to_numpy()
    a_true = np.unwrap(np.array(truth["shadow_deg"].to_list()), period=360.0, axis=0)
    t_ns, frames, _ = read_glove(tmp_path / "p01-poses.mcap", Roles())
    idx, deg, drops = parse_frames(frames, GloveParams())
    at = np.searchsorted(t_true, t_ns[idx])
    assert not drops and np.array_equal(t_true[at], t_ns[idx])  # every frame has its truth row
    rms_100 = np.sqrt(np.mean(wrap(deg - a_true[at]) ** 2))
    df = pl.read_parquet(out)
    grid = df["time_ns"].to_numpy()
    ref = np.stack([np.interp(grid, t_true, a_true[:, j]) for j in range(24)], axis=1)
    rms_10 = np.sqrt(np.mean(wrap(df.select(DEG).to_numpy() - ref) ** 2))
    print(f"simulated session: {rms_100:.2e} deg RMS at 100 fps, {rms_10:.3f} deg RMS at 10 fps")
    assert rms_100 < 0.5 and rms_10 < 1.0 and df.height > 30
