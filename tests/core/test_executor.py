"""The local executor: recordings side by side or frames split, the same bytes either way."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "faults"))
import inject as inj
from pipeline import params_file

from stages.core.errors import ParamsError
from stages.core.executor import ClusterParams, load_cluster
from stages.per_recording import main, run_all

HEAD_POSE = ("head-pose", ["roles", "head_pose"])


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three small sessions with a face camera and one without (skipped: no role)."""
    folder = tmp_path_factory.mktemp("raw")
    for i in range(3):
        inj.write(folder / f"p0{i}-reach.mcap", inj.session_messages(frames=6 + 2 * i))
    inj.write(folder / "p09-poses.mcap", inj.session_messages(frames=0))
    return folder


def with_cluster(path: Path, raw: Path, **cluster: object) -> str:
    """Write the project's params for `raw` with these `cluster` keys."""
    params_file(path, raw_dir=raw, workers=0)
    data = yaml.safe_load(path.read_text())
    data["cluster"] = {**data.get("cluster", {}), **cluster}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def files(out: Path) -> dict[str, bytes]:
    """Return {relative path: bytes} of every file under out, the summary included."""
    return {str(f.relative_to(out)): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}


def stage(tmp: Path, raw: Path, name: str, cores: int) -> tuple[dict[str, bytes], dict]:
    """Run head pose with `cores` for the local executor; return its files and its perf record."""
    params = with_cluster(tmp / f"{name}.yaml", raw, cores=cores)
    out, perf = tmp / name, tmp / f"perf-{name}"
    s = run_all(*HEAD_POSE[:1], out, params, HEAD_POSE[1], perf_dir=perf)
    assert s["ran"] == ["p00-reach.mcap", "p01-reach.mcap", "p02-reach.mcap"]
    assert list(s["without_role"]) == ["p09-poses.mcap"]
    return files(out), json.loads((perf / "head-pose.json").read_text())


def test_side_by_side_and_split_frames_give_the_bytes_of_one_at_a_time(
        raw: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    serial, p1 = stage(tmp_path, raw, "one", cores=1)
    side, p2 = stage(tmp_path, raw, "side", cores=2)  # 4 recordings > 2 cores: a process each
    split, p8 = stage(tmp_path, raw, "split", cores=8)  # 4 < 8 cores: 2 frame workers each
    assert side == serial and split == serial
    assert any(k.endswith(".stamp.json") for k in serial) and "_summary.json" in serial
    # where it ran: one at a time here, with the stage's own workers
    one = p1["recordings"]
    assert {r["node"] for r in one.values()} == {str(os.getpid())}
    assert {r["workers"] for r in one.values()} == {None}
    # two processes, one frame worker each (the frames in the recording's process), but the last
    # large recording gets 2, sharing the cores through core tokens (no idle core at the end);
    # then 8 // 4 = 2 frame workers each (all four start at once: no tail)
    ran = [r for r in p2["recordings"].values() if r["status"] == "ran"]
    assert {k: r["workers"] for k, r in p2["recordings"].items() if r["status"] == "ran"} == \
        {"p02-reach.mcap": 1, "p01-reach.mcap": 1, "p00-reach.mcap": 2}
    assert str(os.getpid()) not in {r["node"] for r in ran}
    assert {r["workers"] for r in p8["recordings"].values() if r["status"] == "ran"} == {2}
    assert p2["recordings"]["p09-poses.mcap"]["status"] == "without_role"
    assert p2["executor"] == "local" and all(r["retries"] == 0 for r in ran)
    assert all(r["seconds"] > 0 for r in ran)
    assert not any("to_start_s" in r for r in ran)  # Ray's timings only where Ray ran it
    err = capfd.readouterr().err.splitlines()
    lines = [ln for ln in err if ln.startswith("head-pose: [")]
    assert len(lines) == 12 and sum(" ran on " in ln for ln in lines) == 9  # one per recording
    # largest recording first, in every run (so a long one never starts last and runs alone)
    assert all("p02-reach.mcap" in lines[k] for k in (0, 4, 8)), lines


def test_a_second_run_finds_every_recording_up_to_date(raw: Path, tmp_path: Path) -> None:
    params = with_cluster(tmp_path / "p.yaml", raw, cores=2)
    out = tmp_path / "out"
    run_all(*HEAD_POSE[:1], out, params, HEAD_POSE[1])
    before = files(out)
    again = run_all(*HEAD_POSE[:1], out, params, HEAD_POSE[1])
    assert again["ran"] == [] and len(again["up_to_date"]) == 3
    assert files(out) == before  # _summary.json included: what a run did is not in it


def test_ray_not_installed_is_one_error_line(raw: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    params = with_cluster(tmp_path / "p.yaml", raw, executor="ray")
    out = tmp_path / "out"
    rc = main(["head-pose", "--out", str(out), "--params", params, "--sections", "roles",
               "head_pose", "--perf-dir", str(tmp_path / "perf")])
    err = capsys.readouterr().err.splitlines()
    assert rc == 1 and err == ["error: cluster.executor is ray but Ray is not installed: "
                               "pip install -e '.[ray]' (or `make ray`)"]
    assert not out.exists() and not (tmp_path / "perf").exists()


def test_cluster_section_defaults_and_bad_values(tmp_path: Path) -> None:
    p = tmp_path / "p.yaml"
    p.write_text("dataset: {raw_dir: x}\n")
    assert load_cluster(p) == ClusterParams(executor="local", ray_address="auto", max_retries=3)
    p.write_text("cluster: {executor: slurm}\n")
    with pytest.raises(ParamsError, match=r"cluster.executor: must be one of local, ray"):
        load_cluster(p)
    p.write_text("cluster: {max_retries: -1}\n")
    with pytest.raises(ParamsError, match=r"cluster.max_retries: must be >= 0"):
        load_cluster(p)


def test_an_error_in_a_side_by_side_recording_is_one_line_naming_the_params_given(
        raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    p = Path(with_cluster(tmp_path / "p.yaml", raw, cores=2))  # the workers see a copy of it
    data = yaml.safe_load(p.read_text())
    data["head_pose"]["chunk_frames"] = 0
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    rc = main(["head-pose", "--out", str(out), "--params", str(p), "--sections", "roles",
               "head_pose", "--perf-dir", str(tmp_path / "perf")])
    err = capsys.readouterr().err.splitlines()
    assert rc == 1 and err == [f"error: {p}:head_pose.chunk_frames: must be >= 1, got 0"]
    assert not list(out.glob("*.stamp.json"))


def test_only_the_last_large_recording_gets_frame_workers() -> None:
    from stages.core.executor import side_by_side_workers

    reach, poses = 450, 19  # MB: the sample's reach and pose sessions, largest first
    assert side_by_side_workers([reach] * 5 + [poses] * 5, 2, 2) == [1, 1, 1, 1, 2] + [1] * 5
    assert side_by_side_workers([reach] * 2, 2, 2) == [1, 1]  # both start at once: no tail
    assert side_by_side_workers([reach] * 20, 16, 16) == [1] * 19 + [4]  # TAIL_WORKERS
    assert side_by_side_workers([reach] * 6, 16, 4) == [4] * 5 + [4]  # 16 // 4 each already
    assert side_by_side_workers([reach], 2, 1) == [None]  # one: the stage's own workers
