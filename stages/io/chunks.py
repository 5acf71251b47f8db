"""Decompress one chunk within a memory budget, and merge chunks' messages into log-time order.

The budget, whatever a file claims (a 132 KB file can claim four 1 GiB chunks):
- a chunk may hold at most MAX_CHUNK_BYTES uncompressed (refused as `too_large`), whatever its
  compression ratio: the bound is on the bytes memory must hold, and a real chunk may compress
  over 1000x (a JPEG padded with zeros) next to the CameraInfo and tf it carries, which a ratio
  cap threw away with it (issue 27, case 10);
- output is produced in PIECE_BYTES pieces into one buffer of the declared size, and a stream
  that would grow past it is stopped there (`size_lies`), so nothing is ever allocated beyond
  the declared (and already capped) size;
- merge_ordered holds at most MAX_REORDER_BYTES of messages waiting for a later chunk.
At worst a reader holds one chunk (<= 128 MiB), its messages' copies (<= 128 MiB), the
reorder buffer (<= 64 MiB) and the message its caller still holds (<= 128 MiB): about 450 MiB
on top of the CLI's ~320 MiB of imports, under 1 GB of RSS for any file. The price: a single
message over 128 MiB (uncompressed) cannot be read; its chunk is refused as `too_large`.
"""

from __future__ import annotations

import bz2
import heapq
from collections.abc import Iterable, Iterator
from typing import Protocol

import lz4.frame
import zstandard

from stages.io.records import RawMessage

MAX_CHUNK_BYTES = 128 << 20  # uncompressed bytes of one chunk
MAX_REORDER_BYTES = 64 << 20  # message bytes held back to restore log-time order
PIECE_BYTES = 1 << 20  # decompressed per step

Buffer = bytes | bytearray | memoryview  # what a chunk's bytes may be held in


class ChunkError(Exception):
    """A chunk cannot be used; `key` is one of base.CHUNK_REASONS, the message says why."""

    def __init__(self, key: str, detail: str) -> None:
        self.key = key
        super().__init__(detail)


def check_claim(claimed: int, compressed: int, compression: str) -> None:
    """Refuse a chunk whose declared uncompressed size breaks the memory budget."""
    if claimed > MAX_CHUNK_BYTES:
        raise ChunkError(
            "too_large",
            f"chunk claims {claimed} bytes uncompressed (over {MAX_CHUNK_BYTES}): refused",
        )


def _fill(pieces: Iterator[bytes], size: int, compression: str) -> bytearray:
    out = bytearray(size)
    view = memoryview(out)
    pos = 0
    for piece in pieces:
        if pos + len(piece) > size:
            raise ChunkError("size_lies", f"{compression} data holds more than the {size} bytes "
                             "the chunk declares")  # fmt: skip
        view[pos : pos + len(piece)] = piece
        pos += len(piece)
    view.release()
    if pos != size:
        raise ChunkError("size_lies", f"chunk holds {pos} bytes uncompressed, header says {size}")
    return out


def _zstd(data: bytes | memoryview) -> Iterator[bytes]:
    reader = zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True)
    while piece := reader.read(PIECE_BYTES):
        yield piece


def _zstd_whole(data: bytes | memoryview, size: int) -> bytes | None:
    """Return a chunk that is exactly one zstd frame of `size` bytes (its header says so), in
    one call; None for anything else (data after the frame, a corrupt frame), which the
    piecewise reader then reads or refuses with its own reason. Allocates `size`, already
    within the budget."""
    try:
        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size,
                                                      allow_extra_data=False)
    except zstandard.ZstdError:
        return None
    return out if len(out) == size else None


class _Stepper(Protocol):
    @property
    def eof(self) -> bool: ...

    @property
    def needs_input(self) -> bool: ...

    def decompress(self, data: bytes | memoryview, max_length: int = -1) -> bytes: ...


def _stepped(dec: _Stepper, data: bytes | memoryview, compression: str) -> Iterator[bytes]:
    piece = dec.decompress(data, max_length=PIECE_BYTES)
    while True:
        if piece:
            yield piece
        if dec.eof:
            return
        if dec.needs_input:
            raise ChunkError("bad_compression", f"{compression} stream ends before its end mark")
        piece = dec.decompress(b"", max_length=PIECE_BYTES)


def decompress(
    compression: str, data: bytes | memoryview, size: int
) -> bytes | bytearray | memoryview:
    """Return the `size` uncompressed bytes of a chunk, in bounded pieces; raise ChunkError."""
    check_claim(size, len(data), compression)
    if compression in ("", "none"):
        if len(data) != size:
            raise ChunkError("size_lies", f"uncompressed chunk holds {len(data)} bytes, "
                             f"its header says {size}")  # fmt: skip
        return data
    try:
        if compression == "zstd":
            declared = zstandard.frame_content_size(data)
            if declared not in (-1, size):
                raise ChunkError("size_lies", f"zstd frame says {declared} bytes, chunk {size}")
            if declared == size > 0:  # one frame of the declared size: one call, 4x faster
                whole = _zstd_whole(data, size)
                if whole is not None:
                    return whole
            return _fill(_zstd(data), size, compression)
        if compression == "lz4":
            return _fill(_stepped(lz4.frame.LZ4FrameDecompressor(), data, "lz4"), size, "lz4")
        if compression == "bz2":
            return _fill(_stepped(bz2.BZ2Decompressor(), data, "bz2"), size, "bz2")
    except (zstandard.ZstdError, RuntimeError, ValueError, OSError, EOFError) as err:
        raise ChunkError("bad_compression", f"{compression} decompression failed: {err}") from err
    raise ChunkError("unsupported_compression", f"unsupported chunk compression '{compression}'")


def merge_ordered(chunks: Iterable[tuple[int | None, list[RawMessage]]]) -> Iterator[RawMessage]:
    """Yield messages in log-time order from chunks given as (next chunk's start ns, messages).

    Each chunk's messages must be sorted; a message waits while a later chunk may still hold
    an earlier one, up to MAX_REORDER_BYTES (beyond it the earliest are let go, out of order).
    """
    heap: list[tuple[int, int, RawMessage]] = []
    held = 0
    order = 0
    for bound, msgs in chunks:
        if not heap and (bound is None or not msgs or msgs[-1].log_time <= bound):
            yield from msgs
            del msgs  # not held while the next chunk is decompressed
            continue
        for m in msgs:
            heapq.heappush(heap, (m.log_time, order, m))
            held += len(m.data)
            order += 1
        del msgs
        while heap and (bound is None or heap[0][0] <= bound or held > MAX_REORDER_BYTES):
            m = heapq.heappop(heap)[2]
            held -= len(m.data)
            yield m
