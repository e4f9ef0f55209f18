"""Frame-regression checks: render chosen frames of a .fap stream and compare them with golden PNGs.

A golden folder holds ``frame_NNNN.png`` (NNNN = the output frame number, after ``fps`` resampling,
counted from the stream's first frame even when the options set a ``frames`` window) and
``golden.json``, which records the options, bank, input and library versions the goldens were made
with, so a check run with other options can say which ones changed. ``fapplay check`` and
:func:`fapstream.testing.check_fap_frames` are thin layers over :func:`check_frames`.

Only the chosen frames are rendered. The stream is still solved from the start of the output range
up to the last chosen frame, because the GA warm-starts each frame from the one before: the frames
come out pixel-identical to the same frames of ``fapplay FILE -o f_%04d.png`` with the same options.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError, FapstreamError
from ..imagecmp import (
    DEFAULT_TOLERANCE,
    Tolerance,
    as_rgb,
    compare_images,
    default_failure_dir,
    difference_image,
    load_png,
)
from ..util.atomic import temporary_run_folder
from ..util.jsonio import file_sha256, write_json
from ..util.text import one_line
from .options import PIXEL_OPTIONS, PlayOptions
from .prepare import prepare, stream_range
from .provenance import gl_platform, versions

log = logging.getLogger(__name__)

GOLDEN_JSON = "golden.json"
GOLDEN_FORMAT = 1
DEFAULT_FRAME_COUNT = 3
_FRAME_FILE = re.compile(r"^frame_(\d+)\.png$")


def save_golden_png(image, path) -> None:
    """Write an (H, W, 3) uint8 image as a golden PNG (atomically, most compressed), creating its folder."""
    from ..render.writers import save_png as write_png

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_png(as_rgb(image), path, compress_level=9)


def load_golden(path: Path):
    """A golden PNG's pixels; FapstreamError naming the file when it is not a readable picture."""
    try:
        return load_png(path)
    except (OSError, ValueError, SyntaxError) as e:  # UnidentifiedImageError is an OSError; bad chunks raise others
        raise FapstreamError(f"{path}: not a readable golden PNG ({one_line(e, 120)}); re-create it "
                             f"with the update option") from None


def frame_file(frame: int) -> str:
    """The golden file name of an output frame: 10 -> ``frame_0010.png``."""
    return f"frame_{int(frame):04d}.png"


def parse_frame_list(value) -> list[int]:
    """``"0,10,20"``, ``"0:8"`` (every frame of the range, END exclusive), an int or a list -> sorted frame numbers."""
    try:
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            out = [int(value)]
        elif isinstance(value, str):
            out = []
            for part in value.replace(" ", "").split(","):
                a, sep, b = part.partition(":")
                out += list(range(int(a), int(b))) if sep else [int(part)]
        else:
            out = [int(x) for x in value if not isinstance(x, bool)]
            if len(out) != len(value):
                raise ValueError
    except (TypeError, ValueError):
        raise ConfigError(f"frames: expected frame numbers such as 0,10,20 or a range 0:8, got {value!r}") from None
    if not out or min(out) < 0:
        raise ConfigError(f"frames: expected frame numbers >= 0, got {value!r}")
    return sorted(set(out))


def parse_tolerance_text(value):
    """A :class:`~fapstream.testing.Tolerance` from ``"pixel=8,fraction=0.002,mean=1"``, a mapping, an int or a
    Tolerance."""
    from .config import parse_tolerance

    if value is None:
        return DEFAULT_TOLERANCE
    if isinstance(value, Tolerance):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return Tolerance(pixel=int(value))
    return replace(DEFAULT_TOLERANCE, **parse_tolerance(value))


def default_frames(start: int, end: int, count: int = DEFAULT_FRAME_COUNT) -> list[int]:
    """``count`` frames spread over output frames start..end-1 (first, middle, last for 3)."""
    return sorted(set(int(round(x)) for x in np.linspace(start, end - 1, count)))


