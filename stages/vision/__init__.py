"""Detectors and PnP on arrays only (`face`, `marker`, `board`) and lens models (`lens`); they know
nothing of recordings.

Modules:
- `board`: Grid and ChArUco boards on the glove: params, geometry checks, detection and planar PnP.
- `face`: Face landmarks (MediaPipe FaceMesh V2), BlazeFace re-detection, head pose by PnP.
- `lens`: Lens models on arrays: OpenCV pinhole coefficients or an equidistant fisheye, and PnP
  input.
- `marker`: ArUco marker detection with sub-pixel corners and square-marker PnP, on images only.
"""

__all__ = [
    "board", "face", "lens", "marker",
]
