"""The four solving regions: upper/lower x left/right, as soft per-vertex weights with smooth seams.

The paper splits the face in four and solves each on its own FP sub-goal; combining the region
results with these weights gives asymmetric expressions. Weights are products of two smoothsteps
(across the midline and across a line at the height of the nose tip), so they sum to exactly 1 at
every vertex and blend over a seam a few centimetres wide instead of tearing.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..mpeg4.fapu import Fapu

REGION_NAMES = ("upper_left", "upper_right", "lower_left", "lower_right")


def smoothstep(t: np.ndarray) -> np.ndarray:
    """0 below -1, 1 above +1, a C1 cubic between."""
    s = np.clip((np.asarray(t, float) + 1.0) / 2.0, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def midline_x(fp: Mapping[str, np.ndarray]) -> float:
    """x of the face's midline: the mean x of the midline FPs present (0 without any)."""
    mids = [fp[k][0] for k in ("9.3", "8.1", "2.2", "2.1", "9.15") if k in fp]
    return float(np.mean(mids)) if mids else 0.0


def region_weights(positions: np.ndarray, fp: Mapping[str, np.ndarray], fapu: Fapu,
                   seam_x: float = 0.12, seam_y: float = 0.35) -> np.ndarray:
    """(V, 4) float32 region weights for neutral ``positions`` (V, 3), in the order of REGION_NAMES.

    The midline is the mean x of the midline FPs; the upper/lower split is at the nose tip's height.
    Seam half-widths are fractions of ES0 (left/right) and ENS0 (upper/lower).
    """
    x0 = midline_x(fp)
    if "9.3" in fp:
        y0 = float(fp["9.3"][1])
    else:
        y0 = float(np.mean([fp[k][1] for k in ("3.5", "8.1") if k in fp] or [0.0]))
    left = smoothstep((positions[:, 0] - x0) / (seam_x * fapu.ES0))
    upper = smoothstep((positions[:, 1] - y0) / (seam_y * fapu.ENS0))
    w = np.stack([upper * left, upper * (1 - left), (1 - upper) * left, (1 - upper) * (1 - left)], axis=1)
    return w.astype(np.float32)
