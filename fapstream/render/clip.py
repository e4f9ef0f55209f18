"""Render a whole clip to a file, in this process or in N processes on contiguous frame ranges.

A clip is a picklable *frame source*: any object with ``__len__`` and ``positions(i) -> (V, 3)``; it is
pickled to every worker, so it should compute positions on demand rather than hold them all
(:class:`ArraySource` is for tests and short clips). Workers are started with the ``spawn`` method (never
``fork``: a forked GL context is unusable), each opens its own :class:`~fapstream.render.Renderer` on the
same GL platform, and this process renders the first range itself. Each range is encoded to a segment with
the same encoder settings, and the segments are joined without re-encoding (ffmpeg's concat demuxer,
``-c copy``); the result decodes to the same frames as a single-process render. A process that finishes
early takes over the second half of the largest range still in progress, so a worker that starts late
does not hold up the end.

A script that calls :func:`render_clip` with workers must guard its entry point with
``if __name__ == "__main__":`` (spawned workers import the main module).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue as queue_mod
import shutil
import signal
import time
import traceback
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError, RenderError
from ..util.atomic import atomic_path, run_folder
from ..util.signals import Orphaned, check_parent, exit_on_sigterm, terminate_raises, terminated_by
from . import gl
from .ffmpeg import finish_video, fps_fraction
from .settings import RenderSettings
from .writers import PngSequenceWriter, Target, check_target, open_writer

log = logging.getLogger("fapstream.render")

# Below this many frames per process, starting a worker (interpreter, numpy, pyrender, GL context) costs more
# than it saves: chosen from scripts/bench_render.py (README, "Speed and memory").
MIN_FRAMES_PER_WORKER = 400
SINGLE_STREAM = ("gif", "png")  # output kinds encoded as one stream (or one picture): one render process


@runtime_checkable
class FrameSource(Protocol):
    """What a clip is made of: a frame count and the (V, 3) vertex positions of frame ``i``. Must pickle."""

    def __len__(self) -> int: ...

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) vertex positions of frame ``i`` (0 <= i < len)."""
        ...


