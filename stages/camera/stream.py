"""What the two image stages share: a recording's camera (intrinsics from CameraInfo or params,
its pose), a counted frame stream, chunked parallel work.

These functions take decoded records (from stages.io), never readers, so they stay testable on
lists of records.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stages.camera import frames
from stages.core import tf
from stages.core.errors import MissingRoleError, ParamsError, RecordingError
from stages.core.parallel import chunked, parallel_map, resolve_workers
from stages.core.progress import Progress
from stages.io.records import CameraInfo, CompressedImage, Image, RawMessage, Record
from stages.io.roles import Roles, message_time
from stages.vision.lens import Distortion, IntrinsicsError, distortion

Frame = tuple[int, int, CompressedImage | Image]  # (time ns, arrival index, image record)

DECODE_FAILED = "undecodable_message"
NOT_AN_IMAGE = "not_an_image_message"
DUPLICATE_STAMP = "duplicate_stamp"


FOCAL_RANGE = (0.1, 20.0)  # plausible fx, fy as multiples of max(width, height) px (params)
def _show(v: float) -> str:
    return f"{v:.6g}"


def check_intrinsics(
    k: np.ndarray, size: tuple[int, int] | None, focal_range: tuple[float, float] = FOCAL_RANGE
) -> None:
    """Raise IntrinsicsError unless K (3, 3) px is plausible for an image of `size` (w, h) px.

    fx, fy must lie in focal_range x max(width, height) (0.1 to 20: a 157 to 3 degree horizontal
    view), cx in [0, width], cy in [0, height]; every entry finite, the last row (0, 0, 1).
    Without a size, an image of twice the principal point is assumed.
    """
    vals = ", ".join(
        f"{n}={_show(k[i, j])}" for n, i, j in (("fx", 0, 0), ("fy", 1, 1), ("cx", 0, 2),
                                                 ("cy", 1, 2))
    )
    if not np.all(np.isfinite(k)):
        raise IntrinsicsError(f"camera matrix K is not finite ({vals})")
    if abs(k[1, 0]) > 1e-9 or np.abs(k[2] - (0.0, 0.0, 1.0)).max() > 1e-9:
        raise IntrinsicsError(f"camera matrix K is not of the form [fx s cx; 0 fy cy; 0 0 1] "
                              f"({vals}, last rows {k[1].tolist()}, {k[2].tolist()})")
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    width, height = size if size is not None else (max(round(2 * cx), 1), max(round(2 * cy), 1))
    lo, hi = (f * max(width, height) for f in focal_range)
    if not (lo <= fx <= hi and lo <= fy <= hi and 0 <= cx <= width and 0 <= cy <= height):
        raise IntrinsicsError(
            f"implausible intrinsics for a {width}x{height} image: {vals} (fx, fy must lie in "
            f"[{_show(lo)}, {_show(hi)}] px = {_show(focal_range[0])} to "
            f"{_show(focal_range[1])} x {max(width, height)}; cx in [0, {width}], "
            f"cy in [0, {height}])"
        )


def intrinsics_from_info(
    info: CameraInfo,
    *,
    size: tuple[int, int] | None = None,
    focal_range: tuple[float, float] = FOCAL_RANGE,
) -> tuple[np.ndarray, Distortion] | None:
    """Return (K (3, 3) px, distortion) of a CameraInfo; None for an all-zero (uncalibrated) K.

    Raises IntrinsicsError for a K that is not plausible for the image size (the CameraInfo's
    width x height, else `size` (width, height) px from a frame), or for a bad distortion.
    """
    k = np.asarray(info.k, dtype=np.float64)
    if k.size != 9:
        raise IntrinsicsError(f"camera matrix K has {k.size} values, not 9")
    if np.all(k == 0):
        return None
    k = k.reshape(3, 3)
    wh = (info.width, info.height) if info.width > 0 and info.height > 0 else size
    check_intrinsics(k, wh, focal_range)
    return k, distortion(info.distortion_model, info.d)


def intrinsics_from_params(
    values: tuple[float, ...],
    *,
    size: tuple[int, int] | None = None,
    focal_range: tuple[float, float] = FOCAL_RANGE,
) -> tuple[np.ndarray, np.ndarray]:
    """Return (K, no distortion) from params [fx, fy, cx, cy] px; raise IntrinsicsError.

    `size`: (width, height) px of the camera's frames, to check K against; without it, an image
    of twice the principal point is assumed.
    """
    if len(values) != 4:
        raise IntrinsicsError(f"intrinsics must be [fx, fy, cx, cy], got {len(values)} values")
    fx, fy, cx, cy = (float(v) for v in values)
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    check_intrinsics(k, size, focal_range)
    return k, np.zeros(0)


def camera(
    infos: Iterable[Record | None],
    image_size: Callable[[], tuple[int, int] | None],
    params_k: tuple[float, ...] | None,
    *,
    info_topic: str,
    section: str,
    focal_range: tuple[float, float] = FOCAL_RANGE,
) -> tuple[np.ndarray, Distortion, str] | None:
    """Return (K, distortion, "camera_info" | "params") or None when neither gives intrinsics.

    The first CameraInfo with a non-zero K is used (an all-zero K means uncalibrated; the next
    one is tried), else `params_k` ([fx, fy, cx, cy] px of `section`.intrinsics). `image_size`
    gives a frame's (width, height) px when a CameraInfo lacks one, or to check params against.
    Raises IntrinsicsError naming the topic or key and the values when they cannot be right.
    """
    lo, hi = focal_range
    if not 0 < lo < hi:
        raise ParamsError(f"{section}.focal_range must be [low, high] with 0 < low < high, "
                          f"got [{_show(lo)}, {_show(hi)}]")
    for info in infos:
        if not isinstance(info, CameraInfo):
            continue
        size = None if info.width > 0 and info.height > 0 else image_size()
        try:
            got = intrinsics_from_info(info, size=size, focal_range=focal_range)
        except IntrinsicsError as err:
            raise IntrinsicsError(f"no usable CameraInfo on {info_topic}: {err}") from err
        if got is not None:
            return got[0], got[1], "camera_info"
    if params_k is None:
        return None
    try:
        k, d = intrinsics_from_params(params_k, size=image_size(), focal_range=focal_range)
    except IntrinsicsError as err:
        raise IntrinsicsError(f"params {section}.intrinsics: {err}") from err
    return k, d, "params"


def recording_camera(
    decoded: Callable[[list[str]], Iterable[tuple[RawMessage, Record | None, str | None]]],
    path: Path,
    topics: list[str],
    *,
    info_role: str,
    info_topic: str,
    image_topic: str,
    params_k: tuple[float, ...] | None,
    section: str,
    focal_range: tuple[float, float] = FOCAL_RANGE,
) -> tuple[np.ndarray, Distortion, str]:
    """Return a recording's camera (K, D, source): CameraInfo, else params, else raise.

    `decoded` is the opened recording's `decoded` (topics -> records), so this stays free of
    readers; errors name the recording, the role and its topic.
    """
    infos = (r for _raw, r, _err in decoded([info_topic])) if info_topic in topics else ()
    try:
        got = camera(
            infos, lambda: first_image_size(decoded([image_topic])), params_k,
            info_topic=info_topic, section=section, focal_range=focal_range,
        )  # fmt: skip
    except IntrinsicsError as err:
        raise RecordingError(path, str(err)) from err
    if got is not None:
        return got
    if info_topic not in topics:
        raise MissingRoleError(path, info_role, info_topic, topics)
    raise RecordingError(path, f"no usable CameraInfo on {info_topic} and no intrinsics in params")


def role_camera(rec: Any, path: Path, topics: list[str], roles: Roles, which: str, p: Any,
                section: str) -> tuple[np.ndarray, Distortion, str]:
    """The camera (K, D, source) of the `which` ("face" or "hand") role pair of an opened
    recording: its first calibrated CameraInfo, else `p.intrinsics`, else an error."""
    return recording_camera(
        rec.decoded, path, topics, info_role=f"{which}_info",
        info_topic=getattr(roles, f"{which}_info"), image_topic=getattr(roles, f"{which}_image"),
        params_k=p.intrinsics, section=section, focal_range=p.focal_range,
    )  # fmt: skip


def role_pose(rec: Any, path: Path, topics: list[str], roles: Roles, p: Any,
              section: str) -> tf.CameraPose:
    """`p.camera_frame`'s pose in `p.base_frame`: /tf_static, else /tf, else `p.extrinsics`."""
    return tf.camera_pose(
        rec, path, topics=topics, static_topic=roles.tf_static, tf_topic=roles.tf,
        time_source=roles.time_source, base_frame=p.base_frame, camera_frame=p.camera_frame,
        extrinsics=p.extrinsics, section=section,
    )  # fmt: skip


