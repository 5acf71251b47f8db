"""One output rule: `-o` never names pipeline data, the lock, the recordings or a special file.

Cases from the red team's round two (issue 27, items 2 to 5), each run as a user would.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from test_outputs_safety import ROOT, cli, one_error, params, rec  # noqa: F401  (fixtures)

from stages.core.outputs import OutputError, check_not_pipeline, check_output, pipeline_paths


@pytest.mark.parametrize(("command", "target", "what"), [
    ("annotate", "data/models/gaze_mlp/predictions.parquet", "an output of the pipeline's stage"),
    ("annotate", "data/datasets/splits.json", "of the pipeline's stage"),
    ("annotate", "dvc.lock", "the pipeline's lock"),
    ("glove", "data/datasets/reach.parquet", "of the pipeline's stage"),
    ("ee-labels", "dvc.yaml", "the pipeline file"),
    ("glove", "stages/core/x.parquet", "is inside stages/core, an input of the pipeline's stage"),
    ("annotate", "data/raw/sample/ann.mcap", "inside data/raw/sample, the recordings folder"),
])  # fmt: skip
def test_o_onto_pipeline_data_is_one_error_and_nothing_changes(
        rec: Path, params: Path, command: str, target: str, what: str) -> None:  # noqa: F811
    dest = ROOT / target
    before = dest.read_bytes() if dest.is_file() else None
    p = cli(command, rec, "-o", target, "--params", params)
    one_error(p, target, what, "refusing to write there")
    assert (dest.read_bytes() if dest.is_file() else None) == before


def test_report_o_onto_the_lock_or_a_dataset_is_refused(params: Path) -> None:  # noqa: F811
    for target in ("dvc.lock", "data/datasets/reach.parquet"):
        dest = ROOT / target
        before = dest.read_bytes() if dest.is_file() else None
        one_error(cli("report", "-o", target, "--params", params), target, "refusing")
        assert (dest.read_bytes() if dest.is_file() else None) == before


def test_a_stage_may_still_write_its_own_folder(tmp_path: Path) -> None:
    """The DVC stages write their own outputs: those are not protected for them."""
    protected, own = pipeline_paths(ROOT, "stages.pipeline.head_pose", "data/raw/sample")
    paths = dict(protected)
    assert ROOT / "data/features/head_pose" not in paths
    assert own == [ROOT / "data/features/head_pose"]
    assert ROOT / "data/features/hand_track" in paths and ROOT / "data/raw/sample" in paths
    assert ROOT / "data/features" in paths  # the report reads the whole folder
    check_not_pipeline(ROOT / "data/features/head_pose/p01-reach.parquet", protected, own=own)
    with pytest.raises(OutputError, match="is inside data/features, an input"):
        check_not_pipeline(ROOT / "data/features/head_pose/p01-reach.parquet", protected)
    with pytest.raises(OutputError, match=r"contains data/.*: replacing it would delete it"):
        check_not_pipeline(ROOT / "data", protected, folder=True)  # the deepest one it holds
    with pytest.raises(OutputError, match=r"contains data/raw/sample, the recordings folder"):
        check_not_pipeline(ROOT / "data/raw", protected, folder=True)
    # every stage module run as dvc.yaml runs it may write its outputs, matrix stages included
    for module, out in (("stages.pipeline.reach_dataset", "data/datasets/reach.parquet"),
                        ("stages.pipeline.train", "data/models/fusion_mlp/config.json"),
                        ("stages.pipeline.evaluate", "reports/metrics/gru.json"),
                        ("stages.pipeline.report", "reports/index.html")):
        mine, theirs = pipeline_paths(ROOT, module, None)
        check_not_pipeline(ROOT / out, mine, own=theirs)
    mine, theirs = pipeline_paths(ROOT, "stages.pipeline.train", None)
    with pytest.raises(OutputError, match="an output of the pipeline's stage split"):
        check_not_pipeline(ROOT / "data/datasets/splits.json", mine, own=theirs)


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root")
@pytest.mark.parametrize("command", ["glove", "ee-labels", "annotate"])
def test_o_onto_a_device_or_fifo_is_refused_and_the_node_stays(
        rec: Path, params: Path, tmp_path: Path, command: str) -> None:  # noqa: F811
    null = tmp_path / "null"
    os.mknod(null, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # a copy of /dev/null
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for node in (null, fifo):
        one_error(cli(command, rec, "-o", node, "--params", params), str(node),
                  "not a regular file")
    assert stat.S_ISCHR(null.stat().st_mode) and stat.S_ISFIFO(fifo.stat().st_mode)


def test_check_output_refuses_a_fifo_without_root(tmp_path: Path) -> None:
    fifo = tmp_path / "out.parquet"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        check_output(fifo, [])
    assert stat.S_ISFIFO(fifo.stat().st_mode)