def pixel_options(opts: PlayOptions, bank_label: str | None = None) -> dict:
    """The options that decide the pixels, as JSON values (what ``golden.json`` records); ``bank_label`` names a
    bank given in memory."""
    out = opts.record(lambda o: o.pixels)
    if bank_label is not None:
        out["bank"] = bank_label
    return out


@dataclass
class RenderedFrames:
    """Frames rendered by :func:`render_frames`, with what they were made from."""

    images: dict  # output frame number -> (H, W, 3) uint8
    output_range: tuple[int, int]  # the options' output frame range (start, end), end exclusive
    bank: dict  # name, entries, vertices
    fap: str
    bank_label: str = ""  # the bank spec, or "(in memory) NAME" for a bank given as an object


def output_range(fap_path: str, opts: PlayOptions) -> tuple[int, int, object]:
    """(start, end, FapInfo) of the output frames ``opts`` select from a .fap (end exclusive)."""
    return stream_range(os.fspath(fap_path), opts)


def render_frames(fap_path: str | os.PathLike, frames, options: PlayOptions | None = None, bank=None) -> RenderedFrames:
    """Render only the given output frames of a .fap with the player's solve and renderer settings."""
    from ..render.renderer import Renderer

    opts = replace(options or PlayOptions(), video=True)
    prepared = prepare(fap_path, opts, bank=bank, render=True)
    start, end = prepared.start, prepared.end
    wanted = parse_frame_list(frames)
    outside = [f for f in wanted if not start <= f < end]
    if outside:
        raise ConfigError(f"frames: {', '.join(map(str, outside))} outside the output frames {start}-{end - 1} "
                          f"of {prepared.fap}")
    images = {}
    with temporary_run_folder("check") as tmp:
        # solved up to the last wanted frame: the GA warm-starts each frame from the one before
        source = prepared.source(prepared.solve(tmp, stop=wanted[-1] + 1))
        b = prepared.bank
        with Renderer(b.faces, b.neutral, b.face_part, b.part_names, prepared.settings, prepared.framing) as r:
            for f in wanted:
                images[f] = r.render(source.positions(f - start))
        source.close()  # the record memory map goes before its folder
    return RenderedFrames(images, (start, end), prepared.bank_record(), prepared.fap, prepared.bank_label)


@dataclass
class FrameCheck:
    """One frame of a check: its status (pass, FAIL, missing, updated), the comparison and the images written."""

    frame: int
    status: str
    golden: str
    comparison: object | None = None  # fapstream.imagecmp.ImageComparison
    failure_images: tuple[str, ...] = ()  # actual, expected, diff (on failure)

    @property
    def passed(self) -> bool:
        """True for a frame that matched (or was just written with update)."""
        return self.status in ("pass", "updated")

    def line(self) -> str:
        """The report line of this frame."""
        head = f"frame {self.frame:4d}: {self.status:<7s}"
        if self.status == "updated":
            return f"{head} wrote {self.golden}"
        if self.status == "missing":
            return (f"{head} no golden {self.golden} (create it with the update option); "
                    f"the render is {self.failure_images[0]}")
        text = f"{head} {self.comparison.describe()}"
        if self.failure_images:
            stem = self.failure_images[0][: -len("-actual.png")]
            text += f"; see {stem}-{{actual,expected,diff}}.png"
        return text

    def to_json(self) -> dict:
        """JSON form for summaries."""
        c = self.comparison
        return {"frame": self.frame, "status": self.status, "golden": self.golden,
                "max_abs_diff": None if c is None else c.max_abs_diff,
                "mean_abs_diff": None if c is None else round(c.mean_abs_diff, 4),
                "fraction_over": None if c is None else c.fraction_over,
                "failure_images": list(self.failure_images)}


