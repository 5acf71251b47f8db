"""bench_vision's measuring parts: recording excerpts, and CPU time that counts worker processes."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np

from stages.bench import vision as bv
from stages.core.parallel import parallel_map
from stages.io.reader import open_recording
from stages.io.records import CompressedImage
from stages.io.roles import Roles


def _jpeg(grey: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((8, 8, 3), grey, np.uint8))
    assert ok
    return buf.tobytes()


def test_excerpt_keeps_the_first_face_frames_and_the_messages_among_them(tmp_path: Path) -> None:
    face = [_jpeg(10 * i) for i in range(6)]
    hand = [_jpeg(200 - 10 * i) for i in range(6)]
    src = bv.write_recording(tmp_path / "src.mcap", hand=hand, face_jpegs=face)
    roles = Roles()
    assert bv.excerpt(src, tmp_path / "cut.mcap", 4, roles) == 4
    with open_recording(tmp_path / "cut.mcap") as rec:
        counts = {c.topic: c.count for c in rec.channels()}
        got = [r.data for _raw, r, _e in rec.decoded([roles.face_image])
               if isinstance(r, CompressedImage)]  # fmt: skip
    assert got == face[:4]
    assert counts[roles.face_info] == 1 and counts[roles.tf_static] == 1
    # both cameras log at the same times, camera b first: its 5th frame precedes face frame 5
    assert counts[roles.hand_image] == 5
    assert bv.excerpt(src, tmp_path / "all.mcap", 50, roles) == 6  # fewer than asked: all


def test_tree_cpu_counts_the_workers_of_a_pool(tmp_path: Path) -> None:
    items = [40_000] * 6
    c0 = time.process_time()
    for n in items:
        math.factorial(n)
    inline = time.process_time() - c0
    bv._stop_forkserver()
    c0 = bv._tree_cpu_s()
    own0 = time.process_time()
    assert len(list(parallel_map(math.factorial, items, workers=2))) == len(items)
    bv._stop_forkserver()
    tree, own = bv._tree_cpu_s() - c0, time.process_time() - own0
    assert tree >= 0.8 * inline  # the workers' factorials are counted
    assert own < 0.5 * inline  # this process did not do them itself
