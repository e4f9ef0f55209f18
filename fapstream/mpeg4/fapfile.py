"""Reading and writing MPEG-4 ``.fap`` text files.

A file is a header line ``VERSION NAME FPS NFRAMES`` followed by frames, each a mask line (68 flags,
FAP 1..68) and a value line (the frame number, then one value per FAP whose flag is 1: four integers
for FAP 1 viseme, six for FAP 2 expression, one number for every other FAP, in FAPU).

The reader accepts every variant real files use (comments anywhere, versions 2.0-2.2, names with
spaces, CRLF, TABs, a leading UTF-8 byte-order mark, 69-flag masks, the one-field FAP 1 of some writers, float
values, frame numbers from 0 or 1, gaps, masks changing per frame) and streams: frames are parsed one at a time.
Anything non-standard it accepts is reported once in ``FapReader.warnings`` (not logged: callers show them);
``strict=True`` rejects it instead. Every problem raises :class:`~fapstream.errors.FapFormatError` naming file and
line.

Limits (hostile or broken input fails at the offending line instead of exhausting memory or time), in
both tolerant and strict mode:

* a line (header, comment, mask or value line) holds at most :data:`MAX_LINE_CHARS` (65,536) characters;
  it is read in bounded chunks, so a longer line (a sparse multi-GB file, ``/dev/zero``) is never held whole;
* the header frame rate lies in :data:`FPS_RANGE` (0.001..1000 frames per second);
* a frame number exceeds the previous one by at most :data:`MAX_FRAME_GAP` (100,000 frames);
* the stream spans at most :data:`MAX_STREAM_SECONDS` (24 hours) from its first frame number;
* a low-level FAP value lies within +-:data:`MAX_FAP_VALUE` (1e6 FAPU).
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from typing import IO, Iterable, Iterator

import numpy as np

from ..errors import FapFormatError
from .faps import FAPS, N_FAPS

KNOWN_VERSIONS = ("2.0", "2.1", "2.2")
VISEME_RANGE = (0, 14)
EXPRESSION_RANGE = (0, 6)
BLEND_RANGE = (0, 63)
# a 69-flag mask line or a value line of all 68 FAPs is under 1 KB; 64x that is still instant to tokenize
MAX_LINE_CHARS = 65536
# frames per second a header may declare: below 0.001 one frame lasts over 16 minutes, above 1000 no
# animation source samples a face, and either end makes frame times overflow or vanish when resampled
FPS_RANGE = (0.001, 1000.0)
# every missing frame is solved as a held or interpolated frame, so a jump costs work; 100,000 frames
# is over an hour at 25 fps and still bounded work, while typos like 10**8 are caught at their line
MAX_FRAME_GAP = 100_000
# the longest stream (first to last frame number): resampled output stays a bounded number of frames
MAX_STREAM_SECONDS = 24 * 3600
# the standard quantises FAPs to small integers and real files stay within ~1e5 FAPU (head rotations);
# far beyond that the solvers' and the resampling's arithmetic overflows to inf/NaN
MAX_FAP_VALUE = 1e6
# a UTF-8 byte-order mark as the latin-1 reader sees it, and as a text stream holds it
_BOMS = ("\u00ef\u00bb\u00bf", "\ufeff")
_UNIDIRECTIONAL = np.array([f.unit is not None and not f.bidirectional for f in FAPS])


@dataclass(frozen=True)
class FapHeader:
    """The header line of a .fap file."""

    version: str
    name: str
    fps: float
    nframes: int  # as declared; the real count is what the body holds


@dataclass(frozen=True)
class Viseme:
    """FAP 1: ``blend``/63 of viseme ``select1`` plus the rest of ``select2``."""

    select1: int
    select2: int = 0
    blend: int = 63
    definition: int = 0


@dataclass(frozen=True)
class Expression:
    """FAP 2: expression ``select1`` at ``intensity1``/63 superimposed on ``select2`` at ``intensity2``/63."""

    select1: int
    intensity1: int
    select2: int = 0
    intensity2: int = 0
    init_face: int = 0
    definition: int = 0


@dataclass
class FapFrame:
    """One decoded frame. ``values``/``mask`` are indexed by FAP number - 1; values are in FAPU."""

    number: int  # frame number as written in the file
    mask: np.ndarray  # (68,) bool: which FAPs the frame transmits
    values: np.ndarray  # (68,) float64: low-level values (0 where masked off; 0 for FAPs 1-2)
    viseme: Viseme | None = None
    expression: Expression | None = None
    line: int = 0  # 1-based line of the value line in the source, 0 when not read from a file

    @classmethod
    def from_values(cls, number: int, values: dict[int, float], viseme: Viseme | None = None,
                    expression: Expression | None = None) -> "FapFrame":
        """Build a frame from ``{fap_number: value}`` (values in FAPU) and optional high-level records."""
        mask = np.zeros(N_FAPS, bool)
        vals = np.zeros(N_FAPS, np.float64)
        for num, v in values.items():
            if not 3 <= int(num) <= N_FAPS:
                raise ValueError(f"low-level FAP numbers are 3..68, got {num}")
            mask[int(num) - 1] = True
            vals[int(num) - 1] = float(v)
        mask[0] = viseme is not None
        mask[1] = expression is not None
        return cls(int(number), mask, vals, viseme, expression)


@dataclass
class FapStream:
    """A whole .fap file in memory: header, frames and the reader's warnings."""

    header: FapHeader
    frames: list[FapFrame]
    warnings: list[str] = field(default_factory=list)

    @property
    def fps(self) -> float:
        """Frames per second from the header."""
        return self.header.fps