@dataclass
class CheckResult:
    """The outcome of :func:`check_frames`: per-frame results, notes on changed options, and where images went."""

    fap: str
    golden_dir: str
    frames: list[FrameCheck]
    notes: list[str] = field(default_factory=list)
    updated: bool = False
    failure_dir: str | None = None
    tolerance: object = None
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        """True when every frame matched its golden (or the goldens were updated)."""
        return all(f.passed for f in self.frames)

    def __bool__(self) -> bool:
        return self.passed

    @property
    def failed_frames(self) -> list[int]:
        """Frame numbers that did not match (or have no golden)."""
        return [f.frame for f in self.frames if not f.passed]

    def report(self) -> str:
        """One line per frame, then a line per note."""
        return "\n".join([f.line() for f in self.frames] + [f"note: {n}" for n in self.notes])

    def summary(self) -> str:
        """One line: what was checked and the outcome."""
        n = len(self.frames)
        if self.updated:
            return f"wrote {n} golden frame(s) to {self.golden_dir}"
        if self.passed:
            return f"{n} frame(s) match the goldens in {self.golden_dir}"
        bad = self.failed_frames
        return (f"{len(bad)} of {n} frame(s) differ from the goldens in {self.golden_dir} "
                f"(frames {', '.join(map(str, bad))}; images in {self.failure_dir})")

    def to_json(self) -> dict:
        """JSON form (the batch summary's ``golden`` entry)."""
        return {"status": "updated" if self.updated else "pass" if self.passed else "fail",
                "golden_dir": self.golden_dir, "frames": [f.frame for f in self.frames],
                "failed_frames": self.failed_frames, "failure_dir": None if self.passed else self.failure_dir,
                "notes": self.notes, "results": [f.to_json() for f in self.frames],
                "tolerance": None if self.tolerance is None else asdict(self.tolerance)}


def read_golden_info(golden_dir: str | os.PathLike) -> dict | None:
    """The golden folder's ``golden.json`` (None if there is none); ConfigError if it is unreadable."""
    path = Path(golden_dir) / GOLDEN_JSON
    if not path.is_file():
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable golden description ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    return data


def golden_frames_in(golden_dir: str | os.PathLike) -> list[int]:
    """Frame numbers of the ``frame_NNNN.png`` files in a folder."""
    d = Path(golden_dir)
    if not d.is_dir():
        return []
    return sorted(int(m.group(1)) for m in (_FRAME_FILE.match(p.name) for p in d.iterdir()) if m)


def _notes(info: dict | None, opts: PlayOptions, rendered: RenderedFrames, fap_hash: str, golden_dir: str) -> list[str]:
    """What differs between how the goldens were made and this check (said once, so a failure is explained)."""
    if info is None:
        return [f"{golden_dir} has no {GOLDEN_JSON}; cannot tell which options the goldens were made with"]
    notes = []
    old = info.get("options") or {}
    new = pixel_options(opts, rendered.bank_label or None)
    changed = [f"{k} {old.get(k)!r} -> {new[k]!r}" for k in PIXEL_OPTIONS if old.get(k) != new[k]]
    if changed:
        notes.append("the goldens were made with other options: " + "; ".join(changed))
    if info.get("bank") and info["bank"] != rendered.bank:
        notes.append(f"the bank differs: goldens {info['bank']}, now {rendered.bank}")
    if info.get("input_sha256") and info["input_sha256"] != fap_hash:
        notes.append(f"the .fap differs from the one the goldens were made from ({info.get('input')})")
    old_v = (info.get("versions") or {}).get("fapstream")
    if old_v and old_v != versions().get("fapstream"):
        notes.append(f"the goldens were made with fapstream {old_v}, this is {versions().get('fapstream')}")
    return notes


