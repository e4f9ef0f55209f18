"""Summaries of .fap files (what ``fapplay info`` prints).

The text form shows what the file says (its name, the reader's warnings) through
:func:`~fapstream.util.text.one_line`: control characters escaped, so a file cannot act on the terminal. A file
that is not a .fap at all (a binary) fails with the reader's one-line error, the text it found cut to
:data:`~fapstream.util.text.SHOWN_CHARS` characters.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import FapFormatError
from ..util.text import SHOWN_CHARS, one_line, shorten
from .fapfile import open_fap
from .faps import FAPS, N_FAPS


@dataclass
class FapInfo:
    """What a .fap file holds, gathered in one streaming pass."""

    path: str
    version: str
    name: str
    fps: float
    frames: int  # frames in the body
    declared_frames: int  # the header's count
    first_frame: int | None
    last_frame: int | None
    faps_used: list[int]  # FAP numbers any frame transmits
    ranges: dict[int, tuple[float, float]]  # FAP number -> (min, max) of transmitted low-level values
    visemes: list[int] = field(default_factory=list)  # viseme_select values seen
    expressions: list[int] = field(default_factory=list)  # expression_select values seen
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        """Seconds the stream spans (first to last frame number, one frame each)."""
        if self.first_frame is None:
            return 0.0
        return (self.last_frame - self.first_frame + 1) / self.fps

    def to_json(self) -> dict:
        """The stable JSON form (keys: version, name, fps, frames, duration_s, faps_used, warnings, ...)."""
        return {
            "path": self.path,
            "version": self.version,
            "name": self.name,
            "fps": self.fps,
            "frames": self.frames,
            "declared_frames": self.declared_frames,
            "first_frame": self.first_frame,
            "last_frame": self.last_frame,
            "duration_s": self.duration_s,
            "faps_used": self.faps_used,
            "fap_names": [FAPS[n - 1].name for n in self.faps_used],
            "ranges": {str(k): [v[0], v[1]] for k, v in sorted(self.ranges.items())},
            "visemes": self.visemes,
            "expressions": self.expressions,
            "warnings": self.warnings,
        }

    def to_text(self) -> str:
        """A human-readable summary."""
        lines = [
            f"file      {one_line(self.path)}",
            f"version   {one_line(self.version)}",
            f"name      {one_line(self.name)}",
            f"fps       {self.fps:g}",
            f"frames    {self.frames} (header says {self.declared_frames}; numbers "
            f"{self.first_frame}..{self.last_frame})",
            f"duration  {self.duration_s:.3f} s",
            f"FAPs used {len(self.faps_used)}: {_ranges_text(self.faps_used)}",
        ]
        for n in self.faps_used:
            f = FAPS[n - 1]
            if n in self.ranges:
                lo, hi = self.ranges[n]
                lines.append(f"  {n:>2} {f.name:<22} {f.unit or '':<5} {lo:>9g} .. {hi:<9g}")
            elif n == 1:
                lines.append(f"   1 viseme                 visemes {self.visemes}")
            elif n == 2:
                lines.append(f"   2 expression             expressions {self.expressions}")
        for w in self.warnings:
            lines.append(f"warning: {one_line(w)}")
        return "\n".join(lines)


def _ranges_text(nums: list[int]) -> str:
    out, i = [], 0
    while i < len(nums):
        j = i
        while j + 1 < len(nums) and nums[j + 1] == nums[j] + 1:
            j += 1
        out.append(str(nums[i]) if i == j else f"{nums[i]}-{nums[j]}")
        i = j + 1
    return ", ".join(out)


def fap_info(path: str | os.PathLike, strict: bool = False) -> FapInfo:
    """Read a .fap file once (streaming) and summarise it."""
    lo = np.full(N_FAPS, np.inf)
    hi = np.full(N_FAPS, -np.inf)
    seen = np.zeros(N_FAPS, bool)
    visemes: set[int] = set()
    expressions: set[int] = set()
    try:
        header, warnings, count, first, last = _read(path, strict, lo, hi, seen, visemes, expressions)
    except FapFormatError as e:  # what a binary file holds, cut: the message stays one readable line
        raise FapFormatError(e.path, e.line, shorten(e.found, SHOWN_CHARS), e.expected) from None
    used = [int(i) + 1 for i in np.flatnonzero(seen)]
    ranges = {n: (float(lo[n - 1]), float(hi[n - 1])) for n in used if n > 2}
    return FapInfo(os.fspath(path), header.version, header.name, header.fps, count, header.nframes, first, last,
                   used, ranges, sorted(visemes), sorted(expressions), warnings)


def _read(path, strict: bool, lo: np.ndarray, hi: np.ndarray, seen: np.ndarray, visemes: set, expressions: set):
    """The streaming pass of :func:`fap_info`: fills the arrays and sets; returns (header, warnings, frames,
    first frame number, last frame number)."""
    first = last = None
    count = 0
    with open_fap(path, strict=strict) as reader:
        for fr in reader:
            count += 1
            first = fr.number if first is None else first
            last = fr.number
            seen |= fr.mask
            v = np.where(fr.mask, fr.values, np.nan)
            np.fmin(lo, v, out=lo)
            np.fmax(hi, v, out=hi)
            if fr.viseme is not None:
                visemes.update((fr.viseme.select1, fr.viseme.select2))
            if fr.expression is not None:
                expressions.update((fr.expression.select1, fr.expression.select2))
        return reader.header, list(reader.warnings), count, first, last
