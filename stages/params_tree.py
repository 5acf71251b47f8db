"""params.yaml as one typed tree: every top-level section, in pipeline order, and its dataclass.

Each section is loaded by the one strict loader (stages.core.params.load_section: unknown keys,
missing sections and values out of range are errors); `train.models.<name>` by the model
registry. The classes live beside the code that reads them and are imported on use.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from stages.core.params import load_section, load_yaml

# section -> "module:Class", in the order params.yaml lists them: what to process and how to
# run it, then one section per stage in dvc.yaml's order.
TREE: dict[str, str] = {
    "dataset": "stages.core.recordings:DatasetParams",
    "roles": "stages.io.roles:Roles",
    "cluster": "stages.core.executor:ClusterParams",
    "sample": "stages.pipeline.sample:SampleParams",
    "ingest": "stages.pipeline.ingest:IngestParams",
    "head_pose": "stages.pipeline.head_pose:HeadPoseParams",
    "hand_track": "stages.pipeline.hand_track:HandTrackParams",
    "ee_labels": "stages.pipeline.ee_labels:EeParams",
    "glove": "stages.pipeline.glove:GloveParams",
    "reach_dataset": "stages.pipeline.reach_dataset:ReachDatasetParams",
    "motion_dataset": "stages.pipeline.motion_dataset:MotionDatasetParams",
    "split": "stages.core.folds:SplitParams",
    "train": "stages.pipeline.train:TrainParams",
    "evaluate": "stages.pipeline.evaluate:EvalParams",
    "export": "stages.pipeline.export_lerobot:ExportParams",
    "report": "stages.pipeline.report:ReportParams",
}


def section_class(section: str) -> type[Any]:
    """Return the dataclass of a top-level section."""
    modname, cls = TREE[section].split(":")
    return getattr(importlib.import_module(modname), cls)


def load_tree(path: str | Path) -> dict[str, Any]:
    """Load every section of the params file strictly; {section: its dataclass instance}."""
    from stages.models import registry

    tree = {s: load_section(section_class(s), s, path) for s in TREE}
    models = (load_yaml(path).get("train") or {}).get("models") or {}
    for name in registry.MODELS:
        tree[f"train.models.{name}"] = registry.model_config(name, models, str(path))
    return tree