class ArraySource:
    """A frame source over an (N, V, 3) array of vertex positions."""

    def __init__(self, frames: np.ndarray):
        self.frames = np.asarray(frames)
        if self.frames.ndim != 3 or self.frames.shape[2] != 3:
            raise ConfigError(f"frames must be (N, V, 3), got {self.frames.shape}")

    def __len__(self) -> int:
        return len(self.frames)

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) positions of frame ``i``."""
        return self.frames[i]


@dataclass(frozen=True)
class ClipResult:
    """What :func:`render_clip` did: output path, frame count, worker count, wall-clock seconds."""

    path: str
    frames: int
    workers: int
    seconds: float

    @property
    def fps(self) -> float:
        """Frames rendered and written per wall-clock second."""
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def cpu_count() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | None, n_frames: int, kind: str) -> int:
    """How many processes to render with: ``None``/0 = auto (one per CPU, if the clip is long enough)."""
    if kind in SINGLE_STREAM:
        if workers not in (None, 0, 1):
            log.info("%s output is encoded as one stream; rendering with 1 worker", kind)
        return 1
    if workers is None or workers == 0:
        return max(1, min(cpu_count(), n_frames // MIN_FRAMES_PER_WORKER))
    if not isinstance(workers, (int, np.integer)) or workers < 0:
        raise ConfigError(f"workers {workers!r} must be a non-negative integer (0 or None = auto)")
    return max(1, min(int(workers), n_frames))


def split_range(n: int, parts: int) -> list[range]:
    """``parts`` contiguous, nearly equal ranges covering 0..n-1."""
    bounds = np.linspace(0, n, parts + 1).round().astype(int)
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def render_clip(source: FrameSource, faces: np.ndarray, neutral: np.ndarray, face_part: np.ndarray | None = None,
                part_names: tuple[str, ...] = ("skin",), settings: RenderSettings | None = None,
                output: str | os.PathLike | Target = "out.mp4", fps=25, workers: int | None = 1,
                audio: str | os.PathLike | None = None, progress: Callable[[int], None] | None = None,
                crf: int = 18, preset: str = "veryfast", frame_vertices: np.ndarray | None = None) -> ClipResult:
    """Render every frame of ``source`` and write ``output`` (kind by extension, see :func:`open_writer`).

    ``workers``: processes to render with (1 = in this process; None or 0 = auto). ``progress(done)`` is
    called in this process with the number of frames finished. Everything that can be checked (settings,
    size, output folder, codec, audio: :func:`~fapstream.render.writers.check_target`) is checked before the
    first frame is rendered; an ``output`` given as a :class:`~fapstream.render.writers.Target` was checked
    already and carries its audio, ``crf`` and ``preset``.
    """
    t0 = time.perf_counter()
    settings = (settings or RenderSettings()).check()
    rate = fps_fraction(fps)
    target = output if isinstance(output, Target) else check_target(output, audio=audio, crf=crf, preset=preset)
    output, kind, audio = target.path, target.kind, target.audio
    n = len(source)
    if n <= 0:
        raise ConfigError("the clip has no frames")
    if kind == "png" and n != 1:
        raise ConfigError(f"output {output}: a .png holds one frame but the clip has {n}; use a pattern such as "
                          f"frame_%04d.png (fapplay writes a contact sheet: fapstream.pipeline.outputs)")
    n_workers = resolve_workers(workers, n, kind)
    with terminate_raises():
        try:
            if n_workers == 1:
                _render_serial(source, faces, neutral, face_part, part_names, settings, target, rate, progress,
                               frame_vertices)
            else:
                _render_parallel(source, faces, neutral, face_part, part_names, settings, output, rate, audio,
                                 progress, target.crf, target.preset, frame_vertices, kind, n_workers)
        except BaseException as e:
            # a terminated render exits as terminated, even if some cleanup step failed on the way out
            if terminated_by() is not None and not isinstance(e, SystemExit):
                raise SystemExit(128 + terminated_by()) from e
            raise
    result = ClipResult(output, n, n_workers, time.perf_counter() - t0)
    log.info("rendered %s: %d frames with %d worker(s) in %.1f s (%.1f frames/s)", output, n, n_workers,
             result.seconds, result.fps)
    return result


def _render_serial(source, faces, neutral, face_part, part_names, settings, target, rate, progress,
                   frame_vertices) -> None:
    from .renderer import Renderer

    with open_writer(target, rate, settings.size, frames=len(source)) as writer:
        with Renderer(faces, neutral, face_part, part_names, settings, frame_vertices) as renderer:
            for i in range(len(source)):
                writer.append(renderer.render(source.positions(i)))
                if progress is not None:
                    progress(i + 1)


# -------------------------------------------------------------------------------------------- parallel
#
# Each process starts on its own contiguous range (this process on the first). A process that runs out of
# work takes the upper half of the largest range still being rendered (its owner stops short of it), so a
# worker that starts late or runs slow on a busy machine does not leave the others idle at the end. Every
# range a process renders becomes one segment; the segments tile the clip and are joined in frame order.

MIN_STEAL = 25  # never split off fewer frames than this: each segment costs an encoder start and a keyframe


@dataclass
class _Job:
    """What a render process needs, picklable; ``slot`` is its row in the shared (cur, end) table."""

    slot: int
    source: object
    faces: np.ndarray
    neutral: np.ndarray
    face_part: np.ndarray | None
    part_names: tuple
    settings: RenderSettings
    frame_vertices: np.ndarray | None
    kind: str
    folder: str  # where segments go
    ext: str  # segment file extension (video)
    pattern: str | None  # PNG file-name pattern (png-sequence)
    fps: object
    crf: int
    preset: str
    parent_pid: int
    rasterizer_threads: int  # llvmpipe threads for this process (LP_NUM_THREADS), unless the user set it


def _next_frame(table, slot: int) -> int | None:
    """Claim this slot's next frame, or None when its range is done (thieves may have shortened it)."""
    with table.get_lock():
        cur, end = table[2 * slot], table[2 * slot + 1]
        if cur < end:
            table[2 * slot] = cur + 1
            return cur
    return None


