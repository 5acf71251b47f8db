"""Frame decoding and the image-stage plumbing: encodings, bad data, intrinsics, drop reasons."""

from __future__ import annotations

import struct
from collections import Counter

import cv2
import numpy as np
import pytest

from stages.camera import frames, stream
from stages.core.outputs import metrics_path
from stages.io.records import CameraInfo, CompressedImage, Image, RawMessage, Text
from stages.vision import lens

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
    assert metrics_path("out/s1.parquet").as_posix() == "out/s1.metrics.json"


def test_time_ordered_drops_repeated_stamps() -> None:
    rows = [(30, 2, "c"), (10, 0, "a"), (30, 1, "b"), (20, 3, "d")]
    out, dupes = stream.time_ordered(rows)
    assert out == [(10, 0, "a"), (20, 3, "d"), (30, 1, "b")] and dupes == 1


# --- header sizes, checked before decoding -----------------------------------------------------


def _jpeg(arr: np.ndarray, *flags: int) -> bytes:
    return cv2.imencode(".jpg", arr, list(flags))[1].tobytes()


@pytest.mark.parametrize(("w", "h"), [(1, 1), (641, 479), (1280, 960), (3000, 17)])
def test_compressed_size_reads_png_and_jpeg_headers(w: int, h: int) -> None:
    arr = np.zeros((h, w, 3), np.uint8)
    assert frames.compressed_size(cv2.imencode(".png", arr)[1].tobytes()) == (w, h, "png", 8)
    assert frames.compressed_size(_jpeg(arr)) == (w, h, "jpeg", 8)
    prog = _jpeg(arr, cv2.IMWRITE_JPEG_PROGRESSIVE, 1)  # SOF2 behind JFIF and tables
    assert frames.compressed_size(prog) == (w, h, "jpeg", 8)
    deep = cv2.imencode(".png", np.zeros((h, w), np.uint16))[1].tobytes()
    assert frames.compressed_size(deep) == (w, h, "png", 16)


def test_compressed_size_refuses_what_it_cannot_read() -> None:
    png = cv2.imencode(".png", BGR)[1].tobytes()
    jpg = _jpeg(BGR)
    sof = jpg.index(b"\xff\xc0")
    for bad in (b"", b"x" * 40, png[:20], jpg[:sof + 4], b"\xff\xd8\xff\xda\x00\x02",
                jpg[:2] + b"\x00" + jpg[3:], b"GIF89a" + bytes(30)):  # fmt: skip
        assert frames.compressed_size(bad) is None, bad[:12]
    zero = bytearray(jpg)
    zero[sof + 5 : sof + 7] = b"\x00\x00"  # height 0: defined later by DNL, unsupported
    assert frames.compressed_size(bytes(zero)) is None


def test_oversized_frames_are_refused_from_their_header() -> None:
    big = bytearray(_jpeg(BGR))
    sof = big.index(b"\xff\xc0")
    big[sof + 5 : sof + 9] = struct.pack(">HH", 5000, 5000)  # 25 Mpx claimed by 700 bytes
    rec = CompressedImage(1, 1, "cam", "jpeg", bytes(big))
    assert frames.check(rec) == frames.TOO_LARGE
    assert frames.decode(rec, max_pixels=frames.MAX_PIXELS) == (None, frames.TOO_LARGE)
    assert frames.check(rec, max_pixels=5000 * 5000) is None  # the cap is a parameter
    raw = _image("mono8", np.zeros((40, 50), np.uint8))
    assert frames.check(raw, max_pixels=50 * 40) is None
    assert frames.check(raw, max_pixels=50 * 40 - 1) == frames.TOO_LARGE


def test_raw_data_length_must_equal_height_times_step() -> None:
    ok = _image("bgr8", BGR, pad=2)
    assert frames.check(ok) is None
    for data in (ok.data[:-1], ok.data + b"\x00"):
        assert frames.decode(ok._replace(data=data)) == (None, frames.SIZE_MISMATCH)
    assert frames.decode(ok._replace(step=5 * 3 - 1)) == (None, frames.SIZE_MISMATCH)
    assert frames.decode(ok._replace(width=0)) == (None, frames.SIZE_MISMATCH)
    odd = _image("yuv422", np.zeros((4, 5, 2), np.uint8))  # a UYVY pair spans two pixels
    assert frames.decode(odd) == (None, frames.SIZE_MISMATCH)


