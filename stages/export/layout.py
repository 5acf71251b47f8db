"""Write the LeRobot v3.0 folder: info.json, data and episodes parquet, tasks, stats.

The layout is the one lerobot 0.6.1's loader reads (`LeRobotDatasetMetadata`, `DatasetReader`):
- meta/info.json: codebase_version "v3.0", an integer fps, every feature with dtype, shape and
  names (the five default columns included), the totals, splits, path templates, file limits;
- data/chunk-CCC/file-FFF.parquet: many episodes per file, exactly the declared columns (a
  column the features do not declare fails the load); shape (1,) is a scalar column, (d,) a
  fixed-size list;
- videos/<key>/chunk-CCC/file-FFF.mp4: episodes back to back (stages.export.cameras);
- meta/episodes/chunk-000/file-000.parquet: per episode its tasks, length, data and video file
  indices, dataset_from/to_index, videos/<key>/from/to_timestamp and stats/<feature>/<stat>;
- meta/tasks.parquet: task_index with the task text as the pandas index (pandas' metadata in
  the schema: without it the loader returns a frame's task as an integer);
- meta/stats.json: the statistics over every frame.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from stages.core.errors import ReachcastError
from stages.export import stats as st

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder
DATA_FILE_MB = 100  # a data file is closed once it holds this much
VIDEO_FILE_MB = 200  # likewise a video file
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}


class Episode(NamedTuple):
    """One episode's frames (non-video features) and what its metadata row adds."""

    task: str
    columns: dict[str, np.ndarray]  # feature -> (n,) or (n, d) values in the feature's dtype
    meta: dict[str, Any]  # extra metadata columns (scalars), e.g. "reachcast/session"

    @property
    def length(self) -> int:
        """Return the number of frames."""
        return int(next(iter(self.columns.values())).shape[0])


class VideoPlace(NamedTuple):
    """Where one episode lies in one video key's files."""

    chunk_index: int
    file_index: int
    from_timestamp: float  # s from the file's start
    to_timestamp: float


def vector(dtype: str, names: list[str]) -> dict[str, Any]:
    """Return a (len(names),) feature declaration."""
    return {"dtype": dtype, "shape": [len(names)], "names": names}


def video_feature(height: int, width: int, fps: int, codec: str, pix_fmt: str) -> dict[str, Any]:
    """Return a video feature declaration with the stream's info, as get_video_info writes it."""
    return {"dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": height, "video.width": width, "video.codec": codec,
                     "video.pix_fmt": pix_fmt, "video.fps": fps, "video.channels": 3,
                     "has_audio": False, "is_depth_map": False}}


def check_names(features: dict[str, dict[str, Any]]) -> None:
    """Raise unless every feature name is free of '/' (LeRobot refuses such names)."""
    bad = sorted(k for k in features if "/" in k)
    if bad:
        raise ReachcastError(f"export: feature names may not contain '/': {', '.join(bad)}")


def _arrow_type(ft: dict[str, Any]) -> pa.DataType:
    t = ARROW[ft["dtype"]]
    return t if list(ft["shape"]) == [1] else pa.list_(t, int(ft["shape"][0]))


def _column(values: np.ndarray, ft: dict[str, Any]) -> pa.Array:
    t = _arrow_type(ft)
    if isinstance(t, pa.FixedSizeListType):
        flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=t.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, int(ft["shape"][0]))
    return pa.array(np.asarray(values).reshape(-1), type=t)


