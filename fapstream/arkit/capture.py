"""ARKit-52 weight captures: read Live Link Face CSV and named weights (CSV, JSON), write Live Link CSV and JSON.

Formats :func:`read_capture` tells apart by their content:

- **Live Link Face CSV**: the header ``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,...,RightEyeRoll``
  (:data:`LIVELINK_HEADER`: 63 columns, fixed; ``BlendShapeCount`` is 61, the columns after it). A timecode is
  ``HH:MM:SS:FF.mmm`` on a 60 fps base: ``FF`` counts 60ths of a second (00-59) and ``.mmm`` is the thousandths of
  one such frame, not milliseconds (on a real take ``.mmm`` drifts by 0.0005 frame a row and where it wraps from
  ``.000`` to ``.999`` the row advances ``FF`` by one instead of two). Rows come at the capture's own rate: a 30 fps
  take advances 2 frames a row (4 where the phone dropped one). The rate is 1 / the mean row interval over rows
  within 25% of the median interval, snapped to the nearest of :data:`NOMINAL_RATES` within 0.2%.
- **CSV of named weights**: a header of ARKit names in any spelling :mod:`.names` knows, optional ``time``
  (seconds) or ``frame`` columns and Live Link's angle columns; other columns are skipped with a warning.
- **JSON of named weights per frame**: a list of frames, or ``{"fps": .., "frames": [...]}``; a frame is
  ``{name: weight}``, ``{"time": .., "weights": {name: weight}, "head": [..], "eyes": [[..], [..]]}`` (what
  :func:`write_weights_json` writes), or MediaPipe's blendshapes: a list of ``{"categoryName": .., "score": ..}``
  (also ``category_name``; also under ``"categories"``, or the first face of ``"faceBlendshapes"``).

Rates: Live Link's come from its timecodes; a JSON file's ``fps`` is its own; the ``fps`` argument is for files
that carry none; without either a rate comes from the times given, else :data:`DEFAULT_FPS`.

Shapes no frame names are 0 and a warning names them once; names that are no ARKit shape are skipped with a
warning (MediaPipe's ``_neutral`` quietly), except in Live Link CSV, whose header must be exactly its own.
Warnings are collected in :attr:`Capture.warnings` (callers show them). Weights within
:data:`WEIGHT_TOLERANCE` of [0, 1] are clipped to it (Live Link overshoots 1 slightly); further out, NaN or inf,
bad or backward timecodes, wrong field counts or ``BlendShapeCount``: :class:`~fapstream.errors.CaptureError`
naming the file, line and column.

Limits (hostile input fails at its line, never exhausting memory): a CSV line holds at most
:data:`MAX_LINE_BYTES` and is read in bounded pieces; a capture has at most :data:`MAX_FRAMES` frames over at most
:data:`MAX_SECONDS`; a JSON file (parsed whole) is at most :data:`MAX_JSON_BYTES`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from ..errors import CaptureError
from ..util.atomic import atomic_path
from ..util.text import one_line, short_repr, shorten
from .names import ANGLES, ARKIT_NAMES, EYE_ANGLES, HEAD_ANGLES, N_ARKIT, canonical, gather, livelink_name, resolve

LIVELINK_HEADER: tuple[str, ...] = ("Timecode", "BlendShapeCount", *map(livelink_name, ARKIT_NAMES), *ANGLES)
BLENDSHAPE_COUNT = len(LIVELINK_HEADER) - 2  # 61: the shape and angle columns
TIMECODE_FPS = 60  # the timecode's frame base
DEFAULT_FPS = 60.0
NOMINAL_RATES = (23.976, 24.0, 25.0, 29.97, 30.0, 48.0, 50.0, 59.94, 60.0, 120.0)
FPS_RANGE = (0.001, 1000.0)  # as a .fap header's
WEIGHT_TOLERANCE = 0.05  # weights in [-0.05, 1.05] are clipped to [0, 1]; the real take's largest is 1.0034
ANGLE_LIMIT = math.pi + 1e-3  # radians: an angle is in [-pi, pi], with room for rounding
MAX_LINE_BYTES = 65536  # a Live Link row is under 1 KB
MAX_FRAMES = 500_000  # 2.3 hours at 60 fps; the rows' numbers then take at most about 250 MB
MAX_SECONDS = 24 * 3600  # as a .fap stream's longest
MAX_JSON_BYTES = 64 * 1024 * 1024  # about 25,000 frames of 52 named weights; longer takes belong in CSV
_TIMECODE = re.compile(r"(\d\d):(\d\d):(\d\d):(\d\d)\.(\d\d\d)")
_BOM = b"\xef\xbb\xbf"
_TIME_COLUMNS = ("time", "frame")
_ANGLE_NAMES = tuple(a.lower() for a in ANGLES)


@dataclass(frozen=True)
class Capture:
    """ARKit-52 weights over time. ``weights`` (F, 52) float32 in [0, 1], columns :data:`names`; ``times`` (F,)
    seconds from the first frame; ``fps`` the capture's rate; ``head`` (F, 3) yaw, pitch, roll and ``eyes``
    (F, 2, 3) the left and right eye's, in radians, or None; ``timecodes`` the file's own (written back as they
    are) or None. Arrays are read-only copies."""

    names: tuple[str, ...] = field(default=ARKIT_NAMES, init=False)
    weights: np.ndarray
    times: np.ndarray
    fps: float
    head: np.ndarray | None = None
    eyes: np.ndarray | None = None
    timecodes: tuple[str, ...] | None = None
    source: str | None = None
    warnings: tuple[str, ...] = ()

    def __post_init__(self):
        for name, value in _checked(self).items():
            object.__setattr__(self, name, value)

    @property
    def frames(self) -> int:
        """The number of frames."""
        return len(self.times)


def _checked(cap: Capture) -> dict[str, Any]:
    """The capture's fields as they are stored (read-only arrays), or CaptureError naming the field."""
    def fail(name: str, found: str, expected: str) -> CaptureError:
        return CaptureError(cap.source, None, found, expected, field=name)

    def array(name, value, shape, dtype):
        if value is None and name in ("head", "eyes"):
            return None
        try:
            a = np.array(value, dtype=dtype)
        except (TypeError, ValueError):
            raise fail(name, short_repr(value), "an array of numbers") from None
        if a.shape != shape:
            want = "(" + ", ".join("F" if i == 0 else str(n) for i, n in enumerate(shape)) + ")"
            raise fail(name, f"shape {a.shape}", f"an array of shape {want}, F = {shape[0]} frames")
        if not np.all(np.isfinite(a)):
            raise fail(name, "NaN or inf", "finite numbers")
        a.flags.writeable = False
        return a

    try:
        times = np.asarray(cap.times, dtype=np.float64)
    except (TypeError, ValueError):
        raise fail("times", short_repr(cap.times), "an array of seconds") from None
    n = times.shape[0] if times.ndim == 1 else -1
    if n < 1:
        raise fail("times", f"shape {times.shape}", "an array of shape (F,) with at least one frame")
    out = {"times": array("times", times, (n,), np.float64)}
    if out["times"][0] != 0 or np.any(np.diff(out["times"]) <= 0) or out["times"][-1] > MAX_SECONDS:
        raise fail("times", short_repr(out["times"][:4].tolist()),
                   f"seconds from 0, increasing, at most {MAX_SECONDS} s")
    out["weights"] = array("weights", cap.weights, (n, N_ARKIT), np.float32)
    if out["weights"].min() < 0 or out["weights"].max() > 1:
        raise fail("weights", f"values in [{out['weights'].min():g}, {out['weights'].max():g}]", "weights in [0, 1]")
    out["head"] = array("head", cap.head, (n, 3), np.float64)
    out["eyes"] = array("eyes", cap.eyes, (n, 2, 3), np.float64)
    for name in ("head", "eyes"):
        if out[name] is not None and np.abs(out[name]).max() > ANGLE_LIMIT:
            raise fail(name, f"{np.abs(out[name]).max():g}", "radians within [-pi, pi]")
    fps = cap.fps
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.number)) \
            or not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise fail("fps", short_repr(fps), f"frames per second within {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g}")
    out["fps"] = float(fps)
    if cap.timecodes is not None:
        codes = tuple(cap.timecodes) if isinstance(cap.timecodes, (list, tuple)) else ()
        if len(codes) != n or not all(isinstance(c, str) and parse_timecode(c) is not None for c in codes):
            raise fail("timecodes", short_repr(cap.timecodes), f"{n} timecodes HH:MM:SS:FF.mmm, one a frame")
        out["timecodes"] = codes
    if cap.source is not None:
        out["source"] = os.fspath(cap.source)
    out["warnings"] = tuple(cap.warnings)
    return out


