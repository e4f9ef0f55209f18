"""Greta's FAP messages: the text its players take from the ActiveMQ topic ``greta.FAP``, read and written.

Greta (isir/greta, ``auxiliary/ActiveMQ/.../semaine/FAPSender.java`` and ``AnimationParametersFrame.java``) sends
JMS TextMessages whose body holds frames as its ``.fap`` writer does, without a header: per frame a line of 0/1
mask flags over FAPs 1-69 (its table has a FAP 69 past the standard's 68), then a line with the frame number and
one whole number per flagged FAP -- FAP 1 (viseme) and FAP 2 (expression) as one number each, where the
standard's text format has four and six. Frame numbers are on Greta's clock (milliseconds since Greta started, at
``GRETA_FPS``), so they do not start at 0. Its messages carry the string properties ``PROPERTIES`` names.

- :func:`parse_message`: one message's frames, every form above accepted (68 or 69 flags, FAP 1/2 as one number or
  as the standard's fields, an optional ``.fap`` header line setting the frame rate); a message is read whole
  before any of it plays, so a bad frame refuses the whole message (one error naming it), never half of it;
- :func:`format_message`: frames in Greta's form (68 flags, whole numbers, FAP 1 and 2 as their dominant viseme
  and expression), after the leading line break Greta's own sender writes;
- :func:`greta_numbers`: a stream's frame numbers on Greta's 25 fps clock (frames that land on a number already
  sent are dropped);
- :class:`GretaClock`: frames at their time on Greta's clock (frame N at N / fps seconds, the offset taken from
  the first frame), where the default plays each burst from its arrival.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from ..errors import FapFormatError
from ..mpeg4.fapfile import MAX_FAP_VALUE, FapFrame, FrameFeed
from ..mpeg4.faps import N_FAPS
from ..util.text import one_line

GRETA_FPS = 25.0  # Greta's frame rate (greta.core.util.Constants.FRAME_PER_SECOND)
GRETA_FLAGS = N_FAPS + 1  # mask flags Greta writes: FAPs 1-69
# what Greta's FAPSender puts on every message (content-id: the request and the time); source names the sender
PROPERTIES = {"datatype": "FAP", "content-type": "utterance", "event": "single"}
DATATYPE = "FAP"  # a message whose datatype property is another is not FAP frames
MAX_AHEAD = 60.0  # seconds ahead of now a frame may be due on Greta's clock before the clock is taken again
MAX_LATE = 2.0  # seconds behind: later than that, the clock is taken again (Greta restarted, or stalled)
EXPECTED = ("Greta's FAP text: per frame a line of 68 mask flags (0 or 1) over FAPs 1-68, then a line with the "
            "frame number and the flagged FAPs' values")


@dataclass(frozen=True)
class Played:
    """A frame of a message, at the stream rate then in force; ``restart``: a header line before it began a
    stream."""

    frame: FapFrame
    fps: float
    restart: bool = False


def _is_mask(tok: list[str]) -> bool:
    """A mask line as FrameFeed tells it from a header: 68 tokens or more, or only 0s and 1s."""
    return len(tok) >= N_FAPS or all(t in ("0", "1") for t in tok)


def _is_header(tok: list[str]) -> bool:
    """A ``.fap`` header line: a version number first and at least version, rate and count."""
    try:
        float(tok[0])
    except ValueError:
        return False
    return len(tok) >= 3


def _values_line(mask: list[str], tok: list[str]) -> str:
    """The value line in the standard's form for FrameFeed: FAP 1 and 2 as one number each (Greta's) widened to
    the standard's fields, a FAP 69 value dropped. Tokens that fit no form go through unchanged, for FrameFeed to
    report what its mask expects."""
    flags = [t == "1" for t in mask]
    if len(flags) == GRETA_FLAGS and flags[N_FAPS]:
        tok = tok[:-1]  # FAP 69: Greta's own, not an MPEG-4 FAP
    n_low = sum(flags[2:N_FAPS])
    for n1 in ((4, 1) if flags[0] else (0,)):
        for n2 in ((6, 1) if flags[1] else (0,)):
            if len(tok) != 1 + n1 + n2 + n_low:
                continue
            head, pos = [tok[0]], 1
            if n1:
                head += tok[pos:pos + 4] if n1 == 4 else [tok[pos], "0", "63", "0"]  # viseme N, fully
                pos += n1
            if n2:
                head += tok[pos:pos + 6] if n2 == 6 else [tok[pos], "63", "0", "0", "0", "0"]  # expression N, fully
                pos += n2
            return " ".join(head + tok[pos:])
    return " ".join(tok)


def parse_message(text: str, name: str, fps: float = GRETA_FPS) -> list[Played]:
    """The frames of one message body (``name`` names it in errors: its destination and message id), at ``fps``
    unless a header line in it says otherwise. Raises FapFormatError naming the line and what was wrong; nothing of
    a bad message is returned."""
    feed = FrameFeed(name=name, fps=fps)
    out: list[Played] = []
    held: list[str] | None = None  # the mask line waiting for its value line
    restart = False
    lineno = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        tok = line.split()
        if tok and not tok[0].startswith("#"):
            if held is not None:
                line, held = _values_line(held, tok), None
            elif _is_mask(tok):
                held = tok
                if len(tok) == GRETA_FLAGS:
                    line = " ".join(tok[:N_FAPS])
            elif not _is_header(tok):
                raise FapFormatError(name, lineno, repr(one_line(line, 60)), EXPECTED)
        headers = feed.headers
        frame = feed.feed(line)
        restart = restart or feed.headers != headers
        if frame is not None:
            out.append(Played(frame, feed.header.fps, restart))
            restart = False
    if held is not None:
        raise FapFormatError(name, lineno, "a mask line with no value line after it (the message ends)",
                             "a value line after every mask line")
    if not out:
        raise FapFormatError(name, None, "no frames (an empty message)" if not lineno else "no frames", EXPECTED)
    return out


def format_message(frames: list[FapFrame]) -> str:
    """Frames as Greta writes a message body (a line break, then two lines a frame)."""
    return "\n" + "".join(format_frame(f) for f in frames)


def format_frame(frame: FapFrame) -> str:
    """One frame in Greta's form: 68 flags; the frame number and one whole number per flagged FAP (FAP 1: the
    viseme with the larger share, FAP 2: the expression with the larger intensity)."""
    mask = [bool(m) for m in frame.mask[:N_FAPS]]
    mask[0], mask[1] = frame.viseme is not None, frame.expression is not None
    vals = [str(int(frame.number))]
    if frame.viseme is not None:
        v = frame.viseme
        vals.append(str(int(v.select1 if v.blend >= 32 or v.select2 == 0 else v.select2)))
    if frame.expression is not None:
        e = frame.expression
        vals.append(str(int(e.select1 if e.intensity1 >= e.intensity2 else e.select2)))
    for i in range(2, N_FAPS):
        if mask[i]:
            v = float(frame.values[i])
            if not math.isfinite(v) or abs(v) > MAX_FAP_VALUE:
                raise ValueError(f"frame {frame.number}: FAP {i + 1} value {v:g} is not a finite number within "
                                 f"+-{MAX_FAP_VALUE:g} FAPU")
            vals.append(str(int(math.floor(v + 0.5))))  # Greta reads whole numbers (Integer.parseInt)
    return " ".join("1" if m else "0" for m in mask) + "\n" + " ".join(vals) + "\n"


def greta_numbers(first: int, fps: float):
    """A function mapping a stream's frame number (a stream at ``fps`` starting at frame ``first``) to its number
    on Greta's clock, or None for a frame that lands on the number of the one before (a stream above 25 fps)."""
    last = None

    def number(n: int) -> int | None:
        nonlocal last
        g = int(first + math.floor((n - first) * GRETA_FPS / fps + 0.5))
        if last is not None and g <= last:
            return None
        last = g
        return g

    return number


class GretaClock:
    """When frames are due on Greta's clock: frame N at ``t0 + (N - N0) / fps``, (t0, N0) the first frame's arrival
    and number, kept across messages and pauses; taken again when a frame would be due more than ``MAX_AHEAD``
    seconds ahead or more than ``MAX_LATE`` behind (Greta restarted, or the numbers jumped), or the rate changes."""

    def __init__(self):
        self._t0: float | None = None
        self._n0 = 0
        self._fps = GRETA_FPS
        self.anchors = 0  # times the clock was taken

    def due(self, number: int, fps: float, now: float | None = None) -> float:
        """The perf_counter time frame ``number`` of a ``fps`` stream is due."""
        now = time.perf_counter() if now is None else now
        if self._t0 is not None and fps == self._fps:
            due = self._t0 + (number - self._n0) / fps
            if now - MAX_LATE <= due <= now + MAX_AHEAD:
                return due
        self._t0, self._n0, self._fps = now, number, fps
        self.anchors += 1
        return now