def _frames_table(episodes: list[Episode], tasks: dict[str, int],
                  features: dict[str, dict[str, Any]], fps: int, first: int,
                  offset: int) -> pa.Table:
    """Return the data rows of `episodes` (numbered from episode `first`, global row `offset`)."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k, ft in features.items()
                                         if ft["dtype"] != "video"}
    for i, ep in enumerate(episodes):
        n = ep.length
        for k, v in ep.columns.items():
            cols[k].append(v)
        fi = np.arange(n, dtype=np.int64)
        cols["timestamp"].append((fi / fps).astype(np.float32))
        cols["frame_index"].append(fi)
        cols["episode_index"].append(np.full(n, first + i, np.int64))
        cols["index"].append(offset + fi)
        cols["task_index"].append(np.full(n, tasks[ep.task], np.int64))
        offset += n
    return pa.table({k: _column(np.concatenate(parts), features[k]) for k, parts in cols.items()})


def tasks_table(tasks: dict[str, int]) -> pa.Table:
    """Return meta/tasks.parquet: task_index, with the task text as the pandas index."""
    names = sorted(tasks, key=lambda t: tasks[t])
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array([tasks[t] for t in names], pa.int64()),
                      "task": pa.array(names, pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _write_parquet(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def write_dataset(root: Path, *, fps: int, features: dict[str, dict[str, Any]],
                  episodes: list[Episode], videos: dict[str, list[VideoPlace]],
                  image_stats: dict[str, list[st.Stats]], robot_type: str | None) -> dict[str, int]:
    """Write every file but the videos of one LeRobot v3.0 dataset under root; return totals."""
    features = {**features, **DEFAULT_FEATURES}
    check_names(features)
    tasks: dict[str, int] = {}
    for ep in episodes:
        tasks.setdefault(ep.task, len(tasks))
    # data files: episodes in order, a new file once one holds DATA_FILE_MB
    places: list[tuple[int, int]] = []
    chunk, file, offset, first = 0, 0, 0, 0
    batch: list[Episode] = []
    rows: list[dict[str, Any]] = []

    def flush() -> None:
        nonlocal chunk, file, batch, first
        if not batch:
            return
        table = _frames_table(batch, tasks, features, fps, first,
                              sum(e.length for e in episodes[:first]))
        _write_parquet(table, root / DATA_PATH.format(chunk_index=chunk, file_index=file))
        first += len(batch)
        batch = []
        chunk, file = (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)

    size = 0
    for ep in episodes:
        places.append((chunk, file))
        batch.append(ep)
        size += sum(v.nbytes for v in ep.columns.values())
        if size >= DATA_FILE_MB * 1024 * 1024:
            flush()
            size = 0
    flush()
    ep_stats: list[dict[str, st.Stats]] = []
    for i, ep in enumerate(episodes):
        n = ep.length
        s = {k: st.vector_stats(v.reshape(n, -1).astype(np.float64)) for k, v in ep.columns.items()}
        s["frame_index"] = st.vector_stats(np.arange(n, dtype=np.float64)[:, None])
        s["timestamp"] = st.vector_stats((np.arange(n) / fps)[:, None])
        s["episode_index"] = st.vector_stats(np.full((n, 1), i, np.float64))
        s["index"] = st.vector_stats((offset + np.arange(n, dtype=np.float64))[:, None])
        s["task_index"] = st.vector_stats(np.full((n, 1), tasks[ep.task], np.float64))
        for key, per in image_stats.items():
            s[key] = per[i]
        ep_stats.append(s)
        row: dict[str, Any] = {
            "episode_index": i, "tasks": [ep.task], "length": n,
            "data/chunk_index": places[i][0], "data/file_index": places[i][1],
            "dataset_from_index": offset, "dataset_to_index": offset + n,
        }
        for key in sorted(videos):
            v = videos[key][i]
            row |= {f"videos/{key}/chunk_index": v.chunk_index,
                    f"videos/{key}/file_index": v.file_index,
                    f"videos/{key}/from_timestamp": v.from_timestamp,
                    f"videos/{key}/to_timestamp": v.to_timestamp}
        row |= {k: v for k, v in ep.meta.items() if not k.startswith("_")}
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        for f in sorted(s):
            for k in st.KEYS:
                row[f"stats/{f}/{k}"] = s[f][k].tolist()
        rows.append(row)
        offset += n
    if rows:
        _write_parquet(pa.Table.from_pylist(rows), root / EPISODES_PATH.format(chunk_index=0,
                                                                             file_index=0))
    _write_parquet(tasks_table(tasks), root / TASKS_PATH)
    total = st.to_json({f: st.aggregate([s[f] for s in ep_stats]) for f in ep_stats[0]}
                       ) if ep_stats else {}
    _write_json(total, root / STATS_PATH)
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
        "total_episodes": len(episodes), "total_frames": offset, "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB, "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if videos else None, "features": features,
    }
    _write_json(info, root / INFO_PATH)
    return {"episodes": len(episodes), "frames": offset, "tasks": len(tasks)}


def _write_json(obj: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")
