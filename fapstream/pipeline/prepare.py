"""Preparing a play: everything that can be checked, checked before any frame is solved.

:func:`prepare` reads the stream's summary (one streaming pass that validates the whole file), fixes
the output frame rate and range, keeps every file the play writes (the output and its side files, exported
meshes, the manifest) clear of every file it reads and of each other (:func:`play_files`), checks the outputs
(folder, kind, codec, audio: the output handler's check, kept with the handler), loads the bank, makes the
solver and the render settings, and returns a :class:`Prepared`: what ``play``, golden checks, batch jobs and
(later) the live server and exporters build on. :meth:`Prepared.solve` solves the chosen frames into a
:class:`~fapstream.pipeline.frames.SolvedStream`; :meth:`Prepared.source` reads solved frames back as meshes.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from ..bank.bank import Bank
from ..bank.sources import BankSpec, load_bank
from ..errors import FapstreamError
from ..mpeg4.fapfile import FapFrame, open_fap
from ..mpeg4.faps import FAPS
from ..mpeg4.info import FapInfo, fap_info
from ..mpeg4.timeline import frame_window, output_frame_count, resample
from ..render.settings import CameraSettings, RenderSettings
from ..solvers.base import Solver, make_solver
from ..util.atomic import check_writable_folder
from ..util.paths import check_distinct
from .frames import SolvedFrames, SolvedStream, ignored_faps, new_stream, solve_into
from .options import PlayOptions
from .provenance import manifest_path_for

log = logging.getLogger("fapstream.pipeline")


def stream_range(fap_path: str, opts: PlayOptions) -> tuple[int, int, FapInfo]:
    """(start, end, FapInfo) of the output frames ``opts`` select from a .fap (end exclusive); validates the file."""
    if not os.path.isfile(fap_path):
        raise FapstreamError(f"{fap_path}: no such .fap file")
    info = fap_info(fap_path, strict=opts.strict)  # one streaming pass: validates the whole file
    if info.frames == 0:
        raise FapstreamError(f"{fap_path}: the stream has no frames")
    n_all = output_frame_count(info.first_frame, info.last_frame, info.fps, output_fps(opts, info), source=fap_path)
    start, end = frame_window(n_all, opts.frames)  # says whether a range is outside the stream or empty
    return start, end, info


def output_fps(opts: PlayOptions, info: FapInfo) -> float:
    """The output frame rate: the option's, else the stream's."""
    return float(opts.fps or info.fps)


def render_settings(opts: PlayOptions) -> RenderSettings:
    """The renderer settings the play options ask for."""
    kw = {}
    if opts.background is not None:
        kw["background"] = tuple(opts.background)
    return RenderSettings(width=opts.size[0], height=opts.size[1], gl=opts.gl, msaa=opts.msaa,
                          shading=opts.shading, camera=CameraSettings(**opts.camera), **kw).check()


def framing_vertices(bank: Bank) -> np.ndarray | None:
    """Frame the camera on the head (what follows a head turn fully), not on the neck and shoulders."""
    head = np.flatnonzero(bank.head_follow >= 1.0)
    return head if len(head) >= 10 else None


def window(frames: Iterator[FapFrame], start: int, end: int) -> Iterator[FapFrame]:
    """The frames start..end-1 of an output-timeline stream, renumbered from 0."""
    for f in frames:
        if f.number >= end:
            break
        if f.number >= start:
            f.number -= start
            yield f


@dataclass
class Prepared:
    """A play ready to run: the checked options, the stream's summary and range, the bank, solver and settings."""

    fap: str
    options: PlayOptions
    info: FapInfo
    fps: float  # output frame rate
    start: int  # output frame range, end exclusive
    end: int
    bank: Bank
    bank_label: str  # how records name the bank (its spec, or "(in memory) NAME")
    solver: Solver
    settings: RenderSettings | None  # None when nothing is rendered
    framing: np.ndarray | None
    ignored: dict  # FAP number -> why this face cannot show it
    seconds: float = 0.0
    output: str | None = None  # the output checked
    handler: object | None = None  # its handler, a fapstream.pipeline.outputs.Output
    target: object | None = None  # what the handler's check returned (a rendered output's render.writers.Target)
    manifest: str | None = None  # where the play's manifest goes (beside the output, else the exported meshes)

    @property
    def n(self) -> int:
        """Frames in the output range."""
        return self.end - self.start

    def bank_record(self) -> dict:
        """The bank as records name it: name, entries, vertices."""
        return {"name": self.bank.name, "entries": self.bank.K, "vertices": self.bank.V}

    @contextlib.contextmanager
    def fap_frames(self, stop: int | None = None) -> Iterator[Iterator[FapFrame]]:
        """The output range's frames (resampled, renumbered from 0), up to output frame ``stop`` (exclusive)."""
        stop = self.end if stop is None else stop
        with open_fap(self.fap, strict=self.options.strict) as reader:
            yield window(resample(reader, self.info.fps, self.fps), self.start, stop)

    def new_stream(self, folder: str, stop: int | None = None, shared: bool = False,
                   bank_file: bool = False) -> SolvedStream:
        """An empty solved stream in ``folder`` for output frames start..stop (the bank file written only when
        render processes need it: ``bank_file``)."""
        n = (self.end if stop is None else stop) - self.start
        bank_path = os.path.join(folder, "bank.npz")
        if bank_file:
            self.bank.save(bank_path)
        return new_stream(self.bank, bank_path, self.solver, n, os.path.join(folder, "records.bin"), shared=shared)

    def solve_into(self, stream: SolvedStream, progress: Callable[[int], None] | None = None,
                   cancelled: Callable[[], bool] | None = None) -> SolvedStream:
        """Solve the stream's frames in order into its records (stopping early once ``cancelled()``)."""
        with self.fap_frames(self.start + stream.frames) as frames:
            return solve_into(stream, self.bank, self.solver, frames, masked=self.options.masked,
                              used=self.info.faps_used, progress=progress, cancelled=cancelled)

    def solve(self, folder: str, stop: int | None = None, progress: Callable[[int], None] | None = None,
              bank_file: bool = False) -> SolvedStream:
        """Solve output frames start..stop into records in ``folder``."""
        return self.solve_into(self.new_stream(folder, stop, bank_file=bank_file), progress)

    def source(self, stream: SolvedStream) -> SolvedFrames:
        """The solved frames as meshes (this process's bank; render processes load the bank file)."""
        return SolvedFrames(stream, bank=self.bank)