# -- timecodes and rates --------------------------------------------------------------------------------------


def parse_timecode(text: str) -> float | None:
    """Seconds since midnight of a timecode ``HH:MM:SS:FF.mmm`` (``FF`` 60ths of a second, ``.mmm`` thousandths of
    one), or None when it is not one."""
    m = _TIMECODE.fullmatch(text)
    if m is None:
        return None
    hh, mm, ss, ff, sub = map(int, m.groups())
    if hh > 23 or mm > 59 or ss > 59 or ff >= TIMECODE_FPS:
        return None
    return (hh * 60 + mm) * 60 + ss + (ff + sub / 1000) / TIMECODE_FPS


def format_timecode(seconds: float) -> str:
    """The timecode of ``seconds`` (from 00:00:00:00.000) in Live Link's style, to a thousandth of a frame."""
    sub = round(seconds * TIMECODE_FPS * 1000)
    frames, sub = divmod(sub, 1000)
    rest, ff = divmod(frames, TIMECODE_FPS)
    rest, ss = divmod(rest, 60)
    hh, mm = divmod(rest, 60)
    hh %= 24  # past midnight, as a clock's timecode (the reader counts the day on)
    return f"{hh:02d}:{mm:02d}:{ss:02d}:{ff:02d}.{sub:03d}"


