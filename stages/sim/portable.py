"""OpenCV's results the same on every x86-64 CPU while the simulator draws.

OpenCV picks SIMD code at run time (SSE4, AVX2, AVX-512) and splits images into one stripe per
thread; several of the functions the simulator uses (addWeighted, filter2D, warpAffine,
warpPerspective, GaussianBlur on float images) round differently on each path, so the same params
gave different sample bytes on different machines (an AVX2-only EPYC against the machine that
pinned the sample's hashes). While simulating, OpenCV runs its baseline code on one thread: the
same instructions wherever it runs, so the same bytes. The cost is small (the renderer's time is
mostly NumPy and JPEG encoding, which are exact).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import cv2


@contextmanager
def portable_opencv() -> Iterator[None]:
    """Run the body with OpenCV's dispatched SIMD off and one thread; restore both after."""
    optimized, threads = cv2.useOptimized(), cv2.getNumThreads()
    cv2.setUseOptimized(False)
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setUseOptimized(optimized)
        cv2.setNumThreads(threads)
