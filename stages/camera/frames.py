"""Decode image records (CompressedImage, Image) into BGR or grey uint8 arrays, or a drop reason.

Sizes are checked before any pixel is decoded: a compressed frame's width and height come from its
PNG IHDR or JPEG SOFn header (`compressed_size`), a raw frame's from its fields, checked against
len(data) == height * step. Only PNG and JPEG payloads reach cv2.imdecode (OpenCV would decode
other containers too, without a header check here).
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from stages.io.records import CompressedImage, Image

MAX_PIXELS = 4096 * 4096  # default cap on width x height (params: <stage>.max_image_pixels)

# reasons a frame is dropped (keys of the stages' metrics "dropped" maps)
CORRUPT_COMPRESSED = "corrupt_compressed_image"
SIZE_MISMATCH = "image_size_mismatch"
UNSUPPORTED_ENCODING = "unsupported_image_encoding"
UNSUPPORTED_FORMAT = "unsupported_format"  # a CompressedImage not JPEG/PNG (compressedDepth)
TOO_LARGE = "image_too_large"

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # SOFn (not DHT, JPG, DAC)
_STANDALONE = frozenset([0x01, *range(0xD0, 0xD8)])  # TEM, RST0-7: no length field

# sensor_msgs/Image encoding -> (bytes per pixel, kind, cv2 conversion to BGR, to grey)
_RAW: dict[str, tuple[int, str, int | None, int | None]] = {
    "mono8": (1, "mono", None, None),
    "8uc1": (1, "mono", None, None),
    "mono16": (2, "mono16", None, None),
    "16uc1": (2, "mono16", None, None),
    "bgr8": (3, "color", None, cv2.COLOR_BGR2GRAY),
    "8uc3": (3, "color", None, cv2.COLOR_BGR2GRAY),
    "rgb8": (3, "color", cv2.COLOR_RGB2BGR, cv2.COLOR_RGB2GRAY),
    "bgra8": (4, "color", cv2.COLOR_BGRA2BGR, cv2.COLOR_BGRA2GRAY),
    "8uc4": (4, "color", cv2.COLOR_BGRA2BGR, cv2.COLOR_BGRA2GRAY),
    "rgba8": (4, "color", cv2.COLOR_RGBA2BGR, cv2.COLOR_RGBA2GRAY),
    # ROS names the first 2x2 cell; OpenCV names the cell one pixel in (as cv_bridge maps them)
    "bayer_rggb8": (1, "bayer", cv2.COLOR_BayerBG2BGR, cv2.COLOR_BayerBG2GRAY),
    "bayer_bggr8": (1, "bayer", cv2.COLOR_BayerRG2BGR, cv2.COLOR_BayerRG2GRAY),
    "bayer_gbrg8": (1, "bayer", cv2.COLOR_BayerGR2BGR, cv2.COLOR_BayerGR2GRAY),
    "bayer_grbg8": (1, "bayer", cv2.COLOR_BayerGB2BGR, cv2.COLOR_BayerGB2GRAY),
    # yuv422 is UYVY in ROS; yuv422_yuy2 (and yuyv) is YUYV; 2 bytes per pixel, even widths
    "yuv422": (2, "yuv", cv2.COLOR_YUV2BGR_UYVY, cv2.COLOR_YUV2GRAY_UYVY),
    "uyvy": (2, "yuv", cv2.COLOR_YUV2BGR_UYVY, cv2.COLOR_YUV2GRAY_UYVY),
    "yuv422_yuy2": (2, "yuv", cv2.COLOR_YUV2BGR_YUY2, cv2.COLOR_YUV2GRAY_YUY2),
    "yuyv": (2, "yuv", cv2.COLOR_YUV2BGR_YUY2, cv2.COLOR_YUV2GRAY_YUY2),
    "yuy2": (2, "yuv", cv2.COLOR_YUV2BGR_YUY2, cv2.COLOR_YUV2GRAY_YUY2),
}


def compressed_size(data: bytes) -> tuple[int, int, str, int] | None:
    """Return (width px, height px, "png" | "jpeg", bits per sample) from the header, or None.

    Reads only the PNG IHDR chunk or the JPEG markers up to the first SOFn; None when the bytes
    are neither, or the header is cut short or names a zero size.
    """
    if data.startswith(PNG_SIGNATURE):
        if len(data) < 26 or data[12:16] != b"IHDR":
            return None
        w, h = struct.unpack_from(">II", data, 16)
        return (w, h, "png", data[24]) if w > 0 and h > 0 else None
    if not data.startswith(b"\xff\xd8"):
        return None
    p, n = 2, len(data)
    while p + 1 < n:
        if data[p] != 0xFF:
            return None  # markers must follow one another until the frame header
        while p < n and data[p] == 0xFF:  # fill bytes
            p += 1
        if p >= n:
            return None
        m = data[p]
        p += 1
        if m in _STANDALONE:
            continue
        if m in (0xD8, 0xD9, 0xDA) or p + 2 > n:
            return None  # SOI again, EOI or scan data before any frame header
        length = int.from_bytes(data[p : p + 2], "big")
        if length < 2:
            return None
        if m in _SOF:
            if p + 7 > n:
                return None
            bits, h, w = data[p + 2], *struct.unpack_from(">HH", data, p + 3)
            return (w, h, "jpeg", bits) if w > 0 and h > 0 else None
        p += length
    return None


def _format_problem(fmt: str) -> bool:
    """Return True for a CompressedImage format refused whatever its bytes (compressedDepth)."""
    return "compresseddepth" in fmt.lower()


def _rgb_order(fmt: str) -> bool:
    """Return True when image_transport says the payload holds RGB, not BGR, channel order.

    `"rgb8; jpeg compressed bgr8"` (compressed_image_transport's usual string) holds BGR;
    `"rgb8; png compressed rgb8"` holds the RGB bytes as they were.
    """
    _, sep, tail = fmt.lower().partition(";")
    if not sep:
        return False
    words = tail.split()
    if "compressed" not in words:
        return False
    i = words.index("compressed")
    return i + 1 < len(words) and words[i + 1].startswith("rgb")


def check(record: CompressedImage | Image, *, max_pixels: int | None = MAX_PIXELS) -> str | None:
    """Return the reason a frame cannot be decoded, from its header only, or None when it can."""
    if isinstance(record, CompressedImage):
        if _format_problem(record.format):
            return UNSUPPORTED_FORMAT
        size = compressed_size(record.data)
        if size is None:
            return _not_png_or_jpeg(record.format)
        w, h = size[0], size[1]
        return TOO_LARGE if max_pixels is not None and w * h > max_pixels else None
    layout = _RAW.get(record.encoding.strip().lower())
    if layout is None:
        return UNSUPPORTED_ENCODING
    w, h = record.width, record.height
    if w <= 0 or h <= 0:
        return SIZE_MISMATCH
    if max_pixels is not None and w * h > max_pixels:
        return TOO_LARGE
    bpp, kind = layout[0], layout[1]
    if record.step < w * bpp or len(record.data) != record.step * h:
        return SIZE_MISMATCH
    if kind == "yuv" and w % 2:
        return SIZE_MISMATCH  # a UYVY/YUYV pair covers two pixels
    return None


def _not_png_or_jpeg(fmt: str) -> str:
    """Return the reason for bytes without a PNG/JPEG header: corrupt, or a format not decoded."""
    words = fmt.lower().replace(";", " ").split()
    if not words or any(w in ("jpeg", "jpg", "png") for w in words):
        return CORRUPT_COMPRESSED
    return UNSUPPORTED_FORMAT


def image_size(record: CompressedImage | Image) -> tuple[int, int] | None:
    """Return (width, height) px of a frame from its header or fields, or None when unreadable."""
    if isinstance(record, Image):
        return (record.width, record.height) if record.width > 0 and record.height > 0 else None
    size = compressed_size(record.data)
    return None if size is None else (size[0], size[1])


def to_8bit(arr: np.ndarray) -> np.ndarray:
    """Return a 16-bit image scaled to uint8: its 99.9th percentile (sampled) maps to 255."""
    hi = float(np.percentile(arr[::4, ::4], 99.9)) if arr.size else 0.0
    return cv2.convertScaleAbs(arr, alpha=255.0 / max(hi, 1.0))


def decode_compressed(
    data: bytes, *, gray: bool = False, fmt: str = "", max_pixels: int | None = None
) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR (H, W, 3) or grey (H, W) uint8, None) for JPEG/PNG bytes, or (None, reason).

    `fmt` is the CompressedImage format string ("jpeg", "bgr8; jpeg compressed bgr8", ...).
    """
    reason = check(CompressedImage(0, 0, "", fmt, data), max_pixels=max_pixels)
    if reason is not None:
        return None, reason
    size = compressed_size(data)
    assert size is not None  # check() passed
    swap, deep = _rgb_order(fmt), size[3] > 8
    buf = np.frombuffer(data, dtype=np.uint8)
    if deep:  # 16-bit PNG: scale it here rather than keep only the high byte
        flags = cv2.IMREAD_UNCHANGED
    elif gray and not swap:
        flags = cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION
    else:
        flags = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    try:
        img = cv2.imdecode(buf, flags)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        return None, CORRUPT_COMPRESSED
    if img.dtype != np.uint8:
        img = to_8bit(img)
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim == 2:
        return (img, None) if gray else (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), None)
    if swap:
        img = img[..., ::-1]
    if gray:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY), None
    return np.ascontiguousarray(img), None