def first_image_size(
    decoded: Iterable[tuple[RawMessage, Record | None, str | None]], *, look: int = 16
) -> tuple[int, int] | None:
    """Return (width, height) px of the first readable frame among the first `look` messages."""
    for n, (_raw, rec, _err) in enumerate(decoded):
        if isinstance(rec, CompressedImage | Image) and (wh := frames.image_size(rec)):
            return wh
        if n + 1 >= look:
            break
    return None


def drop_reason(raw: RawMessage, error: str | None) -> str:
    """Name the reason an image message could not be decoded (a key of metrics["dropped"])."""
    if raw.msgtype.endswith("CompressedImage"):
        return frames.CORRUPT_COMPRESSED
    if raw.msgtype.endswith("/Image") and error:
        return frames.SIZE_MISMATCH  # stages.io checks len(data) == height * step as it decodes
    return DECODE_FAILED


def image_frames(
    decoded: Iterable[tuple[RawMessage, Record | None, str | None]],
    *,
    time_source: str,
    counts: Counter[str],
    max_pixels: int | None = frames.MAX_PIXELS,
) -> Iterator[Frame]:
    """Yield (time ns, index, record) for each image; count every message and each one dropped.

    A frame whose header says it cannot be decoded (over `max_pixels`, a size that does not match
    its data, an unknown encoding) is dropped here, before any pixel is decoded.
    """
    for i, (raw, rec, err) in enumerate(decoded):
        counts["messages_in"] += 1
        if rec is None:
            counts["dropped:" + (drop_reason(raw, err) if err else NOT_AN_IMAGE)] += 1
            continue
        if not isinstance(rec, CompressedImage | Image):
            counts["dropped:" + NOT_AN_IMAGE] += 1
            continue
        if (reason := frames.check(rec, max_pixels=max_pixels)) is not None:
            counts["dropped:" + reason] += 1
            continue
        yield message_time(rec.stamp, rec.log_time, time_source), i, rec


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
    max_image_pixels: int | None = frames.MAX_PIXELS,
    label: str = "frames",
    total: int | None = None,
) -> list[tuple[Any, ...]]:
    """Run `worker` over an image stream; return its rows in time order, every drop counted.

    A worker result is ("drop", reason) or a row tuple after a leading tag; repeated stamps are
    dropped as DUPLICATE_STAMP; frames over `max_image_pixels` never reach a worker. Progress
    (frames/s) goes to stderr under `label`.
    """
    items = image_frames(decoded, time_source=time_source, counts=counts,
                         max_pixels=max_image_pixels)
    rows: list[tuple[Any, ...]] = []
    with Progress(label, total=total, unit="frame") as bar:
        for res in process_frames(items, worker, chunk_frames=chunk_frames, workers=workers,
                                  initializer=initializer, initargs=initargs):
            bar.update(1)
            if res[0] == "drop":
                counts["dropped:" + res[1]] += 1
            else:
                rows.append(res[1:])
    rows, dupes = time_ordered(rows)
    if dupes:
        counts["dropped:" + DUPLICATE_STAMP] += dupes
    return rows


