"""The reach_predictions table's label and prediction columns, and the seeds drawn per member.

Torch-free, so scoring a reach model from its predictions (stages.models.reach_eval) does not
import the training code.
"""

from __future__ import annotations

import zlib

LABEL = ["label_x", "label_y", "label_z"]
PRED = ["pred_x", "pred_y", "pred_z"]


def stable_seed(*parts: object) -> int:
    """Return a 31-bit seed from the given parts (same parts, same seed, on every machine)."""
    return zlib.crc32("/".join(map(str, parts)).encode()) & 0x7FFFFFFF
