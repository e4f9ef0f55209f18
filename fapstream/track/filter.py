"""The One-Euro filter (Casiez, Roussel and Vogel, CHI 2012): a low-pass whose cut-off rises with the signal's
speed, so that a face at rest does not tremble and a fast motion is not smeared.

Per channel, with the frame interval ``dt`` taken from the frames' own times (a variable frame rate is fine):
the speed is the change per second, itself low-passed at ``d_cutoff`` Hz; the cut-off is
``min_cutoff + beta * |speed|``; the value is low-passed at that cut-off (an exponential smoother with
``alpha = 1 / (1 + 1 / (2 pi cutoff dt))``). The lag: about ``1 / (2 pi cutoff)`` seconds, the most at rest
(``min_cutoff`` 3 Hz: 53 ms), falling as the motion speeds up. NaN channels pass through and restart the
channel.
"""

from __future__ import annotations

import math

import numpy as np


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * np.asarray(cutoff) * dt))


class OneEuro:
    """One-Euro filters over the channels of a vector; call with (time in seconds, values) in time order."""

    def __init__(self, min_cutoff: float = 3.0, beta: float = 0.01, d_cutoff: float = 1.0):
        if not (min_cutoff > 0 and beta >= 0 and d_cutoff > 0):
            raise ValueError(f"One-Euro filter: expected min_cutoff > 0, beta >= 0, d_cutoff > 0; got "
                             f"{min_cutoff}, {beta}, {d_cutoff}")
        self.min_cutoff, self.beta, self.d_cutoff = float(min_cutoff), float(beta), float(d_cutoff)
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next value passes unchanged."""
        self._t: float | None = None
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The filtered values at time ``t`` of the raw values ``x``."""
        x = np.asarray(x, float)
        if self._x is None or self._t is None or t <= self._t:
            self._t, self._x, self._dx = t, x.copy(), np.zeros_like(x)
            return x.copy()
        dt = t - self._t
        fresh = ~np.isfinite(self._x)  # a channel that was missing starts again here
        prev = np.where(fresh, x, self._x)
        dx = (x - prev) / dt
        dx = np.where(np.isfinite(dx), dx, 0.0)
        dx_hat = self._dx + _alpha(self.d_cutoff, dt) * (dx - self._dx)
        cutoff = self.min_cutoff + self.beta * np.abs(dx_hat)
        out = prev + _alpha(cutoff, dt) * (x - prev)
        out = np.where(np.isfinite(x), out, np.nan)
        self._t, self._x, self._dx = t, out, np.where(np.isfinite(x), dx_hat, 0.0)
        return out
