"""Fetch a camera's chosen frames from a recording and encode one video key's files.

The frames each grid slot shows are chosen beforehand from ingest's image index (time ns per
frame); here they are read back from the recording by that time, decoded (the project's one
decoder, stages.camera.frames), turned to RGB, shrunk by `downscale` and encoded episode after
episode. A file is closed once it holds layout.VIDEO_FILE_MB; the next episode opens the next.
A chosen frame that no longer decodes shows the slot's nearest decodable neighbour, counted.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np

from stages.camera import frames as fr
from stages.camera.stream import image_frames
from stages.core.errors import ReachcastError
from stages.export import stats as st
from stages.export.layout import VIDEO_FILE_MB, VIDEO_PATH, VideoPlace
from stages.export.video import VideoSettings, VideoWriter
from stages.io.reader import open_recording

STATS_FRAMES = 30  # frames per episode sampled for the image statistics (evenly spaced)
STATS_SIDE = 150  # ... each shrunk by a whole step until its longer side is at most this


class CameraJob(NamedTuple):
    """One video key of one dataset: where its frames are and how to encode them."""

    key: str  # feature name, e.g. observation.images.face
    root: Path  # the dataset folder
    topic: str
    time_source: str  # roles.time_source: header | log
    fps: int
    settings: VideoSettings
    downscale: int  # 1: full size; 2: half width and height; ...
    sessions: list[tuple[Path, list[np.ndarray]]]  # recording, each episode's chosen frame times


class CameraResult(NamedTuple):
    """What encoding one key gave, per episode in order."""

    key: str
    places: list[VideoPlace]
    stats: list[st.Stats]
    height: int
    width: int
    undecodable: int  # slots whose chosen frame did not decode (a neighbour shown instead)
    salvage: dict[str, dict[str, Any]]  # recording -> what reading it lost (Salvage.record())


def rgb(record: Any, downscale: int) -> np.ndarray | None:
    """Return one frame as (H, W, 3) uint8 RGB, shrunk by `downscale` (area average), or None."""
    img, _why = fr.decode(record)
    if img is None:
        return None
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if downscale > 1:
        h, w = img.shape[:2]
        img = cv2.resize(img, (w // downscale, h // downscale), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img[..., ::-1])


def _fetch(recording: Path, job: CameraJob,
           wanted: set[int]) -> tuple[dict[int, Any], dict[str, Any]]:
    """Return {time ns: image record} of the wanted frames and what reading the file lost."""
    got: dict[int, Any] = {}
    with open_recording(recording) as rec:
        counts: Counter[str] = Counter()
        for t, _i, record in image_frames(rec.decoded([job.topic]), time_source=job.time_source,
                                          counts=counts, max_pixels=None):
            if t in wanted and t not in got:
                got[t] = record
        return got, rec.salvage.record()


def _sample(images: list[np.ndarray]) -> np.ndarray:
    """Return up to STATS_FRAMES evenly spaced frames, each shrunk to at most STATS_SIDE px."""
    pick = np.unique(np.linspace(0, len(images) - 1, min(STATS_FRAMES, len(images))).round()
                     .astype(int))
    step = max(1, -(-max(images[0].shape[:2]) // STATS_SIDE))
    return np.stack([images[i][::step, ::step] for i in pick])


class _Files:
    """The key's video files, opened one after another as each fills."""

    def __init__(self, job: CameraJob) -> None:
        self.job = job
        self.chunk, self.file = 0, -1
        self.writer: VideoWriter | None = None

    def episode_start(self, height: int, width: int) -> VideoWriter:
        if self.writer is not None and self.writer.bytes >= VIDEO_FILE_MB * 1024 * 1024:
            self.writer.close()
            self.writer = None
        if self.writer is None:
            self.file += 1
            if self.file == 1000:
                self.chunk, self.file = self.chunk + 1, 0
            path = self.job.root / VIDEO_PATH.format(video_key=self.job.key,
                                                     chunk_index=self.chunk, file_index=self.file)
            self.writer = VideoWriter(path, width=width, height=height, fps=self.job.fps,
                                      settings=self.job.settings)
        return self.writer

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def encode_key(job: CameraJob) -> CameraResult:
    """Encode every episode of one video key; return where each lies and its image stats."""
    files = _Files(job)
    places: list[VideoPlace] = []
    stats: list[st.Stats] = []
    size: tuple[int, int] | None = None
    undecodable = 0
    salvage: dict[str, dict[str, Any]] = {}
    try:
        for recording, episodes in job.sessions:
            wanted = {int(t) for times in episodes for t in times}
            records, salvage[str(recording)] = _fetch(recording, job, wanted)
            cache: dict[int, np.ndarray | None] = {}
            for times in episodes:
                images: list[np.ndarray | None] = []
                for t in times.tolist():
                    if t not in cache:
                        rec = records.get(t)
                        cache[t] = None if rec is None else rgb(rec, job.downscale)
                    images.append(cache[t])
                filled, bad = _fill(images)
                if not filled:
                    raise ReachcastError(f"{recording}: no decodable frame of {job.topic} in an "
                                         "episode the image index says has frames")
                undecodable += bad
                if size is None:
                    h, w = filled[0].shape[:2]
                    size = (h - h % 2, w - w % 2)  # yuv420p needs even sides
                filled = [_fit(im, size) for im in filled]
                writer = files.episode_start(*size)
                start = writer.frames
                for im in filled:
                    writer.add(im)
                places.append(VideoPlace(files.chunk, files.file, start / job.fps,
                                         writer.frames / job.fps))
                stats.append(st.image_stats(_sample(filled), len(filled)))
    finally:
        files.close()
    h, w = size or (0, 0)
    return CameraResult(job.key, places, stats, h, w, undecodable, salvage)


def _fill(images: list[np.ndarray | None]) -> tuple[list[np.ndarray], int]:
    """Replace each missing frame by the nearest present one (earlier first); count them."""
    present = [i for i, im in enumerate(images) if im is not None]
    if not present:
        return [], len(images)
    idx = np.array(present)
    out = []
    for i, im in enumerate(images):
        if im is not None:
            out.append(im)
            continue
        j = idx[np.argmin(np.abs(idx - i) * 2 + (idx > i))]
        out.append(images[int(j)])  # type: ignore[arg-type]
    return out, len(images) - len(present)


def _fit(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Return img at (height, width) = size: cropped by the odd pixel, resized if it differs."""
    h, w = size
    if img.shape[0] == h and img.shape[1] == w:
        return img
    if img.shape[0] - h in (0, 1) and img.shape[1] - w in (0, 1):
        return np.ascontiguousarray(img[:h, :w])
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
