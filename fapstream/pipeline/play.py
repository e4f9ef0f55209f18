"""Playing a FAP stream: prepare -> solve (sequential, warm-started) overlapped with render -> write.

Everything that can be checked (input file, bank, size, output folder, codec, audio) is checked
before the first frame is solved (:func:`~fapstream.pipeline.prepare.prepare`). Frames are solved in
a background thread into a compact record file (:mod:`fapstream.pipeline.frames`) while render
processes start: they open their GL context, load the bank and compile shaders during the solve, then
render each frame as soon as it is solved. A render in this process alone solves first. Every output
is written to a temporary name and renamed at the end, so a failed or interrupted play leaves nothing
at the target path; a JSON manifest beside the output records what was done
(:mod:`fapstream.pipeline.provenance`).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable

from ..bank.bank import Bank
from ..errors import ConfigError
from ..render.clip import terminate_raises
from ..util.atomic import check_writable_folder, temporary_run_folder
from ..util.jsonio import write_json
from .frames import FAILED
from .options import PlayOptions
from .outputs import is_fap_path
from .prepare import Prepared, prepare_checked, report_warnings
from .provenance import play_manifest

__all__ = ["PlayOptions", "PlayResult", "play", "run_prepared", "write_and_play"]


@dataclass
class PlayResult:
    """What :func:`play` did."""

    output: str | None
    frames: int
    fps: float
    seconds: dict  # phase -> seconds
    manifest: dict
    manifest_path: str | None = None


class _Solving:
    """The solve running beside the render: its thread, its error, its duration."""

    def __init__(self, prepared: Prepared, stream, progress):
        self.error: BaseException | None = None
        self.seconds = 0.0
        self.cancelled = False
        self._args = (prepared, stream, progress)
        self._started = False
        self._thread = threading.Thread(target=self._run, args=self._args, name="fapstream-solve", daemon=True)

    def _run(self, prepared, stream, progress):
        t0 = time.perf_counter()
        try:
            prepared.solve_into(stream, progress=progress, cancelled=lambda: self.cancelled)
        except BaseException as e:  # reported by finish() in the main thread
            self.error = e
            if stream.solved is not None:  # whatever failed (opening the file too), waiting renderers must stop
                stream.solved.value = FAILED
        self.seconds = time.perf_counter() - t0

    def start(self) -> "_Solving":
        """Start solving in the background."""
        self._thread.start()
        self._started = True
        return self

    def run(self) -> None:
        """Solve now, in this thread (errors raise here)."""
        self._run(*self._args)
        if self.error is not None:
            raise self.error

    def finish(self, failed: bool = False) -> None:
        """Wait for the solve (cancelled when the render already failed) and raise its error: when the solve
        failed, renderers waiting for its frames failed because of it, so its error is the one to report."""
        if failed:
            self.cancelled = True
        if self._started:
            self._thread.join()
        if self.error is not None:
            raise self.error


def play(fap_path: str | os.PathLike, output: str | os.PathLike | None, options: PlayOptions | None = None,
         progress: Callable[[str, int, int], None] | None = None, bank: Bank | None = None,
         inputs: dict | None = None) -> PlayResult:
    """Play a .fap file into ``output`` (kind by extension, see :mod:`~fapstream.pipeline.outputs`) and/or
    exported meshes. ``progress(phase, done, total)`` is called as frames are solved ("solve") and
    rendered ("render"; "write" for outputs that render nothing). ``inputs`` names, by role, other files the
    caller read (a config file): like the stream, the bank and the audio, no output may be one of them."""
    t0 = time.perf_counter()
    opts = (options or PlayOptions()).check()
    output = None if output is None or not opts.video else os.fspath(output)
    if opts.video and output is None:
        raise ConfigError("no output given, and the video option is on")
    prepared = prepare_checked(fap_path, opts, bank=bank, output=output, inputs=inputs)
    report_warnings(prepared)
    return run_prepared(prepared, output, progress, t0)


def write_and_play(write: Callable[[str], None], output: str | None, fap: str | None, options: PlayOptions | None,
                   folder: str, name: str, always: bool = False) -> tuple[str | None, PlayResult | None]:
    """Where a stream a front end made goes (speech, tracking): ``write(path)`` writes it to ``fap`` and to a
    ``.fap`` ``output``, and a player ``output`` is played from it, from ``folder``/``name`` when no .fap keeps it
    (``always``: written there even when nothing asks for it). Returns (the stream's path, or None; the play)."""
    stream = fap or (output if is_fap_path(output) else None)
    player = output is not None and not is_fap_path(output)
    if stream is None and (player or always):
        stream = os.path.join(folder, name)
    if stream is not None:
        write(stream)
    if fap and is_fap_path(output):
        write(output)
    return stream, (play(stream, output, options) if player else None)


def run_prepared(prepared: Prepared, output: str | None, progress=None, t0: float | None = None) -> PlayResult:
    """Solve and write a prepared play (its output, the one :func:`prepare` checked; exported meshes; manifest)."""
    t0 = time.perf_counter() if t0 is None else t0
    opts, n = prepared.options, prepared.n
    timings = {"prepare": prepared.seconds}
    if output != prepared.output:
        raise ConfigError(f"output {output}: not the output the play was prepared for ({prepared.output})")
    handler = prepared.handler
    lock = threading.Lock()  # the solve thread and the render both report progress

    def report(phase):
        """A progress callback for one phase (None when nobody listens)."""
        if progress is None:
            return None

        def call(done):
            with lock:
                progress(phase, done, n)
        return call

    workers_used = 0
    mpath = prepared.manifest
    if mpath is not None:
        check_writable_folder(mpath)  # before any work: a manifest that cannot be written must not fail at the end
        # an old manifest must not describe the new output if this run fails half-way (--resume then re-renders)
        with contextlib.suppress(FileNotFoundError):
            os.remove(mpath)
    with terminate_raises(), temporary_run_folder("play") as tmp:
        workers = handler.workers(output, n, opts.workers) if handler is not None else 0
        # only render processes load the bank from a file; this process has it. The solve overlaps the render
        # only when render processes start: in one process a solve thread competes with the renderer's own
        # start-up for the interpreter, which measured slower than solving first (scripts/bench_play.py)
        overlap = workers > 1
        stream = prepared.new_stream(tmp, shared=overlap, bank_file=overlap)
        solving = _Solving(prepared, stream, report("solve"))
        if overlap:
            solving.start()
        else:
            solving.run()
        source = prepared.source(stream)
        failed = True
        try:
            if opts.export_meshes:
                t2 = time.perf_counter()
                from .export import export_meshes

                export_meshes(source, prepared.bank, opts.export_meshes, prepared.fps)
                timings["export"] = time.perf_counter() - t2
            if handler is not None:
                t3 = time.perf_counter()
                workers_used = handler.write(prepared, source, output, report(handler.phase))
                timings[handler.phase] = time.perf_counter() - t3
            failed = False
        finally:
            solving.finish(failed)
            source.close()
        timings["solve"] = solving.seconds
    timings["total"] = time.perf_counter() - t0
    manifest = play_manifest(prepared, output, workers_used, timings)
    if mpath is not None:
        write_json(mpath, manifest)
    return PlayResult(output, n, prepared.fps, timings, manifest, mpath)