def _steal(table, slot: int) -> int | None:
    """Take the upper half of the largest unfinished range into ``slot``; its first frame, or None."""
    with table.get_lock():
        n = len(table) // 2
        best, left = None, 0
        for q in range(n):
            remaining = table[2 * q + 1] - table[2 * q]
            if q != slot and remaining > left:
                best, left = q, remaining
        if best is None or left < 2 * MIN_STEAL:
            return None
        end = table[2 * best + 1]
        mid = end - left // 2
        table[2 * best + 1] = mid
        table[2 * slot], table[2 * slot + 1] = mid + 1, end  # frame mid is claimed by this call
        return mid


def _render_ranges(job: _Job, table, after_frame: Callable[[], None], on_segment: Callable[[int, int, str], None]):
    """Render frames claimed through ``table`` (own range, then stolen ones) into one segment per range."""
    from .renderer import Renderer

    with Renderer(job.faces, job.neutral, job.face_part, job.part_names, job.settings,
                  job.frame_vertices) as renderer:
        i = _next_frame(table, job.slot)
        while i is not None:
            start = i
            if job.kind == "video":
                path = os.path.join(job.folder, f"segment-{start:08d}{job.ext}")
                # the parent checked the output (encoder, options): a segment is opened as it is
                writer = open_writer(Target(path, "video", crf=job.crf, preset=job.preset), job.fps,
                                     job.settings.size)
            else:
                path = os.path.join(job.folder, f"segment-{start:08d}")
                os.mkdir(path)
                writer = PngSequenceWriter(os.path.join(path, job.pattern), job.fps, job.settings.size,
                                           start_number=start)
            with writer:
                while i is not None:
                    writer.append(renderer.render(job.source.positions(i)))
                    after_frame()
                    i = _next_frame(table, job.slot)
            on_segment(start, start + writer.frames, path)
            i = _steal(table, job.slot)


def _worker_main(job: _Job, table, messages) -> None:
    """Worker process entry: render claimed ranges; report progress, segments and the outcome on ``messages``."""
    exit_on_sigterm()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it stops the workers
    done = [0]
    last = [time.monotonic()]

    def after_frame():
        done[0] += 1
        check_parent(job.parent_pid)
        now = time.monotonic()
        if now - last[0] > 0.1:
            messages.put(("progress", job.slot, done[0]))
            last[0] = now

    def on_segment(start, stop, path):
        messages.put(("segment", job.slot, (start, stop, path)))

    try:
        # N processes each running llvmpipe's default one-thread-per-CPU would oversubscribe the machine
        os.environ.setdefault("LP_NUM_THREADS", str(job.rasterizer_threads))
        _render_ranges(job, table, after_frame, on_segment)
        messages.put(("done", job.slot, done[0]))
    except Orphaned:
        # the parent was killed and cannot clean up: remove the shared segment folder (writers removed their
        # partial files on the way out) and stop
        shutil.rmtree(job.folder, ignore_errors=True)
        raise SystemExit(1) from None
    except BaseException as e:
        try:
            messages.put(("error", job.slot, f"{type(e).__name__}: {e}", traceback.format_exc()))
        except Exception:
            pass
        raise SystemExit(1) from None


class _Tracker:
    """The parent's view of the workers: frames done per process, segments made, processes finished."""

    def __init__(self, n_slots: int, ranges: list[range], progress):
        self.done = [0] * n_slots
        self.segments: list[tuple[int, int, str]] = []
        self.finished: set[int] = set()
        self.ranges = ranges
        self.progress = progress
        self.reported = 0

    def handle(self, msg) -> None:
        what, slot = msg[0], msg[1]
        if what == "progress":
            self.done[slot] = msg[2]
        elif what == "segment":
            self.segments.append(msg[2])
        elif what == "done":
            self.done[slot] = msg[2]
            self.finished.add(slot)
        elif what == "error":
            r = self.ranges[slot]
            log.debug("render worker %d failed:\n%s", slot, msg[3])
            raise RenderError(f"render worker {slot} (starting on frames {r.start}-{r.stop - 1}) failed: {msg[2]}")
        self.report()

    def drain(self, messages, timeout: float = 0.0) -> None:
        while True:
            try:
                msg = messages.get(timeout=timeout) if timeout else messages.get_nowait()
            except queue_mod.Empty:
                return
            self.handle(msg)

    def report(self) -> None:
        total = sum(self.done)
        if self.progress is not None and total != self.reported:
            self.reported = total
            self.progress(total)


