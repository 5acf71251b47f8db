"""Alpha compositing of rendered patches (premultiplied BGRA) over BGR frames."""

from __future__ import annotations

import cv2
import numpy as np


def over(roi: np.ndarray, bgra: np.ndarray) -> None:
    """Composite premultiplied BGRA uint8 over the BGR roi in place: roi * (1 - a) + bgr.

    roi and bgra have the same height and width; roi may be a view into a frame.
    """
    keep = cv2.bitwise_not(cv2.extractChannel(bgra, 3))  # 255 - alpha
    under = cv2.multiply(roi, cv2.merge([keep, keep, keep]), scale=1.0 / 255.0)
    cv2.add(under, cv2.cvtColor(bgra, cv2.COLOR_BGRA2BGR), dst=roi)  # contiguous colour: fast