def capture_rate(times: np.ndarray) -> float | None:
    """Frames per second of frames at ``times``: 1 / the mean interval over intervals within 25% of the median (a
    dropped frame's does not count), snapped to the nearest of :data:`NOMINAL_RATES` within 0.2%. None for one
    frame."""
    steps = np.diff(np.asarray(times, dtype=np.float64))
    if steps.size == 0:
        return None
    median = float(np.median(steps))
    rate = 1.0 / float(steps[np.abs(steps - median) <= 0.25 * median].mean())
    nominal = min(NOMINAL_RATES, key=lambda r: abs(r - rate))
    return nominal if abs(nominal - rate) <= 0.002 * nominal else rate


# -- reading ----------------------------------------------------------------------------------------------------


def read_capture(path: str | os.PathLike, fps: float | None = None) -> Capture:
    """The capture in a Live Link Face CSV, a CSV of named weights or a JSON of named weights per frame (see the
    module's text); ``fps`` is the rate of a file that carries none. Errors: one-line CaptureError."""
    path = os.fspath(path)
    shown = one_line(path)
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float))
                            or not FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise CaptureError(shown, None, short_repr(fps), f"a rate within {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g} fps",
                           field="fps")
    try:
        fh = open(path, "rb")
    except OSError as e:
        raise CaptureError(shown, None, f"a file that cannot be opened ({e.strerror or e})",
                           "a readable capture file") from None
    with fh:
        try:
            start = fh.peek(64)[:64].removeprefix(_BOM).lstrip()
        except OSError as e:
            raise CaptureError(shown, None, f"a file that cannot be read ({e.strerror or e})",
                               "a readable capture file") from None
        if start[:1] in (b"{", b"["):
            return _JsonReader(shown, fps).read(fh)
        return _read_csv(shown, _lines(shown, fh), fps)


def _lines(path: str, fh) -> Iterator[tuple[int, list[str]]]:
    """(line number, comma-separated fields) of the file's lines that are not blank, each read in bounded pieces."""
    for lineno, raw in enumerate(iter(lambda: fh.readline(MAX_LINE_BYTES + 1), b""), start=1):
        if len(raw) > MAX_LINE_BYTES and len(raw.rstrip(b"\r\n")) > MAX_LINE_BYTES:
            raise CaptureError(path, lineno, f"a line longer than {MAX_LINE_BYTES} bytes",
                               f"lines of at most {MAX_LINE_BYTES} bytes (a Live Link row is under 1 KB)")
        if lineno == 1:
            raw = raw.removeprefix(_BOM)
        try:
            text = raw.decode("utf-8").rstrip("\r\n")
        except UnicodeDecodeError as e:
            raise CaptureError(path, lineno, f"byte 0x{raw[e.start]:02x} at column {e.start + 1}",
                               "UTF-8 text") from None
        if text.strip():
            yield lineno, [f.strip() for f in text.split(",")]


