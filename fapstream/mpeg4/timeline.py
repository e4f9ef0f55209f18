"""Putting a FAP stream on a regular output timeline: gaps filled, frame rate changed.

Frame number n of a stream plays at (n - first) / fps. The output has one frame every 1/fps_out
seconds over the same span. A low-level FAP at an output time between two stream frames is the
linear interpolation of its values there (when both frames transmit it; otherwise the nearer frame
decides, mask included). Visemes and expressions are structured choices, not numbers: they come from
the nearer frame, except that a selection both frames share has its intensity or blend interpolated.
With fps_out equal to the stream's and no gaps, frames pass through unchanged.

Both rates must lie in :data:`~fapstream.mpeg4.fapfile.FPS_RANGE` (0.001..1000) and the output may last
at most :data:`MAX_OUTPUT_SECONDS` (24 hours, the reader's stream limit): at most 86,400,000 output frames.
"""

from __future__ import annotations

import math
from typing import Iterable, Iterator

import numpy as np

from ..errors import ConfigError, FapFormatError
from .fapfile import FPS_RANGE, MAX_STREAM_SECONDS, Expression, FapFrame, Viseme

MAX_OUTPUT_SECONDS = MAX_STREAM_SECONDS


def check_fps(fps: float, what: str = "fps") -> float:
    """``fps`` as a float if finite and within FPS_RANGE, else :class:`ConfigError` naming ``what``."""
    try:
        f = float(fps)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} {fps!r}: expected a frame rate from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g}") from None
    if not (math.isfinite(f) and FPS_RANGE[0] <= f <= FPS_RANGE[1]):
        raise ConfigError(f"{what} {fps!r}: expected a frame rate from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g}")
    return f


def output_frame_count(first: int, last: int, fps_in: float, fps_out: float, source: str | None = None) -> int:
    """Number of output frames covering stream frames first..last (each lasting 1/fps_in); ``source`` names
    the file in errors."""
    fps_in = check_fps(fps_in, "stream fps")
    fps_out = check_fps(fps_out)
    # in frames of the input, exactly: frame numbers are ints of any size and a float span could overflow
    span = last - first + 1
    if span > MAX_OUTPUT_SECONDS * fps_in:
        raise FapFormatError(source, None, f"frames {first}..{last}, {span / fps_in:.6g} s at {fps_in:g} fps",
                             f"a stream of at most {MAX_OUTPUT_SECONDS} s ({MAX_OUTPUT_SECONDS // 3600} hours)")
    duration = span / fps_in
    return max(1, int(math.floor(duration * fps_out + 1e-9)))


def frame_window(n: int, frames) -> tuple[int, int]:
    """(start, end) output frames, end exclusive, of an ``n``-frame output that ``frames`` (START, END; None for
    either end, negatives from the end) selects; ConfigError saying whether the range lies outside the output
    or is empty (END not after START)."""
    if frames is None:
        return 0, n
    start, end = frames
    start = 0 if start is None else int(start)
    end = n if end is None else int(end)
    start += n if start < 0 else 0
    end += n if end < 0 else 0
    shown = f"frames {'' if frames[0] is None else frames[0]}:{'' if frames[1] is None else frames[1]}"
    if not (0 <= start < n and 0 <= end <= n):
        raise ConfigError(f"{shown}: outside the stream's {n} output frames (expected START:END within 0:{n})")
    if start >= end:
        raise ConfigError(f"{shown}: an empty range (output frames {start} up to {end}, end excluded); expected END "
                          f"after START, such as {start}:{start + 1} for frame {start} alone")
    return start, end


def _lerp_high(a, b, s, kind):
    if a is None or b is None:
        return a if s < 0.5 else b
    if kind == "viseme" and (a.select1, a.select2) == (b.select1, b.select2):
        return Viseme(a.select1, a.select2, int(round(a.blend + s * (b.blend - a.blend))), a.definition)
    if kind == "expression" and (a.select1, a.select2) == (b.select1, b.select2):
        return Expression(a.select1, int(round(a.intensity1 + s * (b.intensity1 - a.intensity1))), a.select2,
                          int(round(a.intensity2 + s * (b.intensity2 - a.intensity2))), a.init_face, a.definition)
    return a if s < 0.5 else b


def interpolate(a: FapFrame, b: FapFrame, s: float, number: int) -> FapFrame:
    """The frame a fraction s of the way from a to b (0 <= s <= 1), numbered ``number``."""
    if s <= 0.0:
        return FapFrame(number, a.mask, a.values, a.viseme, a.expression, a.line)
    if s >= 1.0:
        return FapFrame(number, b.mask, b.values, b.viseme, b.expression, b.line)
    both = a.mask & b.mask
    near = a if s < 0.5 else b
    mask = np.where(both, True, near.mask)
    values = np.where(both, a.values + s * (b.values - a.values), near.values)
    values = np.where(mask, values, 0.0)
    return FapFrame(number, mask, values, _lerp_high(a.viseme, b.viseme, s, "viseme"),
                    _lerp_high(a.expression, b.expression, s, "expression"), near.line)


def resample(frames: Iterable[FapFrame], fps_in: float, fps_out: float | None = None) -> Iterator[FapFrame]:
    """Stream frames on a regular timeline at fps_out (default fps_in), numbered from 0; streams lazily."""
    fps_in = check_fps(fps_in, "stream fps")
    fps_out = check_fps(fps_out or fps_in)
    it = iter(frames)
    try:
        prev = next(it)
    except StopIteration:
        return
    first = prev.number
    j = 0  # next output frame
    for cur in it:
        if cur.number - first + 1 > MAX_OUTPUT_SECONDS * fps_in:
            # frames that do not come from the reader (which stops such a stream at its line) are held here
            raise FapFormatError(None, cur.line or None, f"frame number {cur.number}, "
                                 f"{(cur.number - first + 1) / fps_in:.6g} s after frame {first}",
                                 f"a stream of at most {MAX_OUTPUT_SECONDS} s ({MAX_OUTPUT_SECONDS // 3600} hours)")
        t_prev = (prev.number - first) / fps_in
        t_cur = (cur.number - first) / fps_in
        # output frames in [t_prev, t_cur) come from this pair; at the same rate that is prev itself
        while j / fps_out < t_cur - 1e-9:
            s = (j / fps_out - t_prev) / (t_cur - t_prev)
            yield interpolate(prev, cur, max(s, 0.0), j)
            j += 1
        prev = cur
    # the last stream frame holds until the end of its own duration
    end = (prev.number - first + 1) / fps_in
    while j / fps_out < end - 1e-9:
        yield interpolate(prev, prev, 0.0, j)
        j += 1
