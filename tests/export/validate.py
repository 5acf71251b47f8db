"""A LeRobot v3.0 validator written from the format (no lerobot import): re-read every file the
way lerobot 0.6.1's loader does and collect every mismatch.

`problems(root, reference)` returns the list of what is wrong (empty: the folder loads);
`reference(key, episode_index, frame_index)` may give the source RGB frame a video frame must
match (PSNR), or None to skip that check.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

DEFAULTS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
            "index": "int64", "task_index": "int64"}
ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(),
         "bool": pa.bool_()}
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
TOLERANCE_S = 1e-4  # the loader's default tolerance_s
MIN_PSNR_DB = 26.0  # AV1 at CRF 30 gives 28 to 40 dB on the test frames; a frame 3 px off ~21

Reference = Callable[[str, int, int], np.ndarray | None]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Return the PSNR in dB of two uint8 images of one shape."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def _info(root: Path, out: list[str]) -> dict[str, Any] | None:
    try:
        info = json.loads((root / "meta/info.json").read_text())
    except (OSError, ValueError) as err:
        out.append(f"meta/info.json unreadable: {err}")
        return None
    if info.get("codebase_version") != "v3.0":
        out.append(f"codebase_version {info.get('codebase_version')!r}, not 'v3.0'")
    if not isinstance(info.get("fps"), int) or info["fps"] <= 0:
        out.append(f"fps {info.get('fps')!r} is not a positive integer")
    feats = info.get("features") or {}
    for name, dtype in DEFAULTS.items():
        ft = feats.get(name)
        if not ft or ft.get("dtype") != dtype or list(ft.get("shape", [])) != [1]:
            out.append(f"default feature {name} missing or not {dtype} (1,)")
    for name, ft in feats.items():
        if "/" in name:
            out.append(f"feature name {name!r} contains '/'")
        if not {"dtype", "shape", "names"} <= set(ft):
            out.append(f"feature {name} lacks dtype, shape or names")
    n = info.get("total_episodes")
    if info.get("splits") != {"train": f"0:{n}"}:
        out.append(f"splits {info.get('splits')} do not cover the {n} episodes")
    for key in ("chunks_size", "data_files_size_in_mb", "video_files_size_in_mb"):
        if not isinstance(info.get(key), int) or info[key] <= 0:
            out.append(f"{key} {info.get(key)!r} is not a positive integer")
    return info


def _arrow(ft: dict[str, Any]) -> tuple[pa.DataType, int | None]:
    shape = list(ft["shape"])
    return ARROW[ft["dtype"]], None if shape == [1] else int(shape[0])


def _data(root: Path, info: dict[str, Any], out: list[str]) -> tuple[dict[str, np.ndarray],
                                                                    dict[str, list[int]]]:
    """Check the data files against the features; return the default columns, rows per file."""
    feats = {k: v for k, v in info["features"].items() if v["dtype"] != "video"}
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        out.append("no data/*/*.parquet file")
        return {}, {}
    tables, where = [], {}
    for f in files:
        t = pq.read_table(f)
        rel = f.relative_to(root).as_posix()
        if set(t.column_names) != set(feats):
            extra = sorted(set(t.column_names) - set(feats))
            missing = sorted(set(feats) - set(t.column_names))
            out.append(f"{rel}: columns not as declared (undeclared {extra}, missing {missing})")
            continue
        for name, ft in feats.items():
            want, length = _arrow(ft)
            col = t.schema.field(name).type
            if length is None:
                if col != want:
                    out.append(f"{rel}: {name} is {col}, declared {ft['dtype']}")
            elif not (pa.types.is_list(col) or pa.types.is_fixed_size_list(col)) or \
                    col.value_type != want:
                out.append(f"{rel}: {name} is {col}, declared {ft['dtype']} {ft['shape']}")
            else:
                lens = set(pa.compute.list_value_length(t.column(name)).to_pylist())
                if lens != {length}:
                    out.append(f"{rel}: {name} rows of lengths {sorted(lens)}, declared {length}")
        tables.append(t)
        where[rel] = t.column("episode_index").to_pylist()
    if not tables:
        return {}, where
    t = pa.concat_tables(tables)
    cols = {k: t.column(k).to_numpy() for k in DEFAULTS}
    n = t.num_rows
    if n != info.get("total_frames"):
        out.append(f"{n} rows, total_frames says {info.get('total_frames')}")
    if not np.array_equal(cols["index"], np.arange(n)):
        out.append("index is not 0..N-1 in row order")
    ep = cols["episode_index"]
    if np.any(np.diff(ep) < 0):
        out.append("episode_index is not sorted")
    starts = np.flatnonzero(np.r_[True, np.diff(ep) != 0])
    expect = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    if not np.array_equal(cols["frame_index"], expect):
        out.append("frame_index does not count 0.. within each episode")
    fps = info.get("fps") or 1
    if np.max(np.abs(cols["timestamp"].astype(np.float64) - expect / fps), initial=0) > 1e-5:
        out.append("timestamp is not frame_index / fps")
    if len(np.unique(ep)) != info.get("total_episodes"):
        out.append(f"{len(np.unique(ep))} episodes in the data, total_episodes says "
                   f"{info.get('total_episodes')}")
    return cols, where


def _tasks(root: Path, info: dict[str, Any], out: list[str]) -> list[str]:
    try:
        t = pq.read_table(root / "meta/tasks.parquet")
    except (OSError, pa.ArrowInvalid) as err:
        out.append(f"meta/tasks.parquet unreadable: {err}")
        return []
    meta = json.loads((t.schema.metadata or {}).get(b"pandas", b"{}"))
    if meta.get("index_columns") != ["task"]:
        out.append("meta/tasks.parquet lacks pandas index metadata with 'task' as the index "
                   "(the loader would return tasks as integers)")
    if set(t.column_names) != {"task", "task_index"}:
        out.append(f"meta/tasks.parquet columns {t.column_names}, not task and task_index")
        return []
    if t.column("task_index").to_pylist() != list(range(t.num_rows)):
        out.append("task_index is not 0..T-1 in row order")
    if t.num_rows != info.get("total_tasks"):
        out.append(f"{t.num_rows} tasks, total_tasks says {info.get('total_tasks')}")
    return [str(x) for x in t.column("task").to_pylist()]


def _episodes(root: Path, info: dict[str, Any], cols: dict[str, np.ndarray],
              where: dict[str, list[int]], tasks: list[str], out: list[str]) -> list[dict]:
    files = sorted((root / "meta/episodes").glob("*/*.parquet"))
    if not files:
        out.append("no meta/episodes/*/*.parquet file")
        return []
    rows = pa.concat_tables([pq.read_table(f) for f in files]).to_pylist()
    if [r.get("episode_index") for r in rows] != list(range(info.get("total_episodes", -1))):
        out.append("episodes metadata: episode_index is not 0..E-1")
    if not cols:
        return rows
    ep = cols["episode_index"]
    for r in rows:
        i = r["episode_index"]
        idx = np.flatnonzero(ep == i)
        lo, hi = (int(idx[0]), int(idx[-1]) + 1) if idx.size else (0, 0)
        if (r.get("dataset_from_index"), r.get("dataset_to_index"), r.get("length")) != \
                (lo, hi, hi - lo):
            out.append(f"episode {i}: from/to index and length {r.get('dataset_from_index')}, "
                       f"{r.get('dataset_to_index')}, {r.get('length')}; the data says {lo}, "
                       f"{hi}, {hi - lo}")
        path = info["data_path"].format(chunk_index=r.get("data/chunk_index"),
                                        file_index=r.get("data/file_index"))
        if i not in where.get(path, []):
            out.append(f"episode {i}: data file {path} does not hold it")
        ti = set(cols["task_index"][idx].tolist())
        named = {tasks[t] for t in ti if 0 <= t < len(tasks)}
        if len(ti) != len(named) or not named <= set(r.get("tasks") or []):
            out.append(f"episode {i}: tasks {r.get('tasks')} do not match its task_index {ti}")
    return rows


def _videos(root: Path, info: dict[str, Any], rows: list[dict], reference: Reference | None,
            out: list[str]) -> None:
    fps = info["fps"]
    for key, ft in info["features"].items():
        if ft["dtype"] != "video":
            continue
        by_file: dict[str, list[dict]] = {}
        for r in rows:
            path = info["video_path"].format(video_key=key,
                                             chunk_index=r.get(f"videos/{key}/chunk_index"),
                                             file_index=r.get(f"videos/{key}/file_index"))
            by_file.setdefault(path, []).append(r)
        for path, eps in sorted(by_file.items()):
            if not (root / path).is_file():
                out.append(f"{key}: video {path} is missing")
                continue
            with av.open(str(root / path)) as c:
                s = c.streams.video[0]
                if s.codec.canonical_name != ft["info"]["video.codec"]:
                    out.append(f"{path}: codec {s.codec.canonical_name}, info says "
                               f"{ft['info']['video.codec']}")
                if s.pix_fmt != "yuv420p":
                    out.append(f"{path}: pix_fmt {s.pix_fmt}, not yuv420p")
                if [s.height, s.width, 3] != list(ft["shape"]):
                    out.append(f"{path}: {s.height}x{s.width}, feature shape {ft['shape']}")
                decoded = [(float(f.pts * s.time_base), f) for f in c.decode(s)]
            times = np.array([t for t, _ in decoded])
            for r in eps:
                i, n = r["episode_index"], r["length"]
                start = r.get(f"videos/{key}/from_timestamp")
                end = r.get(f"videos/{key}/to_timestamp")
                if start is None or end is None or abs(end - start - n / fps) > TOLERANCE_S:
                    out.append(f"{path}: episode {i} from/to_timestamp {start}, {end} do not "
                               f"span its {n} frames")
                    continue
                want = start + np.arange(n) / fps
                near = np.abs(times[None, :] - want[:, None]).argmin(axis=1) if times.size else \
                    np.zeros(n, int)
                off = np.abs(times[near] - want) if times.size else np.full(n, np.inf)
                if off.max(initial=0) > TOLERANCE_S:
                    out.append(f"{path}: episode {i}: {int((off > TOLERANCE_S).sum())} frame "
                               f"times farther than {TOLERANCE_S} s from from_timestamp + "
                               "timestamp")
                    continue
                if reference is None:
                    continue
                for k in (0, n - 1):
                    src = reference(key, i, k)
                    if src is None:
                        continue
                    got = decoded[int(near[k])][1].to_ndarray(format="rgb24")
                    if got.shape != src.shape or psnr(got, src) < MIN_PSNR_DB:
                        shown = f"{psnr(got, src):.1f} dB" if got.shape == src.shape else \
                            f"shape {got.shape} vs {src.shape}"
                        out.append(f"{path}: episode {i} frame {k} differs from its source "
                                   f"({shown})")
            if len(times) != sum(r["length"] for r in eps):
                out.append(f"{path}: {len(times)} frames, its episodes hold "
                           f"{sum(r['length'] for r in eps)}")


def _stats(root: Path, info: dict[str, Any], rows: list[dict], out: list[str]) -> None:
    try:
        stats = json.loads((root / "meta/stats.json").read_text())
    except (OSError, ValueError) as err:
        out.append(f"meta/stats.json unreadable: {err}")
        return
    for name, ft in info["features"].items():
        s = stats.get(name)
        if s is None or set(s) != set(STAT_KEYS):
            out.append(f"stats.json: {name} lacks some of {STAT_KEYS}")
            continue
        want = [3, 1, 1] if ft["dtype"] == "video" else list(ft["shape"])
        for k in STAT_KEYS:
            shape = list(np.shape(s[k]))
            if shape != ([1] if k == "count" else want):
                out.append(f"stats.json: {name}/{k} has shape {shape}, not {want}")
        if ft["dtype"] == "video" and not all(0.0 <= v <= 1.0 for k in STAT_KEYS if k != "count"
                                              for v in np.ravel(s[k])):
            out.append(f"stats.json: {name} image stats outside [0, 1]")
        if rows and f"stats/{name}/mean" not in rows[0]:
            out.append(f"episodes metadata lacks stats/{name}/mean")
    if stats.get("index", {}).get("count") != [info.get("total_frames")]:
        out.append("stats.json: index count is not total_frames")


def problems(root: Path, reference: Reference | None = None) -> list[str]:
    """Return every way the folder at root fails to be a loadable LeRobot v3.0 dataset."""
    out: list[str] = []
    info = _info(root, out)
    if info is None:
        return out
    cols, where = _data(root, info, out)
    tasks = _tasks(root, info, out)
    rows = _episodes(root, info, cols, where, tasks, out)
    _videos(root, info, rows, reference, out)
    _stats(root, info, rows, out)
    return out