class FapReader:
    """Streaming .fap reader: ``with FapReader(path) as r: for frame in r: ...``."""

    def __init__(self, source: str | os.PathLike | IO[str], strict: bool = False, name: str | None = None):
        self._reset(strict)
        if isinstance(source, (str, os.PathLike)):
            self.path = os.fspath(source)
            try:
                # newline=None folds CRLF/CR; latin-1 never fails, so odd bytes reach the tokenizer
                self._fh: IO[str] = open(self.path, "r", encoding="latin-1", newline=None)
            except OSError as e:
                raise FapFormatError(self.path, None, f"a file that cannot be opened ({e.strerror})",
                                     "a readable .fap file") from None
            self._own = True
        else:
            self.path = name or getattr(source, "name", None) or "<stream>"
            self._fh = source
            self._own = False
        self._lines = _bounded_lines(self._fh)  # one iterator: a generator source must not restart per line
        self.header = self._read_header()

    def _reset(self, strict: bool) -> None:
        """The parsing state before the first line."""
        self.strict = strict
        self.warnings: list[str] = []
        self._warned: set[str] = set()
        self._lineno = 0
        self._frames_read = 0
        self._last_number: int | None = None
        self._first_number: int | None = None
        self._iterating = False

    # -- plumbing ---------------------------------------------------------------------------------
    def __enter__(self) -> "FapReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying file (when the reader opened it)."""
        if self._own and not self._fh.closed:
            self._fh.close()

    def _error(self, found: str, expected: str, line: int | None = None) -> FapFormatError:
        return FapFormatError(self.path, self._lineno if line is None else line, found, expected)

    def _lenient(self, key: str, message: str, line: int | None = None) -> None:
        """Accept a non-standard variant: warn once per kind, or fail in strict mode."""
        line = self._lineno if line is None else line
        if self.strict:
            raise FapFormatError(self.path, line, message, "standard .fap syntax (strict mode)")
        if key not in self._warned:
            self._warned.add(key)
            # collected, not logged: the caller decides how to show them (and a file read twice warns once)
            self.warnings.append(f"{self.path}:{line}: {message}")

    def _next_line(self) -> list[str] | None:
        """Tokens of the next line that is neither blank nor a comment, or None at end of file."""
        for raw in self._lines:
            self._lineno += 1
            if len(raw) > MAX_LINE_CHARS and len(raw.rstrip("\n")) > MAX_LINE_CHARS:
                raise self._error(f"a line longer than {MAX_LINE_CHARS} characters",
                                  f"lines of at most {MAX_LINE_CHARS} characters (a frame's mask or value line "
                                  f"is under 1 KB)")
            if self._lineno == 1 and raw.startswith(_BOMS):
                # Windows editors start UTF-8 files with a byte-order mark; it is not part of the header
                raw = raw[len(next(b for b in _BOMS if raw.startswith(b))):]
                self._lenient("bom", "UTF-8 byte-order mark at the start of the file (ignored)")
            tokens = raw.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            return tokens
        return None

    # -- header -----------------------------------------------------------------------------------
    def _read_header(self) -> FapHeader:
        tok = self._next_line()
        if tok is None:
            raise self._error("an empty file (no header line)", "a header 'VERSION NAME FPS NFRAMES'")
        return self._header(tok)

    def _header(self, tok: list[str]) -> FapHeader:
        if len(tok) >= 68 and all(t in ("0", "1") for t in tok):
            raise self._error("a mask line where the header should be",
                              "a header 'VERSION NAME FPS NFRAMES' before the first frame")
        if len(tok) < 3:
            raise self._error(f"{len(tok)} header field(s) {' '.join(tok)!r}",
                              "a header 'VERSION NAME FPS NFRAMES' (at least version, fps and frame count)")
        version = tok[0]
        try:
            float(version)
        except ValueError:
            raise self._error(f"version {version!r}",
                              "a version number such as 2.1 as the first header field") from None
        if version not in KNOWN_VERSIONS:
            self._lenient("version", f"unknown .fap version {version!r} (read as 2.1)")
        if len(tok) == 3:
            self._lenient("noname", "header without a name field")
        name = " ".join(tok[1:-2])
        fps = _finite(tok[-2])
        if fps is None or not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
            raise self._error(f"frame rate {tok[-2]!r}", f"a frame rate from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} "
                                                         f"frames per second as the second-last header field")
        try:
            nframes = int(tok[-1])
        except ValueError:
            raise self._error(f"frame count {tok[-1]!r}", "a whole number of frames as the last header field") from None
        if nframes < 0:
            raise self._error(f"frame count {nframes}", "a frame count >= 0")
        return FapHeader(version, name, fps, nframes)

    # -- frames -----------------------------------------------------------------------------------
    def __iter__(self) -> Iterator[FapFrame]:
        if self._iterating:
            raise RuntimeError("a FapReader can be iterated once; open the file again to re-read it")
        self._iterating = True
        try:
            while True:
                frame = self._read_frame()
                if frame is None:
                    break
                yield frame
            if self._frames_read != self.header.nframes:
                self._lenient("count", f"header declares {self.header.nframes} frames, the file holds "
                                       f"{self._frames_read}", line=self._lineno)
        finally:
            self.close()

    def _read_frame(self) -> FapFrame | None:
        mask_tok = self._next_line()
        if mask_tok is None:
            return None
        mask_line = self._lineno
        mask = self._parse_mask(mask_tok)
        val_tok = self._next_line()
        if val_tok is None:
            raise self._error("end of file after a mask line (truncated file)",
                              "a value line with the frame number and the masked FAP values", line=mask_line + 1)
        return self._parse_values(mask, val_tok)

    def _parse_mask(self, tok: list[str]) -> np.ndarray:
        n = len(tok)
        if n not in (N_FAPS, N_FAPS + 1):
            raise self._error(f"{n} tokens on the mask line", f"{N_FAPS} mask flags (0 or 1), one per FAP")
        bad = [i for i, t in enumerate(tok) if t not in ("0", "1")]
        if bad:
            i = bad[0]
            raise self._error(f"mask flag {tok[i]!r} for FAP {i + 1}", "mask flags 0 or 1")
        if n == N_FAPS + 1:
            self._lenient("mask69", "69 mask flags (Greta style); the 69th is ignored")
            if tok[-1] == "1":
                self._lenient("mask69on", "69th mask flag set; there is no FAP 69, flag ignored")
        return np.fromiter((t == "1" for t in tok[:N_FAPS]), bool, N_FAPS)

    def _parse_values(self, mask: np.ndarray, tok: list[str]) -> FapFrame:
        line = self._lineno
        n_low = int(mask[2:].sum())
        n_vis = 4 if mask[0] else 0
        n_exp = 6 if mask[1] else 0
        expected = 1 + n_vis + n_exp + n_low
        short_viseme = False
        if len(tok) != expected:
            if mask[0] and len(tok) == expected - 3:
                short_viseme = True
                self._lenient("viseme1", "FAP 1 written as one value (Greta style): read as viseme_select1 "
                                         "with full blend")
            else:
                parts = ["1 frame number"]
                if n_vis:
                    parts.append("4 for FAP 1 viseme")
                if n_exp:
                    parts.append("6 for FAP 2 expression")
                parts.append(f"{n_low} low-level value(s)")
                raise self._error(f"{len(tok)} tokens on the value line",
                                  f"{expected} tokens as its mask says ({' + '.join(parts)})")
        number = self._frame_number(tok[0])
        pos = 1
        viseme = expression = None
        if mask[0]:
            k = 1 if short_viseme else 4
            ints = self._ints(tok[pos:pos + k], pos, "FAP 1 viseme")
            pos += k
            viseme = self._viseme(ints)
        if mask[1]:
            ints = self._ints(tok[pos:pos + 6], pos, "FAP 2 expression")
            pos += 6
            expression = self._expression(ints)
        values = np.zeros(N_FAPS, np.float64)
        low = np.flatnonzero(mask[2:]) + 2
        if low.size:
            values[low] = self._floats(tok[pos:], pos, low)
        self._frames_read += 1
        return FapFrame(number, mask, values, viseme, expression, line)

    def _frame_number(self, text: str) -> int:
        try:
            number = int(text)
        except ValueError:
            f = _finite(text)
            if f is None or f != int(f) or f < 0:
                raise self._error(f"frame number {text!r}",
                                  "a whole frame number >= 0 first on the value line") from None
            number = int(f)
            self._lenient("framefloat", f"frame number written as {text!r}")
        if number < 0:
            raise self._error(f"frame number {number}", "a frame number >= 0")
        last = self._last_number
        if last is None:
            if number > 1:
                self._lenient("start", f"first frame number is {number} (expected 0 or 1)")
            self._first_number = number
        elif number <= last:
            raise self._error(f"frame number {number} after frame {last}", "frame numbers that increase")
        elif number > last + MAX_FRAME_GAP:
            raise self._error(f"frame numbers jumping from {last} to {number}",
                              f"a jump of at most {MAX_FRAME_GAP} frames between consecutive frame numbers")
        elif number > last + 1:
            self._lenient("gap", f"frame numbers jump from {last} to {number}")
        span = number - self._first_number + 1
        # exact int-vs-float comparison: a frame number may be any size Python reads
        if span > MAX_STREAM_SECONDS * self.header.fps:
            raise self._error(f"frame number {number}: the stream would last {span / self.header.fps:.6g} s "
                              f"from frame {self._first_number} at {self.header.fps:g} fps",
                              f"a stream of at most {MAX_STREAM_SECONDS} s ({MAX_STREAM_SECONDS // 3600} hours)")
        self._last_number = number
        return number

    def _ints(self, tok: list[str], pos: int, what: str) -> list[int]:
        out = []
        for j, t in enumerate(tok):
            try:
                out.append(int(t))
            except ValueError:
                f = _finite(t)
                if f is None or f != int(f):
                    raise self._error(f"{t!r} as token {pos + j + 1} ({what})", f"whole numbers for {what}") from None
                out.append(int(f))
        return out

    def _floats(self, tok: list[str], pos: int, faps: np.ndarray) -> np.ndarray:
        try:
            arr = np.array(tok, dtype=np.float64)
        except ValueError:
            arr = None
        if arr is None or not np.isfinite(arr).all():
            for j, t in enumerate(tok):
                if _finite(t) is None:
                    raise self._error(f"{t!r} as the value of FAP {faps[j] + 1} "
                                      f"({FAPS[faps[j]].name}, token {pos + j + 1})",
                                      "a finite number") from None
        big = np.flatnonzero(np.abs(arr) > MAX_FAP_VALUE)
        if big.size:
            j = int(big[0])
            raise self._error(f"{tok[j]!r} as the value of FAP {faps[j] + 1} "
                              f"({FAPS[faps[j]].name}, token {pos + j + 1})",
                              f"a FAP value within +-{MAX_FAP_VALUE:g} FAPU")
        if "float" not in self._warned and any(("." in t or "e" in t or "E" in t) for t in tok):
            self._lenient("float", "non-integer FAP values (the standard text format writes integers)")
        for i in faps[_UNIDIRECTIONAL[faps] & (arr < 0)]:
            self._lenient(f"neg{i}", f"negative value for unidirectional FAP {i + 1} ({FAPS[i].name}); kept as is")
        return arr

    def _clamp(self, value: int, lo: int, hi: int, what: str) -> int:
        if lo <= value <= hi:
            return value
        self._lenient(f"range:{what}", f"{what} {value} outside {lo}..{hi}; clamped")
        return min(max(value, lo), hi)

    def _viseme(self, ints: list[int]) -> Viseme:
        if len(ints) == 1:
            return Viseme(self._clamp(ints[0], *VISEME_RANGE, "viseme_select1"))
        s1, s2, blend, d = ints
        return Viseme(self._clamp(s1, *VISEME_RANGE, "viseme_select1"),
                      self._clamp(s2, *VISEME_RANGE, "viseme_select2"),
                      self._clamp(blend, *BLEND_RANGE, "viseme_blend"), d)

    def _expression(self, ints: list[int]) -> Expression:
        s1, i1, s2, i2, init, d = ints
        return Expression(self._clamp(s1, *EXPRESSION_RANGE, "expression_select1"),
                          self._clamp(i1, *BLEND_RANGE, "expression_intensity1"),
                          self._clamp(s2, *EXPRESSION_RANGE, "expression_select2"),
                          self._clamp(i2, *BLEND_RANGE, "expression_intensity2"), init, d)