def role_rows(rec: Any, path: Path, roles: Roles, which: str, p: Any,
              worker: Callable[[list[Frame]], list[Any]], *, counts: Counter[str],
              initializer: Callable[..., Any], initargs: tuple[Any, ...],
              label: str, task_frames: int | None = None) -> list[tuple[Any, ...]]:
    """Run `worker` over the `which` ("face" or "hand") camera of an opened recording (collect_rows
    with the stage's params: chunk_frames, workers, max_image_pixels). A task is `task_frames`
    frames (default: chunk_frames)."""
    topic = getattr(roles, f"{which}_image")
    return collect_rows(
        rec.decoded([topic]), worker, time_source=roles.time_source, counts=counts,
        chunk_frames=task_frames or p.chunk_frames, workers=resolve_workers(p.workers or None),
        initializer=initializer, initargs=initargs, max_image_pixels=p.max_image_pixels,
        label=f"{label} {path.name}",
        total=next((c.count for c in rec.channels() if c.topic == topic), None),
    )  # fmt: skip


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


def dropped(counts: Counter[str]) -> dict[str, int]:
    """Return {reason: count} of the "dropped:<reason>" counters, sorted by reason."""
    return {k.split(":", 1)[1]: v for k, v in sorted(counts.items()) if k.startswith("dropped:")}