@pytest.mark.parametrize(
    ("fmt", "data", "reason"),
    [
        ("16UC1; compressedDepth", "png", frames.UNSUPPORTED_FORMAT),
        ("rgb8; compressedDepth", "png", frames.UNSUPPORTED_FORMAT),
        ("theora", "junk", frames.UNSUPPORTED_FORMAT),
        ("jpeg", "junk", frames.CORRUPT_COMPRESSED),
        ("bgr8; jpeg compressed bgr8", "junk", frames.CORRUPT_COMPRESSED),
        ("", "junk", frames.CORRUPT_COMPRESSED),
        ("tiff", "tiff", frames.UNSUPPORTED_FORMAT),  # OpenCV would decode it, unchecked
    ],
)
def test_compressed_formats_refused_with_a_fixed_reason(fmt: str, data: str, reason: str) -> None:
    payload = {
        "png": cv2.imencode(".png", BGR)[1].tobytes(),
        "junk": b"\x00\x01" * 40,
        "tiff": cv2.imencode(".tiff", BGR)[1].tobytes(),
    }[data]
    assert frames.decode(CompressedImage(1, 1, "cam", fmt, payload)) == (None, reason)


def test_image_frames_drop_what_the_header_refuses() -> None:
    def raw(msgtype: str) -> RawMessage:
        return RawMessage("/cam", "sensor_msgs/msg/" + msgtype, "cdr", 5, 5, 0, b"")

    big = _image("mono8", np.zeros((64, 64), np.uint8))
    items = [
        (raw("Image"), big, None),
        (raw("Image"), big._replace(encoding="32FC1"), None),
        (raw("Image"), big._replace(data=big.data[:-64]), None),
        (raw("CompressedImage"), CompressedImage(3, 3, "c", "16UC1; compressedDepth", b""), None),
        (raw("CompressedImage"), CompressedImage(4, 4, "c", "png", b"\x89PNG"), None),
    ]
    counts: Counter[str] = Counter()
    got = list(stream.image_frames(items, time_source="log", counts=counts, max_pixels=64 * 64))
    assert len(got) == 1 and counts["messages_in"] == 5
    assert stream.dropped(counts) == {
        "corrupt_compressed_image": 1,
        "image_size_mismatch": 1,
        "unsupported_format": 1,
        "unsupported_image_encoding": 1,
    }
    counts.clear()
    one = items[:1]
    assert list(stream.image_frames(one, time_source="log", counts=counts, max_pixels=4096))
    assert not list(stream.image_frames(one, time_source="log", counts=counts, max_pixels=4095))
    assert stream.dropped(counts) == {"image_too_large": 1}


# --- intrinsics: plausible for the image, distortion models ------------------------------------

K = (500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0)


def _info(k: tuple[float, ...] = K, model: str = "plumb_bob", d: tuple[float, ...] = (0.0,) * 5,
          size: tuple[int, int] = (640, 480)) -> CameraInfo:  # fmt: skip
    return CameraInfo(1, 1, "cam", size[1], size[0], model, d, k, (), ())


@pytest.mark.parametrize(
    ("k", "words"),
    [
        ((1e-12, 0, 320, 0, 1e-12, 240, 0, 0, 1), ["fx=1e-12", "[64, 12800] px"]),
        ((1e300, 0, 320, 0, 1e300, 240, 0, 0, 1), ["fx=1e+300"]),
        ((500, 0, 320, 0, 63.9, 240, 0, 0, 1), ["fy=63.9"]),
        ((500, 0, 12801, 0, 500, 240, 0, 0, 1), ["cx=12801", "cx in [0, 640]"]),
        ((500, 0, 320, 0, 500, -1, 0, 0, 1), ["cy=-1"]),
        ((500, 0, 320, 0, 500, 240, 0, 0, 2), ["0 0 1"]),
        ((500, 0, 320, 0, float("inf"), 240, 0, 0, 1), ["not finite", "fy=inf"]),
        ((500.0, 0.0, 320.0), ["has 3 values"]),
    ],
)
def test_implausible_camera_matrix_is_refused_with_its_values(
    k: tuple[float, ...], words: list[str]
) -> None:
    with pytest.raises(lens.IntrinsicsError) as err:
        stream.intrinsics_from_info(_info(k))
    for w in words:
        assert w in str(err.value)


