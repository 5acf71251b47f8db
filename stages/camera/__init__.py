"""A recording's cameras for the two image stages: image records decoded to arrays (`frames`), and
the camera set-up (intrinsics, pose), counted frame stream and chunked parallel work (`stream`).

Modules:
- `frames`: Decode image records (CompressedImage, Image) into BGR or grey uint8 arrays, or a drop
  reason.
- `stream`: What the two image stages share: a recording's camera (intrinsics from CameraInfo or
  params, its pose), a counted frame stream, chunked parallel work.
"""

__all__ = [
    "frames", "stream",
]
