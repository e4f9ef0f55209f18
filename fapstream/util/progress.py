"""Progress reporting: a one-line bar on interactive terminals, nothing in pipes and CI."""

from __future__ import annotations

import os
import sys
import time


class Progress:
    """Callable ``progress(phase, done, total)`` that draws ``phase done/total  fps  ETA`` on a TTY."""

    def __init__(self, stream=None, enabled: bool | None = None, interval: float = 0.1):
        self.stream = stream or sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)()) and not os.environ.get("CI")
        self.enabled = enabled
        self.interval = interval
        self._phase = None
        self._t0 = 0.0
        self._last = 0.0
        self._shown = False

    def __call__(self, phase: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if phase != self._phase:
            self.finish()
            self._phase, self._t0 = phase, now
        if done < total and now - self._last < self.interval:
            return
        self._last = now
        rate = done / (now - self._t0) if now > self._t0 else 0.0
        eta = (total - done) / rate if rate > 0 else 0.0
        width = 28
        fill = int(width * done / total) if total else width
        line = (f"\r{phase:<6} [{'#' * fill}{'.' * (width - fill)}] {done}/{total} frames "
                f"{rate:6.1f} frames/s  ETA {eta:5.1f} s ")
        self.stream.write(line)
        self.stream.flush()
        self._shown = True
        if done >= total:
            self.finish()

    def finish(self) -> None:
        """End the current bar's line."""
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
            self._phase = None