def test_focal_range_bounds_are_inclusive_and_params() -> None:
    lo = (64.0, 0, 320, 0, 12800.0, 240, 0, 0, 1)  # 0.1 and 20 x 640
    assert stream.intrinsics_from_info(_info(lo)) is not None
    with pytest.raises(lens.IntrinsicsError, match=r"\[32, 3200\] px"):
        stream.intrinsics_from_info(_info(lo), focal_range=(0.05, 5.0))
    assert stream.intrinsics_from_info(_info((50.0, 0, 320, 0, 50.0, 240, 0, 0, 1)),
                                       focal_range=(0.05, 5.0)) is not None  # fmt: skip


def test_camera_info_without_a_size_is_checked_against_a_frame() -> None:
    info = _info(size=(0, 0))
    assert stream.intrinsics_from_info(info, size=(640, 480)) is not None
    with pytest.raises(lens.IntrinsicsError, match="100x80 image"):
        stream.intrinsics_from_info(info, size=(100, 80))  # cx = 320 lies outside


def test_params_intrinsics_are_checked_too() -> None:
    k, d = stream.intrinsics_from_params((500.0, 510.0, 320.0, 240.0), size=(640, 480))
    np.testing.assert_array_equal(k, np.array(K).reshape(3, 3))
    assert d.size == 0
    for bad in ((1e-12, 500.0, 320.0, 240.0), (500.0, 500.0, 700.0, 240.0),
                (500.0, float("nan"), 320.0, 240.0), (500.0, 500.0, 320.0)):  # fmt: skip
        with pytest.raises(lens.IntrinsicsError):
            stream.intrinsics_from_params(bad, size=(640, 480))


def test_distortion_models() -> None:
    d5, d8, d4 = (0.1, -0.2, 0.001, 0.002, 0.05), tuple(np.linspace(0.1, 0.8, 8)), (0.1, 0.01, 0, 0)
    got = stream.intrinsics_from_info(_info(d=d5))
    assert got is not None and got[1].tolist() == list(d5)
    got = stream.intrinsics_from_info(_info(model="rational_polynomial", d=d8))
    assert got is not None and np.asarray(got[1]).tolist() == list(d8)
    got = stream.intrinsics_from_info(_info(model="equidistant", d=d4))
    assert got is not None and isinstance(got[1], lens.Fisheye)
    assert got[1].coeffs.tolist() == list(d4)
    for model, d in (("", ()), ("", (0.0,) * 5), ("plumb_bob", ())):
        got = stream.intrinsics_from_info(_info(model=model, d=d))
        assert got is not None and np.asarray(got[1]).size == 0
    for model, d, words in (
        ("kannala_brandt8", d4, "unknown distortion model 'kannala_brandt8'"),
        ("", d5, "unknown distortion model ''"),
        ("equidistant", d5, "needs 4 coefficients, got 5"),
        ("rational_polynomial", d5, "needs 8 coefficients, got 5"),
        ("plumb_bob", (0.1, float("nan"), 0, 0, 0), "not finite"),
    ):
        with pytest.raises(lens.IntrinsicsError, match=words):
            stream.intrinsics_from_info(_info(model=model, d=d))


def test_camera_takes_the_first_calibrated_info_and_names_the_topic() -> None:
    infos = [Text(1, 1, "x"), _info((0.0,) * 9), _info()]
    got = stream.camera(infos, lambda: None, None, info_topic="/c/info", section="hand_track")
    assert got is not None and got[2] == "camera_info" and got[0][1, 1] == 510.0
    assert stream.camera([], lambda: (640, 480), (500.0, 510.0, 320.0, 240.0),
                         info_topic="/c/info", section="hand_track")[2] == "params"  # fmt: skip
    assert stream.camera([_info((0.0,) * 9)], lambda: None, None, info_topic="/c",
                         section="s") is None  # fmt: skip
    with pytest.raises(lens.IntrinsicsError, match=r"CameraInfo on /c/info: .*fx=1e-12"):
        stream.camera([_info((1e-12, 0, 320, 0, 1, 240, 0, 0, 1))], lambda: None, None,
                      info_topic="/c/info", section="s")  # fmt: skip
    with pytest.raises(lens.IntrinsicsError, match=r"params hand_track\.intrinsics"):
        stream.camera([], lambda: (640, 480), (5.0, 5.0, 320.0, 240.0), info_topic="/c",
                      section="hand_track")  # fmt: skip


def test_focal_range_param_must_be_an_interval() -> None:
    from stages.core.errors import ParamsError

    with pytest.raises(ParamsError, match=r"hand_track\.focal_range"):
        stream.camera([_info()], lambda: None, None, info_topic="/c", section="hand_track",
                      focal_range=(20.0, 0.1))  # fmt: skip