class _Rows:
    """Rows of numbers read one at a time into a growing array, at most MAX_FRAMES of them."""

    def __init__(self, path: str, width: int):
        self.path, self.n = path, 0
        self.data = np.zeros((256, width))

    def add(self, lineno: int, values: np.ndarray) -> None:
        if self.n == MAX_FRAMES:
            raise CaptureError(self.path, lineno, f"more than {MAX_FRAMES} frames",
                               f"a capture of at most {MAX_FRAMES} frames")
        if self.n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n] = values
        self.n += 1

    def array(self) -> np.ndarray:
        return self.data[: self.n]


def _numbers(path: str, lineno: int, cells: list[str], columns: list[int], header: list[str]) -> np.ndarray:
    """The cells at ``columns`` as finite floats, or CaptureError naming the first bad cell's column."""
    picked = [cells[c] for c in columns]
    try:
        values = np.array(picked, dtype=np.float64)
    except ValueError:
        values = np.array([_number_or_nan(c) for c in picked])
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        c = columns[bad[0]]
        raise CaptureError(path, lineno, short_repr(cells[c]), "a finite number", field=_column(c, header))
    return values


def _number_or_nan(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _column(c: int, header: list[str]) -> str:
    return f"column {c + 1} ({shorten(header[c], 40)})"


def _check_ranges(path: str, lineno: int, values: np.ndarray, columns: list[int], header: list[str],
                  weight: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Weights (where ``weight``) clipped to [0, 1] after checking they are within the tolerance; angles (where
    ``angle``) checked; other columns as they are."""
    far = np.where(weight, (values < -WEIGHT_TOLERANCE) | (values > 1 + WEIGHT_TOLERANCE),
                   angle & (np.abs(values) > ANGLE_LIMIT))
    if far.any():
        k = int(np.flatnonzero(far)[0])
        expected = (f"a weight within [0, 1] (up to {WEIGHT_TOLERANCE:g} beyond it is clipped)" if weight[k]
                    else "an angle in radians within [-pi, pi]")
        raise CaptureError(path, lineno, f"{values[k]:g}", expected, field=_column(columns[k], header))
    return np.where(weight, np.clip(values, 0.0, 1.0), values)


def _read_csv(path: str, lines: Iterator[tuple[int, list[str]]], fps: float | None) -> Capture:
    first = next(lines, None)
    if first is None:
        raise CaptureError(path, 1, "an empty file", "a header line of column names")
    lineno, header = first
    if header[0].lower() == "timecode":
        return _read_livelink(path, lineno, header, lines, fps)
    return _read_named_csv(path, lineno, header, lines, fps)


def _check_livelink_header(path: str, lineno: int, header: list[str]) -> None:
    for c, (found, want) in enumerate(zip(header, LIVELINK_HEADER, strict=False)):
        if found != want:
            raise CaptureError(path, lineno, short_repr(found), f"Live Link's column {want!r}", field=f"column {c + 1}")
    if len(header) < len(LIVELINK_HEADER):
        missing = LIVELINK_HEADER[len(header)]
        raise CaptureError(path, lineno, f"{len(header)} columns, without {missing!r}",
                           f"Live Link's {len(LIVELINK_HEADER)} columns", field=f"column {len(header) + 1}")
    if len(header) > len(LIVELINK_HEADER):
        raise CaptureError(path, lineno, f"an extra column {shorten(header[len(LIVELINK_HEADER)])!r}",
                           f"Live Link's {len(LIVELINK_HEADER)} columns ending with {LIVELINK_HEADER[-1]!r}",
                           field=f"column {len(LIVELINK_HEADER) + 1}")


def _read_livelink(path, header_line, header, lines, fps) -> Capture:
    _check_livelink_header(path, header_line, header)
    columns = list(range(2, len(header)))
    weight = np.arange(len(columns)) < N_ARKIT
    angle = ~weight
    rows, codes, clock = _Rows(path, len(columns)), [], _Clock(path)
    for lineno, cells in lines:
        _field_count(path, lineno, cells, len(header), "the header's")
        clock.add(lineno, cells[0], field=_column(0, header))
        if cells[1] != str(BLENDSHAPE_COUNT):
            raise CaptureError(path, lineno, short_repr(cells[1]), f"BlendShapeCount {BLENDSHAPE_COUNT}",
                               field=_column(1, header))
        values = _numbers(path, lineno, cells, columns, header)
        rows.add(lineno, _check_ranges(path, lineno, values, columns, header, weight, angle))
        codes.append(cells[0])
    if rows.n == 0:
        raise CaptureError(path, header_line + 1, "no rows after the header", "at least one frame")
    data, times = rows.array(), clock.times()
    return Capture(weights=data[:, :N_ARKIT], times=times, fps=capture_rate(times) or fps or DEFAULT_FPS,
                   head=data[:, N_ARKIT:N_ARKIT + 3], eyes=data[:, N_ARKIT + 3:].reshape(-1, 2, 3),
                   timecodes=tuple(codes), source=path)


def _field_count(path: str, lineno: int, cells: list[str], n: int, whose: str) -> None:
    if len(cells) != n:
        raise CaptureError(path, lineno, f"{len(cells)} fields", f"{n} fields, as {whose} columns")


class _Clock:
    """Frame times from timecodes, each after the one before (a step back of over 12 hours passes midnight)."""

    def __init__(self, path: str):
        self.path, self.seconds, self.last, self.day = path, [], None, 0.0

    def add(self, lineno: int, code: str, field: str) -> None:
        t = parse_timecode(code)
        if t is None:
            raise CaptureError(self.path, lineno, short_repr(code),
                               "a timecode HH:MM:SS:FF.mmm (FF 00-59 on a 60 fps base, .mmm thousandths of a frame)",
                               field=field)
        t += self.day
        if self.last is not None and t <= self.last[0]:
            if t < self.last[0] - MAX_SECONDS / 2:
                self.day += MAX_SECONDS
                t += MAX_SECONDS
            else:
                raise CaptureError(self.path, lineno, short_repr(code),
                                   f"a timecode after the previous row's {self.last[1]}", field=field)
        if self.seconds and t - self.seconds[0] > MAX_SECONDS:
            raise CaptureError(self.path, lineno, short_repr(code),
                               f"a capture of at most {MAX_SECONDS // 3600} hours", field=field)
        self.seconds.append(t)
        self.last = (t, code)

    def times(self) -> np.ndarray:
        t = np.array(self.seconds)
        return t - t[0]


def _listing(names, limit: int = 8) -> str:
    shown = ", ".join(shorten(n, 40) for n in list(names)[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _name_warnings(path: str, unknown, missing, what: str) -> list[str]:
    out = []
    if unknown:
        out.append(f"{path}: {what} that are no ARKit shape, skipped: {_listing(unknown)}")
    if missing:
        out.append(f"{path}: ARKit shapes the file does not give, set to 0: {', '.join(missing)}")
    return out


def _read_named_csv(path, header_line, header, lines, fps) -> Capture:
    header = [h.strip('"') for h in header]
    lower = [h.lower() for h in header]
    special: dict[str, int] = {}  # time, frame and angle columns by lower-case name
    for c, name in enumerate(lower):
        if name in _TIME_COLUMNS or name in _ANGLE_NAMES:
            if name in special:
                raise CaptureError(path, header_line, f"{header[c]!r} a second time", "each column once",
                                   field=_column(c, header))
            special[name] = c
    if "time" in special and "frame" in special:
        raise CaptureError(path, header_line, "both a 'time' and a 'frame' column", "one of them")
    shape_cols = [c for c in range(len(header)) if c not in special.values()]
    try:
        columns = resolve([header[c] for c in shape_cols])
    except ValueError as e:
        raise CaptureError(path, header_line, one_line(e, 200), "each ARKit shape named once") from None
    kept = [p for p, c in enumerate(shape_cols) if canonical(header[c]) is not None]
    used = [shape_cols[p] for p in kept] + list(special.values())
    kinds = np.array([0] * len(kept) + [1 if lower[c] in _ANGLE_NAMES else 2 for c in special.values()])
    order = used.index(special["time"] if "time" in special else special["frame"]) if (
        "time" in special or "frame" in special) else None
    rows = _Rows(path, len(used))
    for lineno, cells in lines:
        _field_count(path, lineno, cells, len(header), "the header's")
        values = _check_ranges(path, lineno, _numbers(path, lineno, cells, used, header), used, header,
                               kinds == 0, kinds == 1)
        if order is not None and rows.n and values[order] <= rows.data[rows.n - 1, order]:
            raise CaptureError(path, lineno, f"{values[order]:g}", "a value above the previous row's",
                               field=_column(used[order], header))
        rows.add(lineno, values)
    if rows.n == 0:
        raise CaptureError(path, header_line + 1, "no rows after the header", "at least one frame")
    data = rows.array()
    by_position = np.zeros((rows.n, len(shape_cols)))
    by_position[:, kept] = data[:, : len(kept)]
    column = {name: data[:, len(kept) + k] for k, name in enumerate(special)}
    times, rate = _times(path, column.get("time"), column.get("frame"), rows.n, fps)
    head, eyes, missing_angles = _angle_arrays({a: column.get(a.lower()) for a in ANGLES}, rows.n)
    warnings = _name_warnings(path, columns.unknown, columns.missing + missing_angles, "columns")
    return Capture(weights=gather(by_position, columns), times=times, fps=rate, head=head, eyes=eyes, source=path,
                   warnings=tuple(warnings))


def _times(path: str, time, frame, n: int, fps: float | None) -> tuple[np.ndarray, float]:
    """Times from 0 and the rate, from a time column (seconds), a frame column (at ``fps``) or the row count."""
    if frame is not None:
        if np.any(frame != np.round(frame)):
            raise CaptureError(path, None, "frame numbers that are not whole", "whole frame numbers",
                               field="column 'frame'")
        rate = fps or DEFAULT_FPS
        times = (frame - frame[0]) / rate
    elif time is not None:
        times = time - time[0]
        rate = fps or capture_rate(times) or DEFAULT_FPS
    else:
        rate = fps or DEFAULT_FPS
        times = np.arange(n) / rate
    if times[-1] > MAX_SECONDS:
        raise CaptureError(path, None, f"{times[-1]:g} s", f"a capture of at most {MAX_SECONDS // 3600} hours")
    return times, rate


def _angle_arrays(angles: dict, n: int) -> tuple[np.ndarray | None, np.ndarray | None, tuple[str, ...]]:
    """(head, eyes, missing angle names): a group any of whose angles is given is an array, missing ones 0."""
    out, missing = [], []
    for group in (HEAD_ANGLES, EYE_ANGLES):
        if all(angles.get(a) is None for a in group):
            out.append(None)
            continue
        missing += [a for a in group if angles.get(a) is None]
        out.append(np.stack([angles[a] if angles.get(a) is not None else np.zeros(n) for a in group], axis=1))
    head, eyes = out
    return head, None if eyes is None else eyes.reshape(n, 2, 3), tuple(missing)


class _JsonReader:
    """Named weights per frame from a JSON file (the formats in the module's text)."""

    def __init__(self, path: str, fps: float | None):
        self.path, self.fps = path, fps
        self.resolved: dict[tuple, Any] = {}  # frames mostly share their names: resolved once per set
        self.unknown: dict[str, None] = {}
        self.named = np.zeros(N_ARKIT, dtype=bool)

    def fail(self, where: str, found: str, expected: str) -> CaptureError:
        return CaptureError(self.path, None, found, expected, field=where)

    def read(self, fh) -> Capture:
        data = self._load(fh)
        file_fps = None
        if isinstance(data, dict) and "frames" in data:
            frames, file_fps = data["frames"], data.get("fps")
            if file_fps is not None and (isinstance(file_fps, bool) or not isinstance(file_fps, (int, float))
                                         or not FPS_RANGE[0] <= file_fps <= FPS_RANGE[1]):
                raise self.fail("fps", short_repr(file_fps), f"frames per second within {FPS_RANGE[0]:g}.."
                                f"{FPS_RANGE[1]:g}")
        else:
            frames = data
        if not isinstance(frames, list) or not frames:
            raise self.fail("frames", short_repr(frames), "a list of at least one frame")
        if len(frames) > MAX_FRAMES:
            raise self.fail("frames", f"{len(frames)} frames", f"at most {MAX_FRAMES}")
        parsed = [self._frame(i, item) for i, item in enumerate(frames)]
        weights = np.array([p[0] for p in parsed])
        extra = {key: self._all_or_none(parsed, k, key) for k, key in ((1, "time"), (2, "timecode"),
                                                                         (3, "head"), (4, "eyes"))}
        times, rate = self._times(extra["time"], extra["timecode"], len(frames), file_fps)
        missing = [n for n, given in zip(ARKIT_NAMES, self.named, strict=True) if not given]
        return Capture(weights=weights, times=times, fps=rate, head=extra["head"], eyes=extra["eyes"],
                       timecodes=None if extra["timecode"] is None else tuple(extra["timecode"]), source=self.path,
                       warnings=tuple(_name_warnings(self.path, list(self.unknown), missing, "names")))

    def _load(self, fh):
        raw = fh.read(MAX_JSON_BYTES + 1)
        if len(raw) > MAX_JSON_BYTES:
            raise CaptureError(self.path, raw.count(b"\n") + 1, "a larger file",
                               f"a JSON capture of at most {MAX_JSON_BYTES // 2 ** 20} MiB (longer takes: CSV)")
        try:
            text = raw.removeprefix(_BOM).decode("utf-8")
        except UnicodeDecodeError as e:
            raise CaptureError(self.path, raw.count(b"\n", 0, e.start) + 1, f"byte 0x{raw[e.start]:02x}",
                               "UTF-8 text") from None
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            raise CaptureError(self.path, e.lineno, f"{one_line(e.msg, 80)} at column {e.colno}", "JSON") from None
        except RecursionError:
            raise CaptureError(self.path, None, "nesting deeper than can be read", "JSON of a few levels") from None
        except ValueError as e:  # an integer of more digits than Python converts
            raise CaptureError(self.path, None, one_line(e, 80), "JSON numbers of usual size") from None

    def _frame(self, i: int, item) -> tuple:
        """(52 weights, time, timecode, head, eyes) of frame ``i``."""
        where = f"frames[{i}]"
        time = code = head = eyes = None
        if isinstance(item, dict) and "faceBlendshapes" in item:
            faces = item["faceBlendshapes"]
            if not isinstance(faces, list) or not faces:
                raise self.fail(f"{where}.faceBlendshapes", short_repr(faces), "a list of at least one face")
            item, where = faces[0], f"{where}.faceBlendshapes[0]"
        if isinstance(item, dict) and "categories" in item:
            item, where = item["categories"], f"{where}.categories"
        if isinstance(item, list):
            named = self._categories(where, item)
        elif isinstance(item, dict):
            named = dict(item)
            time, code = named.pop("time", None), named.pop("timecode", None)
            head, eyes = named.pop("head", None), named.pop("eyes", None)
            if "weights" in named:
                named, where = named.pop("weights"), f"{where}.weights"
                if not isinstance(named, dict):
                    raise self.fail(where, short_repr(named), "an object of {name: weight}")
        else:
            raise self.fail(where, short_repr(item), "a frame: an object of {name: weight} or a list of categories")
        return (self._weights(where, named), self._time(f"frames[{i}].time", time),
                self._code(f"frames[{i}].timecode", code), self._angles(f"frames[{i}].head", head, (3,)),
                self._angles(f"frames[{i}].eyes", eyes, (2, 3)))

    def _categories(self, where: str, items: list) -> dict:
        named = {}
        for k, cat in enumerate(items):
            name = cat.get("categoryName", cat.get("category_name")) if isinstance(cat, dict) else None
            if not isinstance(name, str) or "score" not in cat:
                raise self.fail(f"{where}[{k}]", short_repr(cat), 'a category {"categoryName": .., "score": ..}')
            if name in named:
                raise self.fail(f"{where}[{k}]", f"{shorten(name)!r} a second time", "each name once")
            named[name] = cat["score"]
        return named

    def _weights(self, where: str, named: dict) -> np.ndarray:
        names = tuple(named)
        if names not in self.resolved:
            try:
                columns = resolve(names)
            except ValueError as e:
                raise self.fail(where, one_line(e, 200), "each ARKit shape named once") from None
            self.resolved[names] = columns, [p for p, n in enumerate(names) if canonical(n) is not None]
            self.unknown.update(dict.fromkeys(columns.unknown))
            self.named |= np.array([bool(s) for s in columns.sources])
        columns, used = self.resolved[names]
        values = np.zeros(len(names))
        for p in used:
            name = names[p]
            v = named[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.fail(f"{where}.{shorten(name, 40)}", short_repr(v), "a finite number")
            if not -WEIGHT_TOLERANCE <= v <= 1 + WEIGHT_TOLERANCE:
                raise self.fail(f"{where}.{shorten(name, 40)}", f"{v:g}",
                                f"a weight within [0, 1] (up to {WEIGHT_TOLERANCE:g} beyond it is clipped)")
            values[p] = v
        return np.clip(gather(values[None], columns)[0], 0.0, 1.0)

    def _time(self, where: str, t):
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t)):
            raise self.fail(where, short_repr(t), "a time in seconds")
        return t

    def _code(self, where: str, code):
        if code is not None and (not isinstance(code, str) or parse_timecode(code) is None):
            raise self.fail(where, short_repr(code), "a timecode HH:MM:SS:FF.mmm")
        return code

    def _angles(self, where: str, value, shape: tuple):
        if value is None:
            return None
        try:
            a = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != shape or not np.all(np.isfinite(a)) or np.abs(a).max() > ANGLE_LIMIT:
            raise self.fail(where, short_repr(value), f"{'x'.join(map(str, shape))} angles in radians within "
                            "[-pi, pi] (yaw, pitch, roll)")
        return a

    def _all_or_none(self, parsed: list, k: int, key: str):
        given = [p[k] is not None for p in parsed]
        if any(given) and not all(given):
            first = given.index(not given[0])
            raise self.fail(f"frames[{first}]", f"no {key!r}" if given[0] else f"a {key!r}",
                            f"a {key!r} in every frame or in none, as frames[0]")
        return [p[k] for p in parsed] if given[0] else None

    def _times(self, time, codes, n: int, file_fps) -> tuple[np.ndarray, float]:
        if time is not None:
            t = np.array(time, dtype=np.float64)
        elif codes is not None:
            clock = _Clock(self.path)
            for i, code in enumerate(codes):
                clock.add(None, code, field=f"frames[{i}].timecode")
            t = clock.times()
        else:
            t = np.arange(n) / (file_fps or self.fps or DEFAULT_FPS)
        steps = np.flatnonzero(np.diff(t) <= 0)
        if steps.size:
            raise self.fail(f"frames[{steps[0] + 1}].time", f"{t[steps[0] + 1]:g}", "a time after the previous frame's")
        t = t - t[0]
        if t[-1] > MAX_SECONDS:
            raise self.fail("frames", f"{t[-1]:g} s", f"a capture of at most {MAX_SECONDS // 3600} hours")
        return t, file_fps or self.fps or capture_rate(t) or DEFAULT_FPS


# -- writing ----------------------------------------------------------------------------------------------------


def write_livelink_csv(path: str | os.PathLike, capture: Capture) -> None:
    """Write Live Link Face CSV: its 63 columns in its order, the capture's timecodes (else timecodes of its times
    from 00:00:00:00.000 on the 60 fps base), BlendShapeCount 61, 10 decimals; angles 0 where the capture has none.
    Atomic: on any failure nothing is written."""
    cap = _writable(capture)
    n = cap.frames
    codes = cap.timecodes or tuple(format_timecode(t) for t in cap.times)
    if cap.timecodes is None and len(set(codes)) != n:
        raise CaptureError(one_line(os.fspath(path)), None, "frames closer than 1/60000 s",
                           "frames a thousandth of a 60 fps frame apart, as timecodes resolve", field="times")
    head = cap.head if cap.head is not None else np.zeros((n, 3))
    eyes = cap.eyes.reshape(n, 6) if cap.eyes is not None else np.zeros((n, 6))
    values = np.hstack([cap.weights.astype(np.float64), head, eyes])
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(LIVELINK_HEADER) + "\n")
        for code, row in zip(codes, values, strict=True):
            fh.write(f"{code},{BLENDSHAPE_COUNT}," + ",".join(f"{v:.10f}" for v in row) + "\n")


def write_weights_json(path: str | os.PathLike, capture: Capture) -> None:
    """Write ``{"fps", "names", "frames": [{"time", "weights": {name: weight}, "head", "eyes", "timecode"}]}``, one
    frame a line (head, eyes and timecode where the capture has them). Atomic, and read back by
    :func:`read_capture`."""
    cap = _writable(capture)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(f'{{"fps": {json.dumps(cap.fps)}, "names": {json.dumps(list(cap.names))},\n "frames": [\n')
        for i in range(cap.frames):
            frame: dict[str, Any] = {"time": float(cap.times[i]),
                                     "weights": {n: round(float(w), 10) for n, w in zip(cap.names, cap.weights[i],
                                                                                         strict=True)}}
            if cap.head is not None:
                frame["head"] = [round(float(v), 10) for v in cap.head[i]]
            if cap.eyes is not None:
                frame["eyes"] = [[round(float(v), 10) for v in eye] for eye in cap.eyes[i]]
            if cap.timecodes is not None:
                frame["timecode"] = cap.timecodes[i]
            fh.write(json.dumps(frame, allow_nan=False) + (",\n" if i < cap.frames - 1 else "\n"))
        fh.write("]}\n")


def _writable(capture: Capture) -> Capture:
    """The capture made again from its fields, so checked again (they may have been replaced since it was made)."""
    if not isinstance(capture, Capture):
        raise CaptureError(None, None, type(capture).__name__, "a Capture")
    return dataclasses.replace(capture)
