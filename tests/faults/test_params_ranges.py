"""Params that cannot be right: one `error:` line naming the key, exit 1, no traceback or output."""

from __future__ import annotations

import copy
import dataclasses
import os
import subprocess
import sys
import types
import typing
from pathlib import Path
from typing import Any

import inject as inj
import pytest
import yaml

from stages.core.errors import ParamsError
from stages.core.executor import ClusterParams
from stages.core.folds import SplitParams
from stages.core.params import Rule, load_section, rule_of
from stages.core.tf import Extrinsics
from stages.io.roles import Roles
from stages.models import registry
from stages.models.baselines import MinJerkConfig, NoConfig
from stages.models.linear import LinearConfig
from stages.models.mlp import MLPConfig
from stages.models.motion import MotionTrainParams
from stages.models.reach_run import ReachTrainParams
from stages.models.rnn import RNNConfig
from stages.models.transformer import TransformerConfig
from stages.pipeline.ee_labels import EeParams
from stages.pipeline.evaluate import EvalParams
from stages.pipeline.export_lerobot import ExportParams
from stages.pipeline.glove import GloveParams
from stages.pipeline.hand_track import HandTrackParams
from stages.pipeline.head_pose import HeadPoseParams
from stages.pipeline.ingest import IngestParams
from stages.pipeline.motion_dataset import MotionDatasetParams
from stages.pipeline.reach_dataset import ReachDatasetParams
from stages.pipeline.report import ReportParams
from stages.pipeline.sample import SampleParams, SmallPreset
from stages.pipeline.train import TrainParams, load_train_params
from stages.sim.lab import LabParams
from stages.vision.board import BoardParams

ROOT = Path(__file__).resolve().parents[2]
PROJECT = yaml.safe_load((ROOT / "params.yaml").read_text())
NAN = float("nan")

# params.yaml key -> its dataclass; one train.models entry per config class
SECTIONS: dict[str, type] = {
    "roles": Roles,
    "ingest": IngestParams,
    "head_pose": HeadPoseParams,
    "hand_track": HandTrackParams,
    "hand_track.extrinsics": Extrinsics,
    "hand_track.board": BoardParams,
    "head_pose.extrinsics": Extrinsics,
    "ee_labels": EeParams,
    "glove": GloveParams,
    "reach_dataset": ReachDatasetParams,
    "split": SplitParams,
    "motion_dataset": MotionDatasetParams,
    "train": TrainParams,
    "train.reach": ReachTrainParams,
    "train.motion": MotionTrainParams,
    "train.models.gaze_mlp": MLPConfig,
    "train.models.min_jerk": MinJerkConfig,
    "train.models.stable_var": LinearConfig,
    "train.models.gru": RNNConfig,
    "train.models.transformer": TransformerConfig,
    "evaluate": EvalParams,
    "export": ExportParams,
    "sample": SampleParams,
    "sample.small": SmallPreset,
    "sample.lab": LabParams,
    "report": ReportParams,
    "cluster": ClusterParams,
}
UNBOUNDED = {  # any finite value can be right
    "train.models.stable_var.init_gain",  # A_1's starting gain
    *(f"{s}.extrinsics.{f}" for s in ("hand_track", "head_pose")
      for f in ("translation", "rotation_xyzw")),  # a pose (the rotation is normalised on use)
}
ABSENT = {  # a valid value for optional sections the project's params.yaml leaves null
    "extrinsics": {"translation": [0.1, 0.2, 0.3], "rotation_xyzw": [0.0, 0.0, 0.0, 1.0]},
    "board": {"squares_x": 3, "squares_y": 3, "square_length_m": 0.03, "marker_length_m": 0.02},
}
ENUMS = {  # string fields with a fixed vocabulary -> one allowed value
    "roles.time_source": "log", "head_pose.neutral": "none",
    "hand_track.dictionary": "DICT_6X6_250", "hand_track.board.type": "charuco",
    "glove.hand": "left", "reach_dataset.refine": "none", "motion_dataset.normalization": "zscore",
    "train.device": "cpu", "train.reach.gaze": "mean", "train.models.gaze_mlp.activation": "relu",
    "sample.preset": "clean", "cluster.executor": "ray", "export.codec": "h264",
}  # fmt: skip