def decode_raw(
    img: Image, *, gray: bool = False, max_pixels: int | None = None
) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR (H, W, 3) or grey (H, W) uint8, None) for a raw Image, or (None, reason)."""
    reason = check(img, max_pixels=max_pixels)
    if reason is not None:
        return None, reason
    bpp, kind, to_bgr, to_gray = _RAW[img.encoding.strip().lower()]
    h, w, row = img.height, img.width, img.width * bpp
    arr = np.frombuffer(img.data, dtype=np.uint8).reshape(h, img.step)[:, :row]
    if kind == "mono16":
        px = np.ascontiguousarray(arr).view(">u2" if img.is_bigendian else "<u2").reshape(h, w)
        g = to_8bit(px.astype(np.uint16))
        return (g, None) if gray else (cv2.cvtColor(g, cv2.COLOR_GRAY2BGR), None)
    arr = np.ascontiguousarray(arr).reshape(h, w, bpp) if bpp > 1 else np.ascontiguousarray(arr)
    if kind == "mono":
        return (arr, None) if gray else (cv2.cvtColor(arr, cv2.COLOR_GRAY2BGR), None)
    if gray:
        assert to_gray is not None
        return cv2.cvtColor(arr, to_gray), None
    return (arr if to_bgr is None else cv2.cvtColor(arr, to_bgr)), None


def decode(
    record: CompressedImage | Image, *, gray: bool = False, max_pixels: int | None = None
) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR or grey uint8 image, None) or (None, drop reason) for either record type.

    `max_pixels` None: no size cap here; the stages cap sizes with check() before a frame reaches
    a worker (stream.image_frames), since their cap is a per-role param.
    """
    if isinstance(record, CompressedImage):
        return decode_compressed(record.data, gray=gray, fmt=record.format, max_pixels=max_pixels)
    return decode_raw(record, gray=gray, max_pixels=max_pixels)