def _write_golden_info(golden_dir: Path, fap: str, fap_hash: str, frames: list[int], opts: PlayOptions,
                       rendered: RenderedFrames) -> None:
    write_json(str(golden_dir / GOLDEN_JSON), {
        "format": GOLDEN_FORMAT,
        "input": os.path.basename(fap),
        "input_sha256": fap_hash,
        "frames": frames,
        "options": pixel_options(opts, rendered.bank_label or None),
        "bank": rendered.bank,
        "gl_platform": gl_platform(),
        "versions": versions(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    })


def check_frames(fap_path: str | os.PathLike, golden_dir: str | os.PathLike, frames=None, tolerance=None,
                 update: bool = False, failure_dir: str | os.PathLike | None = None,
                 options: PlayOptions | None = None, bank=None) -> CheckResult:
    """Render frames of a .fap and compare them with ``golden_dir``'s PNGs; with ``update`` rewrite the goldens.

    ``frames``: output frame numbers (list, ``"0,10,20"`` or ``"0:8"``); default the goldens' own frames
    (``golden.json``), else a few spread over the clip. On failure writes ``frame_NNNN-actual.png``,
    ``-expected.png`` and ``-diff.png`` into ``failure_dir`` (default ``golden_dir/_failures``).
    Update makes the folder hold exactly this check's frames (other ``frame_*.png`` are removed).
    """

    t0 = time.perf_counter()
    opts = (options or PlayOptions()).check()
    fap = os.fspath(fap_path)
    gdir = Path(golden_dir)
    if gdir.exists() and not gdir.is_dir():
        raise FapstreamError(f"{gdir}: is a file; expected a folder of golden frames (frame_NNNN.png)")
    tol = parse_tolerance_text(tolerance)
    info = read_golden_info(gdir)
    if not update and not gdir.is_dir():
        raise FapstreamError(f"{gdir}: no such golden folder; create it with the update option")
    if frames is None:
        if info is not None and info.get("frames"):
            frames = info["frames"]
        elif golden_frames_in(gdir):
            frames = golden_frames_in(gdir)
        else:
            start, end, _ = output_range(fap, opts)
            frames = default_frames(start, end)
    wanted = parse_frame_list(frames)
    rendered = render_frames(fap, wanted, opts, bank=bank)
    fap_hash = file_sha256(fap)
    fdir = Path(failure_dir) if failure_dir is not None else default_failure_dir(gdir / frame_file(0))
    results = []
    if update:
        gdir.mkdir(parents=True, exist_ok=True)
        for f in wanted:
            save_golden_png(rendered.images[f], gdir / frame_file(f))
            results.append(FrameCheck(f, "updated", str(gdir / frame_file(f))))
        for stale in set(golden_frames_in(gdir)) - set(wanted):
            (gdir / frame_file(stale)).unlink()
        _write_golden_info(gdir, fap, fap_hash, wanted, opts, rendered)
        _clear_failures(fdir, [frame_file(f) for f in wanted])
        return CheckResult(fap, str(gdir), results, [], True, None, tol, time.perf_counter() - t0)
    for f in wanted:
        golden = gdir / frame_file(f)
        stem = golden.stem
        image = rendered.images[f]
        if not golden.is_file():
            save_golden_png(image, fdir / f"{stem}-actual.png")
            results.append(FrameCheck(f, "missing", str(golden), None, (str(fdir / f"{stem}-actual.png"),)))
            continue
        expected = load_golden(golden)
        cmp = compare_images(image, expected, tol)
        if cmp.passed:
            _clear_failures(fdir, [golden.name])
            results.append(FrameCheck(f, "pass", str(golden), cmp))
            continue
        paths = tuple(str(fdir / f"{stem}-{k}.png") for k in ("actual", "expected", "diff"))
        save_golden_png(image, paths[0])
        save_golden_png(expected, paths[1])
        save_golden_png(difference_image(image, expected), paths[2])
        results.append(FrameCheck(f, "FAIL", str(golden), cmp, paths))
    notes = _notes(info, opts, rendered, fap_hash, str(gdir))
    return CheckResult(fap, str(gdir), results, notes, False, str(fdir), tol, time.perf_counter() - t0)


def _clear_failures(fdir: Path, golden_names: list[str]) -> None:
    """Remove failure images left by an earlier run for frames that now pass, so the folder only shows current ones."""
    for name in golden_names:
        stem = Path(name).stem
        for kind in ("actual", "expected", "diff"):
            p = fdir / f"{stem}-{kind}.png"
            if p.is_file():
                p.unlink()
