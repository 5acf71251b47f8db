"""OpenCV's results the same on every x86-64 CPU while the simulator draws.

OpenCV picks SIMD code at run time (SSE4, AVX2, AVX-512) and splits images into one stripe per
thread; several of the functions the simulator uses (addWeighted, filter2D, warpAffine,
warpPerspective, GaussianBlur on float images) round differently on each path, so the same params
gave different sample bytes on different machines (an AVX2-only EPYC against the machine that
pinned the sample's hashes). While simulating, OpenCV runs its baseline code on one thread: the
same instructions wherever it runs, so the same bytes. IPP is switched off too, and OpenCV keeps
that switch per thread (a new thread starts with IPP on), so a thread that draws must enter
portable_opencv itself (stages.sim.prefetch does). The cost is small (the renderer's time is
mostly NumPy and JPEG encoding, which are exact).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import cv2


@contextmanager
def portable_opencv() -> Iterator[None]:
    """Run the body with OpenCV's dispatched SIMD and this thread's IPP off, on one thread.

    All three are restored after.
    """
    optimized, ipp, threads = cv2.useOptimized(), cv2.ipp.useIPP(), cv2.getNumThreads()
    cv2.setUseOptimized(False)  # also switches IPP off, for the calling thread only
    cv2.ipp.setUseIPP(False)
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setUseOptimized(optimized)
        cv2.ipp.setUseIPP(ipp)
        cv2.setNumThreads(threads)