def manifest_for(output: str | None, opts: PlayOptions) -> str | None:
    """Where a play's manifest goes: beside its output, else beside its exported meshes (None: neither)."""
    target = output or opts.export_meshes
    return manifest_path_for(target) if target else None


def play_files(fap: str, opts: PlayOptions, output: str | None, handler, n_frames: int, bank_read: bool = True,
               inputs: dict | None = None) -> tuple[dict, dict]:
    """(inputs, outputs) of a play by role, for :func:`~fapstream.util.paths.check_distinct`: the stream, the bank's
    file (when it is read: ``bank_read``), the audio and ``inputs`` (a config file); the output and its side files,
    the exported meshes and the manifest."""
    # a bank spec names at most one file (the bank file, or a recipes file)
    bank_file = (BankSpec.parse(opts.bank).files() or [None])[0] if bank_read else None
    ins = {"stream": fap, "bank": bank_file, "audio": opts.audio, **(inputs or {})}
    outs = dict(handler.files(output, n_frames)) if handler is not None else {}
    if opts.export_meshes:
        from .export import mesh_files

        outs.update(mesh_files(opts.export_meshes, n_frames))
    outs["manifest"] = manifest_for(output, opts)
    return ins, outs


def prepare(fap_path: str | os.PathLike, options: PlayOptions | None = None, bank: Bank | None = None,
            output: str | None = None, render: bool | None = None, inputs: dict | None = None) -> Prepared:
    """Check options, the stream and ``output`` (kind, folder, codec, audio; no output is an input: ``inputs`` adds
    files the caller read, such as a config file, by role), load the bank, make the solver and (when rendering:
    ``render``, default whether there is an output) the render settings."""
    return prepare_checked(fap_path, (options or PlayOptions()).check(), bank, output, render, inputs)


def prepare_checked(fap_path: str | os.PathLike, opts: PlayOptions, bank: Bank | None = None,
                    output: str | None = None, render: bool | None = None, inputs: dict | None = None) -> Prepared:
    """:func:`prepare` for options :meth:`PlayOptions.check` returned (a play checks them itself first)."""
    t0 = time.perf_counter()
    fap = os.fspath(fap_path)
    output = None if output is None else os.fspath(output)
    render = output is not None if render is None else render
    start, end, info = stream_range(fap, opts)
    fps = output_fps(opts, info)
    from .outputs import output_for

    handler = output_for(output) if output is not None else None
    check_distinct(*play_files(fap, opts, output, handler, end - start, bank_read=bank is None, inputs=inputs))
    # the handler's check covers the audio of a rendered output (probed once, there)
    target = handler.check(output, end - start, _Checking(opts)) if handler is not None else None
    if opts.audio is not None and handler is None:
        from ..render.ffmpeg import check_audio

        check_audio(opts.audio)  # nothing to mux it into, but a track that cannot be read is reported all the same
    if opts.export_meshes:
        check_writable_folder(opts.export_meshes)
        from .export import check_mesh_target

        check_mesh_target(opts.export_meshes)
    label = opts.bank if bank is None else f"(in memory) {bank.name}"
    bank = bank if bank is not None else load_bank(opts.bank)
    fields = handler.carries_field if handler is not None else True
    solver = make_solver(opts.solver, bank, seed=opts.seed, fields=fields, **opts.solver_options)
    settings = render_settings(opts) if render else None
    skipped = ignored_faps(bank, info.faps_used, solver.movable)
    prepared = Prepared(fap, opts, info, fps, start, end, bank, label, solver, settings, framing_vertices(bank),
                        skipped, output=output, handler=handler, target=target, manifest=manifest_for(output, opts))
    if handler is not None:
        handler.check_prepared(output, prepared)
    prepared.seconds = time.perf_counter() - t0
    return prepared


@dataclass
class _Checking:
    """What an output's check may look at before the bank is loaded: the options."""

    options: PlayOptions


def report_warnings(prepared: Prepared) -> None:
    """Log, once each, the FAPs this face cannot show and the reader's warnings."""
    if prepared.ignored:
        log.warning("%s: ignoring FAPs this face cannot show: %s", prepared.fap,
                    "; ".join(f"{n} {FAPS[n - 1].name} ({why})" for n, why in prepared.ignored.items()))
    for w in prepared.info.warnings:
        log.warning("%s", w)
