"""params.yaml is one typed tree: pipeline order, every section strict, values = the defaults."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from stages.core.errors import ParamsError
from stages.params_tree import TREE, load_tree, section_class

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"

# Where params.yaml holds other values than the dataclass defaults, on purpose.
DIFFER_ON_PURPOSE = {
    # the seeds' per-model settings; TrainParams keeps none of its own (each model's config class
    # has its defaults, compared below)
    "train.models",
}


def test_sections_in_pipeline_order() -> None:
    assert list(yaml.safe_load(PARAMS.read_text())) == list(TREE)
    stages = list(yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"])
    per_stage = [s for s in TREE if s in stages]  # sections named after a dvc.yaml stage
    assert per_stage == [s for s in stages if s in per_stage]


def test_params_file_values_are_the_dataclass_defaults() -> None:
    tree = load_tree(PARAMS)
    differ = []
    for key, got in tree.items():
        cls = type(got)
        try:
            default = cls()
        except TypeError:  # no defaults: these settings live in params.yaml only
            assert key in {"dataset", "sample"} or key.startswith("train.models."), key
            continue
        for f in dataclasses.fields(cls):
            if getattr(got, f.name) != getattr(default, f.name):
                differ.append(f"{key}.{f.name}")
    assert differ == sorted(DIFFER_ON_PURPOSE)


def test_a_deleted_section_is_an_error_not_defaults(tmp_path: Path) -> None:
    data = yaml.safe_load(PARAMS.read_text())
    for section in ("ingest", "evaluate", "report", "dataset"):
        cut = {k: v for k, v in data.items() if k != section}
        path = tmp_path / f"no-{section}.yaml"
        path.write_text(yaml.safe_dump(cut))
        with pytest.raises(ParamsError, match=f"missing section '{section}'"):
            load_tree(path)


def test_class_names_are_unique() -> None:
    seen: dict[str, type] = {}

    def walk(cls: type) -> None:
        if cls.__name__ in seen:
            assert seen[cls.__name__] is cls, f"two classes named {cls.__name__}"
            return
        seen[cls.__name__] = cls
        for f in dataclasses.fields(cls):
            t = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            if isinstance(t, type) and dataclasses.is_dataclass(t):
                walk(t)

    for s in TREE:
        walk(section_class(s))
    assert len(seen) >= len(TREE)
