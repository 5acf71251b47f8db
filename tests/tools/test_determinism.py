"""Same recordings and params give the same bytes: per-recording stages (1 vs 2 workers, fresh
folders) and the dataset stages built on them (reach, hand motion, splits)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "faults"))
import inject as inj

from stages.per_recording import run_all
from stages.pipeline import motion_dataset, reach_dataset, split

ROOT = Path(__file__).resolve().parents[2]
CODE = ["stages/core", "stages/io"]
# command -> (output folder, params sections, stage code, suffix), as dvc.yaml runs them
STAGES = {
    "ingest": ("interim", ["roles", "ingest"], ["stages/pipeline/ingest.py"], ""),
    "head-pose": ("head_pose", ["roles", "head_pose"],
                  ["stages/pipeline/head_pose.py", "stages/vision"],
                  ".parquet"),
    "hand-track": ("hand_track", ["roles", "hand_track"], ["stages/pipeline/hand_track.py",
                                                           "stages/vision"], ".parquet"),
    "ee-labels": ("ee", ["roles", "ee_labels"],
                  ["stages/pipeline/ee_labels.py", "stages/kinematics"],
                  ".parquet"),
    "glove": ("glove", ["roles", "glove"], ["stages/pipeline/glove.py", "stages/kinematics"],
              ".parquet"),
}  # fmt: skip


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("raw")
    inj.write(d / "s01-reach.mcap", inj.session_messages())
    inj.write(d / "p01-poses.mcap", inj.poses_session())
    return d


def _params(path: Path, raw: Path, workers: int) -> Path:
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    data["dataset"]["raw_dir"] = str(raw)
    for stage in ("head_pose", "hand_track"):
        data[stage]["workers"] = workers
        data[stage]["chunk_frames"] = 2  # several chunks, so two workers share the frames
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _run(out: Path, params: Path) -> None:
    for cmd, (folder, sections, code, suffix) in STAGES.items():
        run_all(cmd, out / folder, str(params), sections, CODE + code, suffix)
    d = out / "datasets"
    feats = ["--interim", str(out / "interim")]
    assert reach_dataset.main(["--params", str(params), *feats, "--hand-track",
                               str(out / "hand_track"), "--head-pose", str(out / "head_pose"),
                               "--ee", str(out / "ee"), "-o", str(d / "reach.parquet"),
                               "--metrics", str(d / "reach.json")]) == 0  # fmt: skip
    assert motion_dataset.main(["--params", str(params), *feats, "--glove", str(out / "glove"),
                                "-o", str(d / "hand_motion.parquet"),
                                "--norm", str(d / "hand_motion.norm.json"),
                                "--metrics", str(d / "motion.json")]) == 0  # fmt: skip
    assert split.main(["--params", str(params), "--reach", str(d / "reach.parquet"),
                       "--motion", str(d / "hand_motion.parquet"),
                       "-o", str(d / "splits.json")]) == 0  # fmt: skip


def _files(out: Path) -> dict[str, bytes]:
    return {str(f.relative_to(out)): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}


def test_two_runs_give_the_same_bytes(raw: Path, tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.chdir(ROOT)  # code versions name code paths relative to the root, as in dvc.yaml
    a, b = tmp_path / "a", tmp_path / "b"
    _run(a, _params(tmp_path / "p1.yaml", raw, workers=1))
    _run(b, _params(tmp_path / "p2.yaml", raw, workers=2))
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    stamps = [k for k in fa if k.endswith(".stamp.json")]
    assert len(stamps) == 2 * len(STAGES) - 3  # the poses session: no cameras, no joints
    for k in stamps:  # the stamp holds the params section, workers included; the rest is equal
        sa, sb = json.loads(fa.pop(k)), json.loads(fb.pop(k))
        assert sa["recording"] == sb["recording"] and sa["version"] == sb["version"]
    different = [k for k in fa if fa[k] != fb[k]]
    assert not different, different
    parquets = [k for k in fa if k.endswith(".parquet")]
    assert len(parquets) == 17 and "datasets/hand_motion.parquet" in parquets
    motion = json.loads(fa["datasets/motion.json"])
    assert motion["kept"] == 10, motion  # 5 poses x 2 repetitions: the datasets are not empty
    assert json.loads(fa["head_pose/s01-reach.metrics.json"])["face_found"] == 8


@pytest.mark.slow
def test_whole_pipeline_twice_from_scratch_gives_the_same_bytes() -> None:
    """`make determinism-small`: all of dvc.yaml run from scratch in two folders, same bytes."""
    runs = Path(tempfile.mkdtemp(prefix="test-determinism-"))  # not tmp_path: pytest prunes old
    try:  # basetemps at each session's start, and this runs for minutes
        out = runs / "result.json"
        res = subprocess.run([sys.executable, "-m", "stages.tools.determinism", "--small", "--keep",
                              str(runs / "runs"), "--json", str(out)], cwd=ROOT,
                             capture_output=True, text=True)  # fmt: skip
        assert res.returncode == 0, res.stdout + res.stderr[-3000:]
        got = json.loads(out.read_text())
        assert got["stages"] == 36 and got["stages_differ"] == [] and got["files_differ"] == []
        assert got["files"] > 150  # every output file of every stage, models and plots included
        work = runs / "runs" / "a" / "work"
        assert (work / "reports" / "index.html").stat().st_size > 10_000
        perf = sorted(p.name for p in (work / "reports" / "perf").iterdir())
        assert "gru.train.json" in perf and "gru.latency.json" in perf  # timings went there
    finally:
        shutil.rmtree(runs, ignore_errors=True)


def test_the_comparison_names_each_differing_stage_and_file(tmp_path: Path) -> None:
    from stages.tools.determinism import compare, digests, lock_outs, outputs

    runs = {}
    for run, byte in (("a", b"1"), ("b", b"2")):
        root = tmp_path / run
        (root / "data" / "m").mkdir(parents=True)
        (root / "data" / "m" / "w.bin").write_bytes(b"same")
        (root / "data" / "m" / "h.json").write_bytes(byte)
        (root / "dvc.lock").write_text(yaml.safe_dump({"schema": "2.0", "stages": {
            "train": {"outs": [{"path": "data/m", "md5": f"{byte.decode()}.dir"}]},
            "split": {"outs": [{"path": "data/s.json", "md5": "x"}]}}}))
        runs[run] = (digests(outputs(root / "dvc.lock"), root), lock_outs(root / "dvc.lock"))
    (fa, la), (fb, lb) = runs["a"], runs["b"]
    assert sorted(fa) == ["data/m/h.json", "data/m/w.bin"]  # a missing output is no file
    assert compare(fa, fb) == ["data/m/h.json"]
    assert compare({k: str(v) for k, v in la.items()}, {k: str(v) for k, v in lb.items()}) == [
        "train"]