def _render_parallel(source, faces, neutral, face_part, part_names, settings, output, rate, audio, progress, crf,
                     preset, frame_vertices, kind, n_workers) -> None:
    from .renderer import renderer_is_open

    n = len(source)
    ranges = split_range(n, n_workers)
    # every process must use the same GL platform, or their frames could differ
    platform = gl.resolve_platform(settings.gl)
    wsettings = settings.with_(gl=platform)
    # this process renders the first range itself (one process start fewer), unless it already has a renderer
    in_process = not renderer_is_open()
    ctx = mp.get_context("spawn")
    messages = ctx.Queue()
    table = ctx.Array("q", [x for r in ranges for x in (r.start, r.stop)])  # (cur, end) per process
    tmpdir = run_folder("segments")
    procs: list = []
    seq_writer = PngSequenceWriter(output, rate, settings.size) if kind == "png-sequence" else None
    tracker = _Tracker(len(ranges), ranges, progress)
    try:
        def job(slot):
            return _Job(slot, source, faces, neutral, face_part, tuple(part_names), wsettings, frame_vertices, kind,
                        tmpdir, os.path.splitext(output)[1].lower(),
                        os.path.basename(output) if kind == "png-sequence" else None, rate, crf, preset, os.getpid(),
                        max(1, cpu_count() // len(ranges)))

        spawned = list(range(1 if in_process else 0, len(ranges)))
        for slot in spawned:
            p = ctx.Process(target=_worker_main, args=(job(slot), table, messages), name=f"fapstream-render-{slot}",
                            daemon=True)
            p.start()
            procs.append(p)
        log.info("rendering %d frames in %d processes (%s%s), starting on %s", n, len(ranges), platform,
                 ", this one included" if in_process else "", ", ".join(f"{r.start}-{r.stop - 1}" for r in ranges))
        if in_process:
            def after_frame():
                tracker.done[0] += 1
                tracker.drain(messages)
                tracker.report()

            _render_ranges(job(0), table, after_frame, lambda a, b, path: tracker.segments.append((a, b, path)))
            tracker.finished.add(0)
        while len(tracker.finished) < len(ranges):
            try:
                msg = messages.get(timeout=0.25)
            except queue_mod.Empty:
                for slot, p in zip(spawned, procs, strict=True):
                    if slot not in tracker.finished and not p.is_alive():
                        # a worker can exit right after its last message; read what is left before judging
                        tracker.drain(messages, timeout=0.05)
                        if slot not in tracker.finished:
                            raise RenderError(f"render worker {slot} died with exit code {p.exitcode}") from None
                continue
            tracker.handle(msg)
        for p in procs:
            p.join()
        segments = sorted(tracker.segments)
        covered = [b for _, b, _ in segments[:-1]] == [a for a, _, _ in segments[1:]]
        if not segments or segments[0][0] != 0 or segments[-1][1] != n or not covered:
            raise RenderError(f"internal error: rendered segments {[(a, b) for a, b, _ in segments]} "
                              f"do not tile frames 0-{n - 1}")
        log.info("joining %d segments", len(segments))
        if kind == "video":
            with atomic_path(output) as tmp:
                finish_video([path for _, _, path in segments], tmp, n, rate, audio)
        else:
            for a, b, path in segments:
                seq_writer.adopt(path, b - a)
            seq_writer.close()
    except BaseException:
        if seq_writer is not None:
            seq_writer.abort()
        raise
    finally:
        _stop(procs)
        messages.close()
        shutil.rmtree(tmpdir, ignore_errors=True)


def _stop(procs) -> None:
    """Ask live workers to stop (SIGTERM lets them remove their partial files), then make sure they are gone."""
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 5.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join()