def load(path: Path, key: str) -> Any:
    """Load the dataclass of `key` from a params file the way its stage does."""
    top, *rest = key.split(".")
    if rest in (["extrinsics"], ["board"]):
        return getattr(load_section(SECTIONS[top], top, path), rest[0])
    if top == "train":
        tp = load_train_params(path)
        if key.startswith("train.models."):
            return registry.model_config(key.split(".")[2], tp.models, str(path))
        return tp if key == "train" else getattr(tp, key.split(".")[1])
    got = load_section(SECTIONS[top], top, path)
    return getattr(got, rest[0]) if top == "sample" and rest else got


def with_value(path: Path, dotted: str, value: Any) -> Path:
    """Write the project's params.yaml with one key (a.b.c) set to value."""
    data = copy.deepcopy(PROJECT)
    *parents, last = dotted.split(".")
    node = data
    for k in parents:
        if node[k] is None:
            node[k] = copy.deepcopy(ABSENT[k])
        node = node[k]
    node[last] = value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def numeric(tp: Any) -> tuple[type, bool] | None:
    """Return (int or float, is a list) for a numeric field type, else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    if typing.get_origin(tp) is tuple:
        inner = {a for a in typing.get_args(tp) if a is not Ellipsis}
        return (inner.pop(), True) if inner <= {int} or inner <= {float} else None
    return (tp, False) if tp in (int, float) else None


def outside(rule: Rule) -> list[float]:
    """Return one value just outside each bound of the rule."""
    vals = []
    if rule.gt is not None:
        vals.append(rule.gt)
    if rule.ge is not None:
        vals.append(rule.ge - 1)
    if rule.lt is not None:
        vals.append(rule.lt)
    if rule.le is not None:
        vals.append(rule.le + 1)
    return vals


def sweep() -> list[Any]:
    """Return (key, field, bad value, expected message tail) for every numeric field."""
    cases = []
    for key, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            kind = numeric(hints[f.name])
            if kind is None:
                continue
            tp, is_list = kind
            rule = rule_of(f)
            base = PROJECT
            for k in key.split("."):
                base = base[k] if base[k] is not None else ABSENT[k]
            current = base.get(f.name)
            if is_list and current is None:
                current = [1.0] * (rule.length or 1)
            # train.models is read whole by TrainParams first: its NaNs are refused there
            as_int = tp is int and not key.startswith("train.models.")
            nan_tail = "expected an integer, got nan" if as_int else \
                "must be a finite number, got nan"
            for bad, tail in [(NAN, nan_tail)] + [
                (tp(v), f"must be {rule.bounds()}, got {tp(v):g}") for v in outside(rule)
            ]:
                value = [bad, *current[1:]] if is_list else bad
                name = f"{f.name}[0]" if is_list else f.name
                cases.append(pytest.param(key, name, value, tail, id=f"{key}.{name}={bad}"))
    return cases


@pytest.mark.parametrize(("key", "name", "value", "tail"), sweep())
def test_every_numeric_field_refuses_nan_and_out_of_range(tmp_path: Path, key: str, name: str,
                                                          value: Any, tail: str) -> None:
    field = name.split("[")[0]
    p = with_value(tmp_path / "params.yaml", f"{key}.{field}", value)
    with pytest.raises(ParamsError) as e:
        load(p, key)
    assert str(e.value) == f"{p}:{key}.{name}: {tail}"


def test_the_sweep_covers_every_numeric_field() -> None:
    n_fields = 0
    for key, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if numeric(hints[f.name]) is None:
                continue
            n_fields += 1
            rule = rule_of(f)
            bounded = any(b is not None for b in (rule.gt, rule.ge, rule.lt, rule.le))
            assert bounded or f"{key}.{f.name}" in UNBOUNDED, f"{key}.{f.name} has no range"
            assert rule.finite, f"{key}.{f.name} lets NaN through"
    assert n_fields >= 110  # 116 today; a drop means a section fell out of SECTIONS


def test_sections_cover_the_project_params_and_every_model_config() -> None:
    assert {k.split(".")[0] for k in SECTIONS} | {"dataset"} == set(PROJECT)
    for key, cls in SECTIONS.items():  # every nested params dataclass is swept too
        for name, tp in typing.get_type_hints(cls).items():
            inner = [a for a in (typing.get_args(tp) or (tp,)) if dataclasses.is_dataclass(a)]
            assert not inner or f"{key}.{name}" in SECTIONS, f"{key}.{name} is not in SECTIONS"
    covered = {cls for k, cls in SECTIONS.items() if k.startswith("train.models.")}
    configs = {s.config for s in registry.MODELS.values()} - {NoConfig}
    assert configs == covered


@pytest.mark.parametrize(("key", "good"), ENUMS.items())
def test_enums_refuse_unknown_values_and_take_known_ones(tmp_path: Path, key: str,
                                                         good: str) -> None:
    section, field = key.rsplit(".", 1)
    assert getattr(load(with_value(tmp_path / "ok.yaml", key, good), section), field) == good
    p = with_value(tmp_path / "bad.yaml", key, "bogus")
    with pytest.raises(ParamsError) as e:
        load(p, section)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{key}: must be one of ") and msg.endswith("; got 'bogus'")
    assert good in msg


def same(obj: Any, raw: Any) -> bool:
    """Return whether a loaded value equals its YAML value (lists as tuples, sections by field)."""
    if dataclasses.is_dataclass(obj):
        return all(same(getattr(obj, k), v) for k, v in raw.items())
    if isinstance(obj, tuple):
        return len(obj) == len(raw) and all(same(a, b) for a, b in zip(obj, raw, strict=True))
    return bool(obj == raw) and isinstance(obj, bool) == isinstance(raw, bool)


def test_the_project_params_load_through_every_class() -> None:
    for key in SECTIONS:
        raw = PROJECT
        for k in key.split("."):
            raw = raw[k]
        got = load(ROOT / "params.yaml", key)
        if raw is None:  # an optional section the project leaves out
            assert got is None, key
            continue
        assert isinstance(got, SECTIONS[key])
        assert same(got, raw), key
    assert load(ROOT / "params.yaml", "glove").output_rate_hz == 10.0
    for name in registry.MODELS:  # every model of the matrix, not only one per class
        registry.model_config(name, PROJECT["train"]["models"], "params.yaml")


# --- the reported cases, through the real CLI --------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small session with every role, written once for the module."""
    path = tmp_path_factory.mktemp("rec") / "p01-reach.mcap"
    inj.write(path, inj.session_messages())
    return path


