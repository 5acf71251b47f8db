"""Same recordings and params give the same bytes: per-recording stages (1 vs 2 workers, fresh
folders) and the dataset stages built on them (reach, hand motion, splits)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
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


def _above_the_pin() -> bool:
    """Return whether this CPU dispatches above the pinned level when the pins are off."""
    from stages.tools.determinism import levels

    return levels({"REACHCAST_PORTABLE": "0"}).get("numpy") == "AVX512"


@pytest.fixture(scope="module")
def whole_runs() -> Iterator[tuple[dict, Path]]:
    """`make determinism-small`, run once for the module: all of dvc.yaml from scratch in two
    folders; on a CPU above the pinned level the second run is capped (an AVX2-only machine)."""
    from stages.cpu import machine_env

    runs = Path(tempfile.mkdtemp(prefix="test-determinism-"))  # not tmp_path: pytest prunes old
    try:  # basetemps at each session's start, and this runs for minutes
        out = runs / "result.json"
        capped = ["--capped"] if _above_the_pin() else []
        res = subprocess.run([sys.executable, "-m", "stages.tools.determinism", "--small", "--keep",
                              str(runs / "runs"), "--json", str(out), *capped], cwd=ROOT,
                             env=machine_env(), capture_output=True, text=True)  # fmt: skip
        assert res.returncode == 0, res.stdout + res.stderr[-3000:]
        yield json.loads(out.read_text()), runs / "runs" / "a" / "work"
    finally:
        shutil.rmtree(runs, ignore_errors=True)


@pytest.mark.slow
def test_whole_pipeline_twice_from_scratch_gives_the_same_bytes(whole_runs: tuple[dict, Path]
                                                                 ) -> None:  # fmt: skip
    """`make determinism-small`: all of dvc.yaml run from scratch in two folders, same bytes."""
    got, work = whole_runs
    assert got["stages"] == 37 and got["stages_differ"] == [] and got["files_differ"] == []
    assert got["files"] > 150  # every output file of every stage, models and plots included
    assert (work / "reports" / "index.html").stat().st_size > 10_000
    perf = sorted(p.name for p in (work / "reports" / "perf").iterdir())
    assert "gru.train.json" in perf and "gru.latency.json" in perf  # timings went there


@pytest.mark.slow
def test_a_run_capped_at_avx2_gives_the_bytes_of_this_cpus_run(whole_runs: tuple[dict, Path]
                                                                ) -> None:  # fmt: skip
    """The pins on one machine: native dispatch (reachcast pinning itself in every process)
    against every library capped at AVX2 by its own switch, 0 files differ."""
    if not _above_the_pin():
        pytest.skip("this CPU's best level is the pinned one (AVX2): a capped run is the same "
                    "run, so the check needs a CPU with AVX-512")
    got, _ = whole_runs
    assert got["capped"], got
    native, capped = got["levels"]
    assert set(native.values()) == {"AVX2"} and set(capped.values()) == {"AVX2"}, got["levels"]
    assert got["stages_differ"] == [] and got["files_differ"] == [], got


def test_with_the_pins_off_this_cpu_computes_other_bits() -> None:
    """The check above can fail: on an AVX-512 CPU NumPy's own kernels round otherwise, so a
    process without the pins gives other bytes for the same float32 work."""
    if not _above_the_pin():
        pytest.skip("this CPU's best level is the pinned one (AVX2)")
    from stages.cpu import machine_env

    code = ("import stages, hashlib, numpy as np\n"
            "x = np.linspace(-40, 40, 1 << 16, dtype=np.float32)\n"
            "y = np.concatenate([np.sin(x), np.exp(x / 8), np.log1p(np.abs(x)), np.tanh(x)])\n"
            "print(hashlib.sha256(y.tobytes()).hexdigest())")
    def digest(extra: dict[str, str]) -> str:
        return subprocess.run([sys.executable, "-c", code], env={**machine_env(), **extra},
                              capture_output=True, text=True, check=True).stdout.strip()
    pinned, capped = digest({}), digest({"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                                         "REACHCAST_PORTABLE": "0"})
    assert pinned == capped  # reachcast's pin is NumPy's own switch
    assert digest({"REACHCAST_PORTABLE": "0"}) != pinned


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
