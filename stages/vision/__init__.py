"""Detectors on arrays (`face`, `marker`, `board`), image decoding (`frames`) and the recording to
frames bridge the two image stages share (`stream`).

Modules:
- `board`: Grid and ChArUco boards on the glove: params, geometry checks, detection and planar PnP.
- `face`: Face landmarks (MediaPipe FaceMesh V2), BlazeFace re-detection, head pose by PnP.
- `frames`: Decode image records (CompressedImage, Image) into BGR or grey uint8 arrays, or a drop
  reason.
- `marker`: ArUco marker detection with sub-pixel corners and square-marker PnP, on images only.
- `stream`: What the two image stages share: intrinsics, a counted frame stream, chunked parallel
  work.
"""

__all__ = [
    "board", "face", "frames", "marker", "stream",
]