class FrameFeed(FapReader):
    """Frames pushed a line at a time, as live senders send them (Greta's FAP messages: a mask line and a value
    line per frame, no header): ``feed(line)`` returns a frame once its value line arrives, else None.

    A header line (``2.1 name fps frames``) is optional and may come at any frame boundary: it sets the frame
    rate and starts the numbering anew (a sender that restarts). A bad line raises :class:`FapFormatError`
    naming it, and the feed goes on expecting a mask line, so one bad frame costs only itself.
    """

    def __init__(self, name: str = "<live>", fps: float = 25.0, strict: bool = False):
        self._reset(strict)
        self.path = name
        self._fh, self._own = None, False
        self.header = FapHeader("2.1", name, float(fps), 0)
        self._mask: np.ndarray | None = None  # the mask line waiting for its value line
        self.headers = 0  # header lines seen: each starts a new stream

    def close(self) -> None:
        """Nothing to close (frames come from the caller)."""

    def feed(self, line: str) -> FapFrame | None:
        """Parse one line; the finished frame, or None (a header, a mask line, a blank or comment line)."""
        self._lineno += 1
        if len(line) > MAX_LINE_CHARS:
            self._mask = None
            raise self._error(f"a line of {len(line)} characters", f"lines of at most {MAX_LINE_CHARS} characters")
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            return None
        if self._mask is None:
            if len(tok) < N_FAPS and not all(t in ("0", "1") for t in tok):  # not even a short mask: a header
                self.header = self._header(tok)
                self._last_number = self._first_number = None
                self.headers += 1
                return None
            self._mask = self._parse_mask(tok)
            return None
        mask, self._mask = self._mask, None  # whatever the value line holds, the next line starts a frame
        return self._parse_values(mask, tok)


