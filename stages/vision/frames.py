"""Decode image records (CompressedImage, Image) into BGR uint8 arrays; bad frames give a reason."""

from __future__ import annotations

import cv2
import numpy as np

from stages.io.records import CompressedImage, Image

# reasons a frame is dropped (keys of the stages' metrics "dropped" maps)
CORRUPT_COMPRESSED = "corrupt_compressed_image"
SIZE_MISMATCH = "image_size_mismatch"
UNSUPPORTED_ENCODING = "unsupported_image_encoding"

_CHANNELS = {
    "mono8": 1,
    "8uc1": 1,
    "bgr8": 3,
    "rgb8": 3,
    "8uc3": 3,
    "bgra8": 4,
    "rgba8": 4,
    "8uc4": 4,
}


def decode_compressed(data: bytes, *, gray: bool = False) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR (H, W, 3) or grey (H, W) uint8, None) for JPEG/PNG bytes, or (None, reason)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    if buf.size == 0:
        return None, CORRUPT_COMPRESSED
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        return None, CORRUPT_COMPRESSED
    return img, None


def decode_raw(img: Image) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR uint8 (H, W, 3), None) for an 8-bit sensor_msgs/Image, or (None, reason)."""
    enc = img.encoding.lower()
    ch = _CHANNELS.get(enc)
    if ch is None:
        return None, UNSUPPORTED_ENCODING
    row = img.width * ch
    if img.height <= 0 or img.width <= 0 or img.step < row or len(img.data) < img.step * img.height:
        return None, SIZE_MISMATCH
    arr = np.frombuffer(img.data, dtype=np.uint8, count=img.step * img.height)
    arr = arr.reshape(img.height, img.step)[:, :row].reshape(img.height, img.width, ch)
    if ch == 1:
        return cv2.cvtColor(arr, cv2.COLOR_GRAY2BGR), None
    if enc == "rgb8":
        return cv2.cvtColor(arr, cv2.COLOR_RGB2BGR), None
    if enc == "rgba8":
        return cv2.cvtColor(arr, cv2.COLOR_RGBA2BGR), None
    if ch == 4:
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2BGR), None
    return np.ascontiguousarray(arr), None


def decode(
    record: CompressedImage | Image, *, gray: bool = False
) -> tuple[np.ndarray | None, str | None]:
    """Return (BGR or grey uint8 image, None) or (None, drop reason) for either record type."""
    if isinstance(record, CompressedImage):
        return decode_compressed(record.data, gray=gray)
    img, reason = decode_raw(record)
    if img is None or not gray:
        return img, reason
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), None
