"""Timed phones -> an MPEG-4 FAP stream: FAP 1 visemes and the low-level jaw and lip FAPs.

**Timing.** Frame i is at ``t_i = i / fps`` seconds *of the audio*: frame 0 is audio time 0, and the
phones' ``start``/``end`` (seconds from the audio's start) are used as they are, so a stream and its
audio line up with no offset (``fapplay speech.fap --audio speech.wav``). The frames cover the audio
and ``end_pad`` seconds after the last phone: :func:`frame_count` = ``ceil((last end + end_pad) * fps)``.
Padding is only ever added at the end. ``start_pad`` shifts nothing: it is how long the face takes to
leave rest at the very start. The face is neutral at frame 0 and reaches the model's values
``start_pad`` seconds in (a smoothstep ease), which only matters when speech starts within that time
(a leading silence eases in by itself). At the end the face eases from the model's value at the last
phone's end to exact rest at the last frame (when ``end_pad`` leaves a frame after the speech).

**What a frame holds.** The low-level FAPs of :data:`~fapstream.speech.coarticulation.FAP_NUMBERS`
(jaw, inner and outer lip contours, lip protrusion) from the coarticulation model, rounded to whole
FAPU as the standard text format writes them, transmitted on every frame (0 at rest). FAP 1, with
``visemes=True``: ``viseme_select1``/``viseme_select2`` are the visemes of the two segments with the
largest dominance at the frame (mean share over the mouth-opening parameters), ``viseme_blend`` =
63 x share1 / (share1 + share2), rounded; pauses are viseme 0; during the ease in and out the leading
viseme is blended with neutral by the ease. FAP 1 says which visemes, not how strongly:
``intensity`` scales the low-level FAPs only.

**Both in one frame.** A frame carries FAP 1 and the low-level FAPs: players that read only visemes
(Xface-style morph targets) get the visemes, players that read low-level FAPs get the articulation.
fapstream's player shows a frame that moves the jaw or lips with low-level FAPs by those and not by
its viseme (``fapstream.solvers.base``), since adding both would articulate twice (the /a/ of "papa"
would drop the jaw by 1590 FAPU instead of the 560 asked for). ``visemes=False`` leaves FAP 1 out.
"""

from __future__ import annotations

import math
import os
from typing import IO, Iterable, Sequence

import numpy as np

from ..mpeg4.fapfile import FPS_RANGE, FapFrame, Viseme, write_fap
from ..mpeg4.faps import N_FAPS
from . import coarticulation as co
from .timing import Phone

MAX_PAD = 60.0  # s: start_pad / end_pad beyond a minute are a mistake, not padding


def _check(phones: Sequence[Phone], fps, start_pad, end_pad) -> None:
    """ValueError naming the argument that is out of range."""
    def number(v) -> bool:
        """True for a finite int or float (not a bool)."""
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    if not (number(fps) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise ValueError(f"fps must be a number from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g}, got {fps!r}")
    for name, v in (("start_pad", start_pad), ("end_pad", end_pad)):
        if not (number(v) and 0.0 <= v <= MAX_PAD):
            raise ValueError(f"{name} must be 0..{MAX_PAD:g} seconds, got {v!r}")
    for p in phones:
        if not isinstance(p, Phone):
            raise ValueError(f"expected fapstream.speech.timing.Phone objects, got {type(p).__name__}")


def frame_count(phones: Sequence[Phone], fps: float = 25.0, end_pad: float = 0.3) -> int:
    """Frames a stream of these phones has: ceil((last end + end_pad) * fps), at least 1."""
    last = max((p.end for p in phones), default=0.0)
    # a hair below the product: (2.0 + 0.3) * 25 = 57.49999... or 57.50000001 must not decide a frame
    return max(1, math.ceil((last + end_pad) * fps - 1e-9))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """(T,) 0 -> 1 with zero slope at both ends for x in [0, 1] (clipped outside)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def envelope(times: np.ndarray, last_end: float, t_last: float, start_pad: float) -> np.ndarray:
    """(T,) gain 0..1 at ``times`` (T,) s: in over [0, start_pad], out from ``last_end`` to the last frame
    ``t_last``."""
    g = np.ones_like(np.asarray(times, np.float64))
    if start_pad > 0:
        g *= _smoothstep(times / start_pad)
    if t_last > last_end:
        g *= 1.0 - _smoothstep((times - last_end) / (t_last - last_end))
    return g


def phones_to_frames(phones: Iterable[Phone], fps: float = 25.0, intensity: float = 1.0, start_pad: float = 0.2,
                     end_pad: float = 0.3, visemes: bool = True) -> list[FapFrame]:
    """FAP frames numbered from 0 (frame i at audio time i / fps) for timed phones; see the module doc."""
    phones = list(phones)
    _check(phones, fps, start_pad, end_pad)
    intensity = co.check_intensity(intensity)
    n = frame_count(phones, fps, end_pad)
    times = np.arange(n) / float(fps)
    last_end = max((p.end for p in phones), default=0.0)
    art = co.articulate(phones, times, intensity, end_time=last_end + end_pad)
    gain = envelope(times, last_end, float(times[-1]), start_pad)
    values = np.round(art.fap_values() * gain[:, None]) + 0.0  # (n, F) whole FAPU; + 0.0 turns -0 into 0
    cols = np.array(co.FAP_NUMBERS) - 1
    mask = np.zeros(N_FAPS, bool)
    mask[cols] = True
    mask[0] = bool(visemes)
    frames = []
    for i in range(n):
        vals = np.zeros(N_FAPS)
        vals[cols] = values[i]
        frames.append(FapFrame(i, mask.copy(), vals, _viseme(art, i, float(gain[i])) if visemes else None))
    return frames


def _viseme(art: co.Articulation, i: int, gain: float) -> Viseme:
    """FAP 1 of frame i: the two most dominant segments' visemes and their blend (faded to neutral by ``gain``)."""
    k1, k2 = int(art.first[i]), int(art.second[i])
    v1 = art.segments[k1].viseme if k1 >= 0 else 0
    v2 = art.segments[k2].viseme if k2 >= 0 else 0
    if gain <= 0.0 or v1 == 0 and (v2 == 0 or gain < 1.0):
        return Viseme(0, 0, 63, 0)
    if gain < 1.0:
        # easing in or out of rest: the leading viseme against neutral, as the low-level FAPs fade
        return Viseme(v1, 0, int(round(63.0 * gain)), 0)
    s1, s2 = art.share[i]
    return Viseme(v1, v2, 63 if s2 <= 0 else int(round(63.0 * s1 / (s1 + s2))), 0)


def write_phones_fap(path: str | os.PathLike | IO[str], phones: Iterable[Phone], fps: float = 25.0,
                     intensity: float = 1.0, start_pad: float = 0.2, end_pad: float = 0.3, visemes: bool = True,
                     name: str = "speech") -> int:
    """Write :func:`phones_to_frames` as a standard 2.1 .fap file (a path is written atomically); the frame count."""
    frames = phones_to_frames(phones, fps, intensity, start_pad, end_pad, visemes)
    return write_fap(path, frames, fps, name=name)