def _bounded_lines(fh) -> Iterator[str]:
    """Lines of ``fh``, a line longer than MAX_LINE_CHARS cut after MAX_LINE_CHARS + 1 characters (the reader
    rejects it)."""
    if isinstance(fh, io.IOBase):
        try:
            readable = fh.readable()
        except (OSError, ValueError):
            readable = False
        if readable:
            # readline(n) stops after n characters: one endless line costs n characters, not the file's size
            return iter(lambda: fh.readline(MAX_LINE_CHARS + 1), "")
    # an iterable of lines (a generator, a custom stream) hands over whole lines: checked, not bounded
    return iter(fh)


def _finite(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def open_fap(source: str | os.PathLike | IO[str], strict: bool = False) -> FapReader:
    """Open a .fap file for streaming; the header is read (and checked) at once."""
    return FapReader(source, strict=strict)


def read_fap(source: str | os.PathLike | IO[str], strict: bool = False) -> FapStream:
    """Read a whole .fap file into memory (use :func:`open_fap` to stream long files)."""
    with FapReader(source, strict=strict) as r:
        frames = list(r)
        return FapStream(r.header, frames, list(r.warnings))


def parse_fap(text: str, strict: bool = False, name: str = "<string>") -> FapStream:
    """Read .fap content from a string."""
    with FapReader(io.StringIO(text), strict=strict, name=name) as r:
        frames = list(r)
        return FapStream(r.header, frames, list(r.warnings))


# -- writer ----------------------------------------------------------------------------------------
def _fmt(v: float) -> str:
    """Shortest text that reads back to exactly ``v``: an integer where the value is whole."""
    if v == int(v) and abs(v) < 2**53:
        return str(int(v))
    return repr(float(v))


def format_frame(frame: FapFrame) -> str:
    """The two lines (mask, values) of one frame in standard 2.1 form."""
    mask = np.asarray(frame.mask, bool).copy()
    mask[0] = frame.viseme is not None
    mask[1] = frame.expression is not None
    vals = [str(int(frame.number))]
    if frame.viseme is not None:
        v = frame.viseme
        vals += [str(int(x)) for x in (v.select1, v.select2, v.blend, v.definition)]
    if frame.expression is not None:
        e = frame.expression
        vals += [str(int(x)) for x in (e.select1, e.intensity1, e.select2, e.intensity2, e.init_face, e.definition)]
    for i in np.flatnonzero(mask[2:]) + 2:
        v = float(frame.values[i])
        if not math.isfinite(v):
            raise ValueError(f"frame {frame.number}: FAP {i + 1} value {v} is not finite")
        if abs(v) > MAX_FAP_VALUE:
            # the reader rejects it: a file written here must read back
            raise ValueError(f"frame {frame.number}: FAP {i + 1} value {v:g} is beyond +-{MAX_FAP_VALUE:g} FAPU")
        vals.append(_fmt(v))
    return " ".join("1" if m else "0" for m in mask) + "\n" + " ".join(vals) + "\n"


def write_fap(target: str | os.PathLike | IO[str], frames: Iterable[FapFrame], fps: float,
              name: str = "fapstream", nframes: int | None = None) -> int:
    """Write a standard 2.1 .fap file (68 flags, full FAP 1/2 fields); returns the frame count.

    A path target is written to a temporary file beside it and renamed at the end, so a failure
    leaves nothing at the target. ``nframes`` must be given to stream an iterator of unknown length
    to a file object (the header comes first); for a path it is counted.
    """
    if not (math.isfinite(fps) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise ValueError(f"fps must be a number from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g}, got {fps}")
    name = " ".join(str(name).split()) or "fapstream"
    if isinstance(target, (str, os.PathLike)):
        from ..util.atomic import atomic_path

        frames = list(frames) if nframes is None else frames
        count = len(frames) if nframes is None else nframes
        with atomic_path(target) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
            return _write_body(fh, frames, fps, name, count)
    if nframes is None:
        frames = list(frames)
        nframes = len(frames)
    return _write_body(target, frames, fps, name, nframes)


def _write_body(fh: IO[str], frames: Iterable[FapFrame], fps: float, name: str, nframes: int) -> int:
    fh.write(f"2.1 {name} {_fmt(fps)} {nframes}\n")
    n = 0
    for frame in frames:
        fh.write(format_frame(frame))
        n += 1
    if n != nframes:
        raise ValueError(f"header declared {nframes} frames but {n} were written")
    return n
