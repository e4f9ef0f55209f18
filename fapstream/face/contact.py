"""Contact rules a frame's FP targets must obey on any face, whatever the stream asks.

A stream made on another face (or an exaggerated bilabial press) can ask for the inner lower lip's midpoint
(FP 2.3) to end above the inner upper lip's (FP 2.2): on this face the lips would pass through each other.
Lips meet instead: both targets move to touch, halfway between what was asked.
"""

from __future__ import annotations

import numpy as np

INNER_LIPS = ("2.2", "2.3")  # inner upper and inner lower lip midpoints (FDP)
LIP_MARGIN = 0.03  # in MNS0: how far apart a deep crossing leaves the midpoints (0.6 mm on the head)


def meet_lips(fp_ids, fp_neutral: np.ndarray, disp: np.ndarray, mask: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """``disp`` (P, 3) with crossing inner-lip targets moved to meet (a copy when changed, else ``disp``):
    where both midpoints' vertical targets are set and the lower would end above the upper, both go to touch
    (up to ``margin`` apart) about the height halfway between the two asked heights."""
    ids = list(fp_ids)
    if not all(p in ids for p in INNER_LIPS):
        return disp
    up, lo = (ids.index(p) for p in INNER_LIPS)
    if not (mask[up, 1] and mask[lo, 1]):
        return disp
    y_up = fp_neutral[up, 1] + disp[up, 1]
    y_lo = fp_neutral[lo, 1] + disp[lo, 1]
    asked = y_up - y_lo
    if asked >= 0.0:
        return disp  # apart or just touching: lips may press as hard as the stream likes
    # crossing: the lips touch instead, up to ``margin`` (model units) apart the deeper the crossing asked, so a
    # blend landing near rather than on the targets still keeps them from crossing; continuous at contact
    deep = min(-asked / margin, 1.0) if margin > 0 else 0.0
    gap = margin * deep * deep * (3.0 - 2.0 * deep)
    out = disp.copy()
    mid = 0.5 * (y_up + y_lo)
    out[up, 1] = mid + 0.5 * gap - fp_neutral[up, 1]
    out[lo, 1] = mid - 0.5 * gap - fp_neutral[lo, 1]
    return out
