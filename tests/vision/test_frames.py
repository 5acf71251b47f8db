"""Frame decoding and the image-stage plumbing: encodings, bad data, intrinsics, drop reasons."""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np
import pytest

from stages.io.records import CameraInfo, CompressedImage, Image, RawMessage, Text
from stages.vision import frames, stream

RNG = np.random.default_rng(0)
BGR = RNG.integers(0, 255, size=(6, 5, 3), dtype=np.uint8)


def _image(enc: str, arr: np.ndarray, pad: int = 0) -> Image:
    h, w = arr.shape[:2]
    row = arr.reshape(h, -1)
    data = np.hstack([row, np.zeros((h, pad), np.uint8)]).tobytes()
    return Image(1, 1, "cam", h, w, enc, 0, row.shape[1] + pad, data)


@pytest.mark.parametrize(
    ("enc", "arr", "expect"),
    [
        ("bgr8", BGR, BGR),
        ("rgb8", BGR[..., ::-1], BGR),
        ("mono8", BGR[..., 0], np.repeat(BGR[..., :1], 3, axis=2)),
        ("bgra8", np.dstack([BGR, np.full(BGR.shape[:2], 255, np.uint8)]), BGR),
    ],
)
def test_raw_encodings_with_row_padding(enc: str, arr: np.ndarray, expect: np.ndarray) -> None:
    img, reason = frames.decode(_image(enc, np.ascontiguousarray(arr), pad=3))
    assert reason is None and img is not None
    np.testing.assert_array_equal(img, expect)


def test_bad_raw_and_compressed_images_give_reasons() -> None:
    short = Image(1, 1, "cam", 480, 640, "rgb8", 0, 1920, bytes(30))
    assert frames.decode(short) == (None, frames.SIZE_MISMATCH)
    odd = _image("bgr8", BGR)._replace(encoding="bogus16")
    assert frames.decode(odd) == (None, frames.UNSUPPORTED_ENCODING)
    bad = CompressedImage(1, 1, "cam", "jpeg", b"\xff\xd8\xff" + bytes(50))
    assert frames.decode(bad) == (None, frames.CORRUPT_COMPRESSED)
    assert frames.decode(bad._replace(data=b"")) == (None, frames.CORRUPT_COMPRESSED)
    _, png = cv2.imencode(".png", BGR)
    img, reason = frames.decode(CompressedImage(1, 1, "cam", "png", png.tobytes()), gray=True)
    assert reason is None and img is not None and img.shape == BGR.shape[:2]


def test_intrinsics_from_camera_info() -> None:
    k = (500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0)
    info = CameraInfo(1, 1, "cam", 480, 640, "plumb_bob", (0.1, 0.0, 0.0, 0.0, 0.0), k, (), ())
    got = stream.intrinsics_from_info(info)
    assert got is not None
    np.testing.assert_array_equal(got[0], np.array(k).reshape(3, 3))
    assert got[1].tolist() == [0.1, 0.0, 0.0, 0.0, 0.0]
    assert stream.intrinsics_from_info(info._replace(k=(0.0,) * 9)) is None  # uncalibrated
    kp, dp = stream.intrinsics_from_params((500.0, 510.0, 320.0, 240.0))
    np.testing.assert_array_equal(kp, np.array(k).reshape(3, 3))
    assert dp.size == 0


def test_image_frames_counts_and_times() -> None:
    def raw(msgtype: str) -> RawMessage:
        return RawMessage("/cam", msgtype, "cdr", 5, 5, 0, b"")

    ci = "sensor_msgs/msg/CompressedImage"
    jpg = cv2.imencode(".jpg", BGR)[1].tobytes()
    items = [
        (raw(ci), CompressedImage(7, 9, "cam", "jpeg", jpg), None),
        (raw(ci), CompressedImage(0, 11, "cam", "jpeg", jpg), None),  # no stamp: log time
        (raw(ci), None, "cannot decode: truncated"),
        (raw("sensor_msgs/msg/Image"), None, "640x480 rgb8 image with step 1920 needs 921600"),
        (raw("std_msgs/msg/String"), Text(1, 1, "hi"), None),
    ]
    counts: Counter[str] = Counter()
    got = list(stream.image_frames(items, time_source="header", counts=counts))
    assert [(t, i) for t, i, _ in got] == [(7, 0), (11, 1)]
    assert counts["messages_in"] == 5
    assert stream.dropped(counts) == {
        "corrupt_compressed_image": 1,
        "image_size_mismatch": 1,
        "not_an_image_message": 1,
    }
    logs = list(stream.image_frames(items[:1], time_source="log", counts=Counter()))
    assert logs[0][0] == 9
    assert stream.metrics_path("out/s1.parquet").as_posix() == "out/s1.metrics.json"


def test_time_ordered_drops_repeated_stamps() -> None:
    rows = [(30, 2, "c"), (10, 0, "a"), (30, 1, "b"), (20, 3, "d")]
    out, dupes = stream.time_ordered(rows)
    assert out == [(10, 0, "a"), (20, 3, "d"), (30, 1, "b")] and dupes == 1
