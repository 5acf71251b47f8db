"""Encode RGB frames into an MP4 with PyAV at fixed settings (the same bytes on re-run).

Frame k of a file gets pts k in a 1/fps time base, so its time is exactly k / fps: what LeRobot's
loader expects (`from_timestamp + timestamp`). The encoder runs on one thread with a fixed
preset, GOP and CRF and no B-frame reordering for H.264; SVT-AV1's assembly is capped at AVX2
(as stages.cpu caps every other library) so the bytes do not depend on the CPU.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from stages import cpu
from stages.core.errors import ReachcastError

ENCODERS = {"av1": "libsvtav1", "h264": "libx264"}  # params codec -> PyAV encoder
CANONICAL = {"av1": "av1", "h264": "h264"}  # what a decoder reports as the stream's codec
PIX_FMT = "yuv420p"


class VideoSettings(NamedTuple):
    """How every video of an export is encoded."""

    codec: str  # av1 | h264
    crf: int  # constant rate factor: lower is better quality, larger files
    gop: int  # frames between keyframes (LeRobot's default 2: quick random access)
    preset: int  # av1: SVT-AV1 preset 0..13; h264: index into X264_PRESETS


X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow",
                "slower", "veryslow")


def codec_options(s: VideoSettings) -> dict[str, str]:
    """Return the encoder's options: one thread, fixed GOP and quality, no scene-cut keyframes."""
    if s.codec == "av1":
        params = "lp=1:scd=0"
        if cpu.enabled():
            params += ":asm=avx2"
        return {"crf": str(s.crf), "preset": str(s.preset), "g": str(s.gop),
                "svtav1-params": params}
    if s.codec == "h264":
        return {"crf": str(s.crf), "preset": X264_PRESETS[s.preset], "g": str(s.gop),
                "keyint_min": str(s.gop), "bf": "0", "sc_threshold": "0", "threads": "1"}
    raise ReachcastError(f"export: unknown codec '{s.codec}' (av1 | h264)")


class VideoWriter:
    """One MP4 being written: frames in, back to back, each 1/fps after the one before."""

    def __init__(self, path: Path, *, width: int, height: int, fps: int,
                 settings: VideoSettings) -> None:
        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its banner unless told: errors only
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.frames = 0
        self.bytes = 0  # packet bytes muxed so far
        self._container: Any = av.open(str(path), mode="w", format="mp4",
                                       options={"fflags": "+bitexact"})
        stream: Any = self._container.add_stream(ENCODERS[settings.codec], rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, PIX_FMT
        stream.codec_context.thread_count = 1
        stream.options = {**codec_options(settings), "flags": "+bitexact"}
        self._stream: Any = stream
        self._av = av

    def add(self, rgb: np.ndarray) -> None:
        """Encode one (H, W, 3) uint8 RGB frame at time frames / fps."""
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        self._mux(self._stream.encode(frame))
        self.frames += 1

    def _mux(self, packets: list[Any]) -> None:
        for p in packets:
            self.bytes += p.size
            self._container.mux(p)

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        self._mux(self._stream.encode(None))
        self._container.close()