def reachcast(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run `python -m stages.cli ARGV` as a user would; return the finished process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stages.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


CLI_CASES = [
    ("glove", "glove.output_rate_hz", 0, "must be > 0, got 0"),  # was ZeroDivisionError
    ("glove", "glove.input_rate_hz", NAN, "must be a finite number, got nan"),  # was a traceback
    ("glove", "glove.max_gap_s", NAN, "must be a finite number, got nan"),  # was a traceback
    ("glove", "glove.input_rate_hz", -100, "must be > 0, got -100"),  # was 0 rows, exit 0
    ("glove", "glove.scale_deg", 0, "must be > 0, got 0"),  # was 3,720 inf/NaN cells
    ("head-pose", "head_pose.chunk_frames", 0, "must be >= 1, got 0"),  # was a traceback
    ("hand-track", "hand_track.chunk_frames", -5, "must be >= 1, got -5"),  # was a traceback
    ("glove", "roles.time_source", "bogus", "must be one of header, log; got 'bogus'"),
    ("ingest", "roles.time_source", "bogus", "must be one of header, log; got 'bogus'"),
    ("ingest", "ingest.gap_factor", 0.5, "must be > 1, got 0.5"),
    ("ee-labels", "roles.time_source", "bogus", "must be one of header, log; got 'bogus'"),
]


def assert_refused(proc: subprocess.CompletedProcess[str], line: str) -> None:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines() == [line]
    assert proc.stderr == line + "\n"
    assert proc.stdout == ""


@pytest.mark.parametrize(("command", "key", "value", "reason"), CLI_CASES,
                         ids=[f"{c[0]}:{c[1]}={c[2]}" for c in CLI_CASES])
def test_reported_cases_give_one_error_line(tmp_path: Path, recording: Path, command: str,
                                            key: str, value: Any, reason: str) -> None:
    p = with_value(tmp_path / "params.yaml", key, value)
    out = tmp_path / ("out" if command == "ingest" else "out.parquet")
    proc = reachcast(command, str(recording), "-o", str(out), "--params", str(p), cwd=tmp_path)
    assert_refused(proc, f"error: {p}:{key}: {reason}")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["params.yaml"]  # nothing written


def test_the_unchanged_params_run(tmp_path: Path, recording: Path) -> None:
    """The control: the same recording and an unchanged copy of params.yaml give a table."""
    p = with_value(tmp_path / "params.yaml", "glove.scale_deg", 360.0)
    proc = reachcast("glove", str(recording), "-o", str(tmp_path / "out.parquet"), "--params",
                     str(p), cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out.parquet").stat().st_size > 0
    assert proc.stdout.startswith("glove: 60 of 60 frames")


def test_invalid_yaml_is_one_line_with_its_position(tmp_path: Path, recording: Path) -> None:
    text = (ROOT / "params.yaml").read_text()
    assert text.count("  hand: right ") == 1
    p = tmp_path / "params.yaml"
    p.write_text(text.replace("  hand: right ", "  hand: [right "))
    line_no = text[: text.index("  hand: right ")].count("\n") + 2  # the flow list ends there
    proc = reachcast("glove", str(recording), "-o", str(tmp_path / "out.parquet"), "--params",
                     str(p), cwd=tmp_path)  # fmt: skip
    assert_refused(proc, f"error: {p}: not valid YAML (line {line_no}, column 3: "
                         "expected ',' or ']', but got '<scalar>')")  # fmt: skip
    assert sorted(x.name for x in tmp_path.iterdir()) == ["params.yaml"]


def test_nan_is_refused_for_a_float_inside_a_list(tmp_path: Path, recording: Path) -> None:
    """hand_track.intrinsics [fx, fy, cx, cy]: NaN focal length and a 3-value list refused."""
    p = with_value(tmp_path / "params.yaml", "hand_track.intrinsics", [NAN, 500.0, 320.0, 240.0])
    proc = reachcast("hand-track", str(recording), "-o", str(tmp_path / "o.parquet"),
                     "--params", str(p), cwd=tmp_path)  # fmt: skip
    assert_refused(proc, f"error: {p}:hand_track.intrinsics[0]: must be a finite number, got nan")
    p = with_value(tmp_path / "params.yaml", "hand_track.intrinsics", [500.0, 500.0, 320.0])
    with pytest.raises(ParamsError) as e:
        load(p, "hand_track")
    assert str(e.value) == f"{p}:hand_track.intrinsics: must have 4 values, got 3"


def test_transformer_heads_must_divide_d_model(tmp_path: Path) -> None:
    """torch asserts d_model % heads == 0 deep in training; the loader names the key first."""
    p = with_value(tmp_path / "params.yaml", "train.models.transformer.heads", 3)
    with pytest.raises(ParamsError) as e:
        load(p, "train.models.transformer")
    assert str(e.value) == f"{p}:train.models.transformer.heads: must divide d_model (32), got 3"
    p = with_value(tmp_path / "params.yaml", "train.models.transformer.heads", 8)
    assert load(p, "train.models.transformer").heads == 8
