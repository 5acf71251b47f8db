"""What the two image stages share: intrinsics, a counted frame stream, chunked parallel work.

These functions take decoded records (from stages.io), never readers, so they stay testable on
lists of records.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.parallel import chunked, parallel_map
from stages.io.records import CameraInfo, CompressedImage, Image, RawMessage, Record
from stages.vision import frames

Frame = tuple[int, int, CompressedImage | Image]  # (time ns, arrival index, image record)

DECODE_FAILED = "undecodable_message"
NOT_AN_IMAGE = "not_an_image_message"
DUPLICATE_STAMP = "duplicate_stamp"


def intrinsics_from_info(info: CameraInfo) -> tuple[np.ndarray, np.ndarray] | None:
    """Return (K (3, 3) px, distortion (n,)) of a CameraInfo, or None when K is unusable."""
    k = np.asarray(info.k, dtype=np.float64)
    if k.size != 9 or not np.all(np.isfinite(k)):
        return None
    k = k.reshape(3, 3)
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        return None
    d = np.asarray(info.d, dtype=np.float64)
    if d.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
        d = np.zeros(0)
    return k, d


def intrinsics_from_params(values: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Return (K, no distortion) from params [fx, fy, cx, cy] in pixels."""
    fx, fy, cx, cy = values
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.zeros(0)


def drop_reason(raw: RawMessage, error: str | None) -> str:
    """Name the reason an image message could not be decoded (a key of metrics["dropped"])."""
    if raw.msgtype.endswith("CompressedImage"):
        return frames.CORRUPT_COMPRESSED
    if raw.msgtype.endswith("/Image") and error and "needs" in error:
        return frames.SIZE_MISMATCH
    return DECODE_FAILED


def image_frames(
    decoded: Iterable[tuple[RawMessage, Record | None, str | None]],
    *,
    time_source: str,
    counts: Counter[str],
) -> Iterator[Frame]:
    """Yield (time ns, index, record) for each image; count every message and each one dropped."""
    for i, (raw, rec, err) in enumerate(decoded):
        counts["messages_in"] += 1
        if rec is None:
            counts["dropped:" + (drop_reason(raw, err) if err else NOT_AN_IMAGE)] += 1
            continue
        if not isinstance(rec, CompressedImage | Image):
            counts["dropped:" + NOT_AN_IMAGE] += 1
            continue
        t = rec.stamp if time_source == "header" and rec.stamp > 0 else rec.log_time
        yield int(t), i, rec


def process_frames(
    items: Iterable[Frame],
    worker: Callable[[list[Frame]], list[Any]],
    *,
    chunk_frames: int,
    workers: int | None,
    initializer: Callable[..., Any],
    initargs: tuple[Any, ...],
) -> Iterator[Any]:
    """Yield worker results frame by frame, in input order; chunks of frames go to processes."""
    for out in parallel_map(
        worker,
        chunked(items, chunk_frames),
        workers=workers,
        initializer=initializer,
        initargs=initargs,
    ):
        yield from out


def collect_rows(
    decoded: Iterable[tuple[RawMessage, Record | None, str | None]],
    worker: Callable[[list[Frame]], list[Any]],
    *,
    time_source: str,
    counts: Counter[str],
    chunk_frames: int,
    workers: int | None,
    initializer: Callable[..., Any],
    initargs: tuple[Any, ...],
) -> list[tuple[Any, ...]]:
    """Run `worker` over an image stream; return its rows in time order, every drop counted.

    A worker result is ("drop", reason) or a row tuple after a leading tag; repeated stamps are
    dropped as DUPLICATE_STAMP.
    """
    items = image_frames(decoded, time_source=time_source, counts=counts)
    rows: list[tuple[Any, ...]] = []
    for res in process_frames(items, worker, chunk_frames=chunk_frames, workers=workers,
                              initializer=initializer, initargs=initargs):
        if res[0] == "drop":
            counts["dropped:" + res[1]] += 1
        else:
            rows.append(res[1:])
    rows, dupes = time_ordered(rows)
    if dupes:
        counts["dropped:" + DUPLICATE_STAMP] += dupes
    return rows


def time_ordered(rows: list[tuple[Any, ...]]) -> tuple[list[tuple[Any, ...]], int]:
    """Sort (time ns, arrival index, ...) rows by time; drop repeated stamps (first arrival wins).

    Returns (rows, number dropped as duplicates).
    """
    out: list[tuple[Any, ...]] = []
    for r in sorted(rows, key=lambda r: (r[0], r[1])):
        if out and out[-1][0] == r[0]:
            continue
        out.append(r)
    return out, len(rows) - len(out)


def metrics_path(out: str | Path) -> Path:
    """Return the metrics JSON path beside a stage output: OUT stem + .metrics.json."""
    p = Path(out)
    return p.with_name(p.stem + ".metrics.json")


def dropped(counts: Counter[str]) -> dict[str, int]:
    """Return {reason: count} of the "dropped:<reason>" counters, sorted by reason."""
    return {k.split(":", 1)[1]: v for k, v in sorted(counts.items()) if k.startswith("dropped:")}
