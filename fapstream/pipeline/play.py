"""Playing a FAP stream: read -> resample -> solve (sequential, warm-started) -> render (parallel) -> write.

Everything that can be checked (input file, bank, size, output folder, codec, audio) is checked
before the first frame is solved. The stream is solved first into a compact record file (see
:mod:`fapstream.pipeline.frames`), then rendered by ``workers`` processes and joined. Every output is written
to a temporary name and renamed at the end, so a failed or interrupted play leaves nothing at the
target path; a JSON manifest beside the output records what was done.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import tempfile
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from .. import __version__
from ..util.atomic import check_writable_folder
from ..errors import ConfigError, FapstreamError
from ..bank.bank import Bank
from ..bank.sources import load_bank
from ..mpeg4.info import fap_info
from ..mpeg4.fapfile import open_fap
from ..mpeg4.faps import FAPS
from ..mpeg4.motion import DEFAULT_MASKED, MASKED_POLICIES
from ..mpeg4.timeline import output_frame_count, resample
from .frames import StreamFrames, ignored_faps, solve_stream

log = logging.getLogger(__name__)

DEFAULT_SOLVER = "ga"


@dataclass
class PlayOptions:
    """Everything ``fapplay FILE -o OUT`` can be told (the YAML config keys have the same names)."""

    bank: str = "default"
    solver: str = DEFAULT_SOLVER
    solver_options: dict = field(default_factory=dict)
    seed: int = 0
    size: tuple[int, int] = (640, 480)
    fps: float | None = None  # output frame rate; None = the stream's
    frames: tuple[int | None, int | None] | None = None  # output frame range START:END (END exclusive)
    audio: str | None = None
    gl: str = "auto"
    camera: dict = field(default_factory=dict)  # yaw_deg, pitch_deg, distance, fov_deg
    background: tuple[float, float, float] | None = None
    msaa: int = 0
    masked: str = DEFAULT_MASKED
    workers: int | None = None  # None = what is fastest here
    crf: int = 18
    preset: str = "veryfast"
    export_meshes: str | None = None  # .npz or an OBJ pattern with %d
    video: bool = True
    strict: bool = False

    def check(self) -> "PlayOptions":
        """Validate the options that need no files; raise ConfigError naming the option."""
        from ..render.settings import check_size

        check_size(*self.size)
        if self.masked not in MASKED_POLICIES:
            raise ConfigError(f"masked: expected one of {', '.join(MASKED_POLICIES)}, got {self.masked!r}")
        if self.fps is not None and not self.fps > 0:
            raise ConfigError(f"fps: expected a positive frame rate, got {self.fps}")
        if self.workers is not None and (not isinstance(self.workers, int) or self.workers < 0):
            raise ConfigError(f"workers: expected a whole number >= 0 (0 = auto), got {self.workers!r}")
        if not self.video and not self.export_meshes:
            raise ConfigError("nothing to write: no video and no --export-meshes")
        return self


@dataclass
class PlayResult:
    """What :func:`play` did."""

    output: str | None
    frames: int
    fps: float
    seconds: dict  # phase -> seconds
    manifest: dict
    manifest_path: str | None = None


def manifest_path_for(output: str) -> str:
    """Where the JSON manifest of an output goes: ``clip.mp4`` -> ``clip.mp4.json``; for a frame pattern
    the number field is dropped: ``frames/f_%04d.png`` -> ``frames/f.png.json``."""
    import re

    return re.sub(r"[_.-]?%0?\d*d", "", output) + ".json"


def versions() -> dict:
    """Versions of fapstream and the libraries a render depends on (read from package metadata, so
    nothing is imported: importing pyrender here would bind PyOpenGL before a GL platform is chosen)."""
    from importlib import metadata

    out = {"fapstream": __version__, "python": platform.python_version()}
    for key, dist in (("numpy", "numpy"), ("scipy", "scipy"), ("numba", "numba"), ("trimesh", "trimesh"),
                      ("pyrender", "pyrender2"), ("PyOpenGL", "PyOpenGL"), ("imageio-ffmpeg", "imageio-ffmpeg")):
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # e.g. the original pyrender installed instead of the fork
            if key == "pyrender":
                try:
                    out[key] = metadata.version("pyrender")
                except metadata.PackageNotFoundError:
                    pass
    try:
        import subprocess

        from ..render.video import ffmpeg_exe

        first = subprocess.run([ffmpeg_exe(), "-version"], capture_output=True, text=True, timeout=10).stdout
        out["ffmpeg"] = first.split("\n", 1)[0].split(" ")[2]
    except Exception:  # no ffmpeg is not this function's problem; rendering reports it
        pass
    return out


def _frame_range(n: int, frames) -> tuple[int, int]:
    if frames is None:
        return 0, n
    start, end = frames
    start = 0 if start is None else int(start)
    end = n if end is None else int(end)
    if start < 0:
        start += n
    if end < 0:
        end += n
    if not 0 <= start < end <= n:
        raise ConfigError(f"frames {frames[0]}:{frames[1]}: outside the stream's {n} output frames")
    return start, end


def play(fap_path: str | os.PathLike, output: str | os.PathLike | None, options: PlayOptions | None = None,
         progress: Callable[[str, int, int], None] | None = None, bank: Bank | None = None) -> PlayResult:
    """Play a .fap file into ``output`` (video, GIF, PNG or PNG sequence) and/or exported meshes.

    ``progress(phase, done, total)`` is called as frames are solved ("solve") and rendered ("render").
    """
    opts = (options or PlayOptions()).check()
    fap_path = os.fspath(fap_path)
    output = None if output is None or not opts.video else os.fspath(output)
    t0 = time.perf_counter()
    timings = {}

    # -- everything checkable, before any work ------------------------------------------------------
    if not os.path.isfile(fap_path):
        raise FapstreamError(f"{fap_path}: no such .fap file")
    if opts.video and output is None:
        raise ConfigError("no output given (-o clip.mp4), and video is on")
    info = fap_info(fap_path, strict=opts.strict)  # one streaming pass: validates the whole file
    if info.frames == 0:
        raise FapstreamError(f"{fap_path}: the stream has no frames")
    fps_out = float(opts.fps or info.fps)
    n_all = output_frame_count(info.first_frame, info.last_frame, info.fps, fps_out)
    start, end = _frame_range(n_all, opts.frames)
    if output is not None:
        check_writable_folder(output)
        _check_output_kind(output, end - start)
    if opts.export_meshes:
        check_writable_folder(opts.export_meshes)
        from .export import check_mesh_target

        check_mesh_target(opts.export_meshes)
    if opts.audio is not None:
        if not os.path.isfile(opts.audio):
            raise FapstreamError(f"{opts.audio}: no such audio file")
        from ..render.video import check_audio

        check_audio(opts.audio)
    bank = bank or load_bank(opts.bank)
    from ..solve.base import make_solver

    solver = make_solver(opts.solver, bank, seed=opts.seed, **opts.solver_options)
    settings = _render_settings(opts) if output is not None else None
    timings["prepare"] = time.perf_counter() - t0

    skipped = ignored_faps(bank, info.faps_used, solver.movable)
    if skipped:
        log.warning("%s: ignoring FAPs this face cannot show: %s", fap_path,
                    "; ".join(f"{n} {FAPS[n - 1].name} ({why})" for n, why in skipped.items()))
    for w in info.warnings:
        log.warning("%s", w)

    with tempfile.TemporaryDirectory(prefix="fapstream-") as tmp:
        bank_path = os.path.join(tmp, "bank.npz")
        if _render_workers(output, opts.workers, end - start) > 1:
            bank.save(bank_path)  # only worker processes load the bank from a file; this process has it
        t1 = time.perf_counter()
        with open_fap(fap_path, strict=opts.strict) as reader:
            frames = _window(resample(reader, info.fps, fps_out), start, end)
            solved = solve_stream(bank, bank_path, solver, frames, end - start, os.path.join(tmp, "records.bin"),
                                  masked=opts.masked, used=info.faps_used,
                                  progress=(lambda d: progress("solve", d, end - start)) if progress else None)
        timings["solve"] = time.perf_counter() - t1
        source = StreamFrames(solved)
        source._bank = bank  # this process already has it
        if opts.export_meshes:
            t2 = time.perf_counter()
            from .export import export_meshes

            export_meshes(source, bank, opts.export_meshes, fps_out)
            timings["export"] = time.perf_counter() - t2
        workers_used = 0
        if output is not None and _is_sheet(output, end - start):
            t3 = time.perf_counter()
            _write_sheet(source, bank, settings, output, start)
            workers_used = 1
            timings["render"] = time.perf_counter() - t3
        elif output is not None:
            t3 = time.perf_counter()
            from ..render.clip import render_clip

            res = render_clip(source, bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, output,
                              fps=fps_out, workers=opts.workers, audio=opts.audio,
                              progress=(lambda d: progress("render", d, end - start)) if progress else None,
                              crf=opts.crf, preset=opts.preset, frame_vertices=_framing_vertices(bank))
            workers_used = res.workers
            timings["render"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    manifest = {
        "input": os.path.abspath(fap_path),
        "output": None if output is None else os.path.abspath(output),
        "export_meshes": None if not opts.export_meshes else os.path.abspath(opts.export_meshes),
        "options": _jsonable(asdict(opts)),
        "seed": opts.seed,
        "solver": opts.solver,
        "bank": {"spec": opts.bank, "name": bank.name, "entries": bank.K, "vertices": bank.V},
        "stream": {"version": info.version, "fps": info.fps, "frames": info.frames,
                   "faps_used": info.faps_used, "warnings": info.warnings},
        "ignored_faps": {str(k): v for k, v in skipped.items()},
        "frames": end - start,
        "frame_range": [start, end],
        "fps": fps_out,
        "workers": workers_used,
        "gl_platform": _gl_platform(),
        "versions": versions(),
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
    }
    mpath = None
    target = output or opts.export_meshes
    if target:
        mpath = manifest_path_for(target)
        _write_json(mpath, manifest)
    return PlayResult(output, end - start, fps_out, timings, manifest, mpath)


def _window(frames, start: int, end: int):
    for f in frames:
        if f.number >= end:
            break
        if f.number >= start:
            f.number -= start
            yield f


def _check_output_kind(output: str, n: int) -> None:
    from ..render.video import output_kind

    kind = output_kind(output)  # raises for an unknown extension
    if kind == "video" or kind == "gif":
        from ..render.video import check_encoder

        check_encoder("libx264" if kind == "video" else "gif")


SHEET_FRAMES = 12  # frames a contact sheet shows, spread over the clip


def _render_workers(output: str | None, workers: int | None, n: int) -> int:
    """How many processes the render will use (the same rule :func:`render_clip` applies)."""
    if output is None or _is_sheet(output, n):
        return 0
    from ..render.clip import resolve_workers
    from ..render.video import output_kind

    return resolve_workers(workers, n, output_kind(output))


def _is_sheet(output: str, n: int) -> bool:
    """A .png output of more than one frame is a contact sheet."""
    from ..render.video import output_kind

    return output_kind(output) == "png" and n > 1


def _write_sheet(source, bank: Bank, settings, output: str, start: int) -> None:
    """Render a few frames spread over the clip and tile them, labelled with their frame numbers."""
    from ..render import Renderer, save_png
    from ..render.sheet import tile

    n = len(source)
    picks = sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(n, SHEET_FRAMES))))
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings,
                  _framing_vertices(bank)) as r:
        images = [r.render(source.positions(i)) for i in picks]
    save_png(tile(images, [f"frame {start + i}" for i in picks], columns=4), output)


def _render_settings(opts: PlayOptions):
    from ..render.settings import CameraSettings, RenderSettings

    cam = dict(opts.camera)
    unknown = set(cam) - {"yaw_deg", "pitch_deg", "distance", "fov_deg", "target", "margin"}
    if unknown:
        raise ConfigError(f"camera: unknown key(s) {', '.join(sorted(unknown))} (expected yaw_deg, pitch_deg, "
                          "distance, fov_deg)")
    kw = {}
    if opts.background is not None:
        kw["background"] = tuple(opts.background)
    return RenderSettings(width=opts.size[0], height=opts.size[1], gl=opts.gl, msaa=opts.msaa,
                          camera=CameraSettings(**cam), **kw).check()


def _framing_vertices(bank: Bank) -> np.ndarray | None:
    """Frame the camera on the head (what follows a head turn fully), not on the neck and shoulders."""
    head = np.flatnonzero(bank.head_follow >= 1.0)
    return head if len(head) >= 10 else None


def _gl_platform() -> str | None:
    try:
        from ..render.gl import selected_platform

        return selected_platform()
    except Exception:
        return None


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _write_json(path: str, data: dict) -> None:
    from ..util.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")

