"""Decode serialized ROS messages (ROS 2 CDR, ROS 1, JSON) of the known types into records."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable

from stages.io.records import (
    CameraInfo,
    CompressedImage,
    Image,
    JointState,
    Record,
    Text,
    TFMessage,
    Transform,
)

DECODABLE_ENCODINGS = frozenset({"cdr", "ros1", "json"})
# What a decoder raises on a malformed payload (reported per message, never fatal).
DECODE_ERRORS = (ValueError, struct.error, IndexError, OverflowError, RecursionError)
Decoder = Callable[[bytes, int], Record]

_NS = 1_000_000_000


_U32 = {"<": struct.Struct("<I").unpack_from, ">": struct.Struct(">I").unpack_from}
_I32 = {"<": struct.Struct("<i").unpack_from, ">": struct.Struct(">i").unpack_from}


# (cdr, endianness, offset) -> (bytes, strings) of the last string array decoded there
_LAST_STRINGS: dict[tuple[bool, str, int], tuple[bytes, tuple[str, ...]]] = {}


class _Buf:
    """A read cursor over one payload: CDR (aligned, 4-byte encapsulation header) or ROS 1."""

    __slots__ = ("_u32", "cdr", "d", "e", "p")

    def __init__(self, data: bytes, cdr: bool) -> None:
        self.d = data
        self.cdr = cdr
        self.e = "<"
        self.p = 0
        if cdr:
            if len(data) < 4:
                raise ValueError(f"CDR payload of {len(data)} bytes lacks its 4-byte header")
            if data[0] != 0 or data[1] > 1:
                raise ValueError(f"unsupported CDR encapsulation 0x{data[:2].hex()}")
            self.e = "<" if data[1] == 1 else ">"
            self.p = 4
        self._u32 = _U32[self.e]

    def _align(self, n: int) -> None:
        if self.cdr:
            self.p += (4 - self.p) % n  # CDR aligns relative to the byte after the header

    def u32(self) -> int:
        p = self.p
        if self.cdr:
            p += (4 - p) & 3
        (v,) = self._u32(self.d, p)
        self.p = p + 4
        return int(v)

    def i32(self) -> int:
        self._align(4)
        (v,) = _I32[self.e](self.d, self.p)
        self.p += 4
        return int(v)

    def u8(self) -> int:
        v = self.d[self.p]
        self.p += 1
        return v

    def raw(self, n: int) -> bytes:
        end = self.p + n
        if end > len(self.d):
            raise ValueError(f"field of {n} bytes runs past the payload end ({len(self.d)} bytes)")
        out = self.d[self.p : end]
        self.p = end
        return bytes(out)

    def string(self) -> str:
        n = self.u32()
        p = self.p
        end = p + n
        if end > len(self.d):
            raise ValueError(f"string of {n} bytes runs past the payload end ({len(self.d)} bytes)")
        self.p = end
        if self.cdr and n and self.d[end - 1] == 0:
            end -= 1  # CDR strings carry their NUL terminator
        return str(self.d[p:end], "utf-8")

    def strings(self) -> tuple[str, ...]:
        # a stream repeats its string arrays (JointState names in every message): where the
        # bytes at the same offset equal the last array's, so does the array (a fifth of ingest)
        key = (self.cdr, self.e, self.p)
        last = _LAST_STRINGS.get(key)
        if last is not None:
            raw, value = last
            if self.d[self.p : self.p + len(raw)] == raw:
                self.p += len(raw)
                return value
        start = self.p
        value = tuple(self.string() for _ in range(self.u32()))
        if len(_LAST_STRINGS) >= 64:
            _LAST_STRINGS.clear()
        _LAST_STRINGS[key] = (bytes(self.d[start : self.p]), value)
        return value

    def f64s(self, n: int) -> tuple[float, ...]:
        if n == 0:
            return ()
        self._align(8)
        vals = struct.unpack_from(f"{self.e}{n}d", self.d, self.p)
        self.p += 8 * n
        return vals

    def f64_seq(self) -> tuple[float, ...]:
        return self.f64s(self.u32())

    def u8_seq(self) -> bytes:
        return self.raw(self.u32())

    def time(self) -> int:
        sec = self.i32() if self.cdr else self.u32()
        return sec * _NS + self.u32()

    def header(self) -> tuple[int, str]:
        if not self.cdr:
            self.u32()  # ROS 1 header seq
        stamp = self.time()
        return stamp, self.string()


def _check_image_bytes(fmt: str, data: bytes) -> None:
    """Raise ValueError for a JPEG/PNG payload that is visibly cut short."""
    f = fmt.lower()
    if "compresseddepth" in f:
        return
    if "jpeg" in f or "jpg" in f:
        if not data.startswith(b"\xff\xd8\xff"):
            raise ValueError(f"format '{fmt}' but data does not start with a JPEG marker")
        if b"\xff\xd9" not in data[-32:]:
            raise ValueError(f"JPEG of {len(data)} bytes has no end-of-image marker (truncated)")
    elif "png" in f:
        if not data.startswith(b"\x89PNG\r\n\x1a\n"):
            raise ValueError(f"format '{fmt}' but data does not start with a PNG signature")
        if b"IEND" not in data[-16:]:
            raise ValueError(f"PNG of {len(data)} bytes has no IEND chunk (truncated)")


def _compressed_image(b: _Buf, log_time: int) -> CompressedImage:
    stamp, frame_id = b.header()
    fmt = b.string()
    data = b.u8_seq()
    _check_image_bytes(fmt, data)
    return CompressedImage(stamp, log_time, frame_id, fmt, data)


def _image(b: _Buf, log_time: int) -> Image:
    stamp, frame_id = b.header()
    height, width = b.u32(), b.u32()
    encoding = b.string()
    is_bigendian = b.u8()
    step = b.u32()
    data = b.u8_seq()
    if len(data) != step * height:
        raise ValueError(
            f"{width}x{height} {encoding} image with step {step} needs {step * height} bytes, "
            f"has {len(data)}"
        )
    return Image(stamp, log_time, frame_id, height, width, encoding, is_bigendian, step, data)


def _camera_info(b: _Buf, log_time: int) -> CameraInfo:
    stamp, frame_id = b.header()
    height, width = b.u32(), b.u32()
    model = b.string()
    d = b.f64_seq()
    k, r, p = b.f64s(9), b.f64s(9), b.f64s(12)
    return CameraInfo(stamp, log_time, frame_id, height, width, model, d, k, r, p)


def _joint_state(b: _Buf, log_time: int) -> JointState:
    stamp, _frame = b.header()
    name = b.strings()
    position, velocity, effort = b.f64_seq(), b.f64_seq(), b.f64_seq()
    return JointState(stamp, log_time, name, position, velocity, effort)


def _string(b: _Buf, log_time: int) -> Text:
    return Text(log_time, log_time, b.string())


def _tf_message(b: _Buf, log_time: int) -> TFMessage:
    out = []
    for _ in range(b.u32()):
        stamp, parent = b.header()
        child = b.string()
        t = b.f64s(3)
        q = b.f64s(4)
        out.append(Transform(stamp, parent, child, (t[0], t[1], t[2]), (q[0], q[1], q[2], q[3])))
    return TFMessage(log_time, log_time, tuple(out))


_BINARY: dict[str, Callable[[_Buf, int], Record]] = {
    "sensor_msgs/msg/CompressedImage": _compressed_image,
    "sensor_msgs/msg/Image": _image,
    "sensor_msgs/msg/CameraInfo": _camera_info,
    "sensor_msgs/msg/JointState": _joint_state,
    "std_msgs/msg/String": _string,
    "tf2_msgs/msg/TFMessage": _tf_message,
    "tf/msg/tfMessage": _tf_message,  # ROS 1 tf: same layout
}
KNOWN_TYPES = frozenset(_BINARY)


def _json_text(data: bytes, log_time: int) -> Text:
    """Return Text: a {"data": str} object's string, else the JSON text itself."""
    obj = json.loads(data)
    if isinstance(obj, dict) and len(obj) == 1 and isinstance(obj.get("data"), str):
        return Text(log_time, log_time, obj["data"])
    return Text(log_time, log_time, bytes(data).decode("utf-8"))


def decoder_for(encoding: str, msgtype: str) -> Decoder | None:
    """Return a payload -> record decoder for (encoding, ROS 2 type), or None for unknown types."""
    if encoding == "json":
        return _json_text
    fn = _BINARY.get(msgtype)
    if fn is None or encoding not in ("cdr", "ros1"):
        return None
    cdr = encoding == "cdr"

    def decode(data: bytes, log_time: int) -> Record:
        return fn(_Buf(data, cdr), log_time)

    return decode
