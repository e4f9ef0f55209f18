"""Frame writers: MP4 (libx264), animated GIF, PNG sequence and single PNG, chosen by the output path.

:data:`KINDS` is the one table of output kinds (the extensions, writer and encoder of each), and
:func:`check_target` the one place that decides whether an output can be written (its kind, folder, encoder,
quality options and audio track), before any frame is rendered; it returns a :class:`Target`, which
:func:`open_writer` and :func:`~fapstream.render.render_clip` take as it is. The writers themselves check only
the frames they are given.

Video and GIF frames stream through a pipe into ffmpeg (:mod:`fapstream.render.ffmpeg`), so memory does not grow
with clip length. Every output is written under a temporary name in the target folder and renamed only
when it is complete (:mod:`fapstream.util.atomic`): an interrupted or failed render leaves nothing at the target.
An audio track is padded with silence or cut so that it lasts exactly frames / fps; when the frame count is
known up front it is muxed in the encoding pass, else at close. Only that much of it is read.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import ConfigError, FapstreamError, RenderError
from ..util.atomic import atomic_path, check_writable_folder, remove_leftovers, temp_path_for
from ..util.paths import FIELD, Numbered
from . import ffmpeg
from .ffmpeg import VIDEO_EXTENSIONS, fps_fraction
from .settings import check_size

log = logging.getLogger("fapstream.render")



# ------------------------------------------------------------------------------------------- writers


class FrameWriter:
    """Base of the writers: ``append`` (H, W, 3) uint8 frames, then close; an exception inside ``with`` aborts."""

    kind = "?"

    def __init__(self, path: str | os.PathLike, fps, size: tuple[int, int]):
        self.path = os.fspath(path)
        self.fps = fps_fraction(fps)
        self.width, self.height = check_size(*size)
        self.frames = 0
        self._closed = False

    def _check_frame(self, frame: np.ndarray) -> np.ndarray:
        if self._closed:
            raise RenderError(f"{self.path}: writer is closed")
        frame = np.asarray(frame)
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise RenderError(f"{self.path}: frame must be ({self.height}, {self.width}, 3) uint8, "
                              f"got {frame.shape} {frame.dtype}")
        return np.ascontiguousarray(frame)

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 RGB frame."""
        raise NotImplementedError

    def close(self) -> None:
        """Finish the output and move it to its target path."""
        raise NotImplementedError

    def abort(self) -> None:
        """Stop and remove everything written so far; the target path is left untouched."""
        raise NotImplementedError

    @property
    def duration(self) -> float:
        """Seconds of video written so far (frames / fps)."""
        return float(self.frames / self.fps)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()


class _Atomic:
    """An :func:`~fapstream.util.atomic.atomic_path` held open across calls: commit renames, discard removes."""

    def __init__(self, target: str):
        self._cm = atomic_path(target)
        self.tmp = self._cm.__enter__()

    def commit(self) -> None:
        self._cm.__exit__(None, None, None)

    def discard(self) -> None:
        err = RenderError("aborted")
        self._cm.__exit__(RenderError, err, None)  # removes the temporary; returns without re-raising


class _PipeWriter(FrameWriter):
    """A writer that streams frames into one ffmpeg process writing a temporary beside the target."""

    def _open_pipe(self, output_args: list[str], target: str | None = None, inputs: Sequence[str] = ()) -> None:
        """Start ffmpeg writing ``target`` (default: the atomic temporary of the output)."""
        self._out = _Atomic(self.path)
        try:
            self._pipe = ffmpeg.FFmpegPipe(self.path, (self.width, self.height), self.fps,
                                           output_args + [target or self._out.tmp], inputs)
        except BaseException:
            self._out.discard()
            raise

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 RGB frame."""
        frame = self._check_frame(frame)
        self._pipe.write(frame.tobytes())
        self.frames += 1

    def _after_encode(self) -> None:
        """Hook: what to do once ffmpeg has finished (e.g. mux audio); may raise."""

    def _cleanup(self) -> None:
        """Hook: remove intermediate files."""

    def close(self) -> None:
        """Finish the output and move it to its target path."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.frames == 0:
                raise RenderError(f"{self.path}: no frames were written")
            self._pipe.finish()
            self._after_encode()
        except BaseException:
            self._pipe.kill()
            self._cleanup()
            self._out.discard()
            raise
        self._cleanup()
        self._out.commit()
        log.info("wrote %s: %d frames at %s fps", self.path, self.frames, self.fps)

    def abort(self) -> None:
        """Stop ffmpeg and remove the partial file."""
        if self._closed:
            return
        self._closed = True
        self._pipe.kill()
        self._cleanup()
        self._out.discard()


class VideoWriter(_PipeWriter):
    """H.264 (libx264, yuv420p) video with an optional audio track fitted to the video's length: muxed in the
    encoding pass when ``frames`` (the clip's frame count) is given, else at close."""

    kind = "video"

    def __init__(self, path, fps, size, audio=None, crf: int = 18, preset: str = "veryfast",
                 frames: int | None = None):
        super().__init__(path, fps, size)
        self.audio = None if audio is None else os.fspath(audio)
        self.crf, self.preset = int(crf), preset
        self.expected = None if frames is None else int(frames)
        container = os.path.splitext(self.path)[1].lower()
        video = ffmpeg.x264_args(self.crf, self.preset, container)
        if self.audio is None or self.expected is not None:
            self._video_tmp = None
            inputs, maps = [], []
            if self.audio is not None:  # one pass: the audio is ffmpeg's second input, cut at the clip's length
                seconds = ffmpeg.clip_seconds(self.expected, self.fps)
                inputs = ffmpeg.audio_input(self.audio, seconds)
                maps = ["-map", "0:v:0", "-map", "1:a:0", *ffmpeg.audio_output(seconds)]
            self._open_pipe(maps + video, inputs=inputs)
        else:  # the frame count is known only at close: the video goes to a second temporary, muxed then
            self._video_tmp = temp_path_for(self.path)
            self._open_pipe(video, self._video_tmp)

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 RGB frame (no more than the ``frames`` announced)."""
        if self.expected is not None and self.frames >= self.expected:
            raise RenderError(f"{self.path}: more than the {self.expected} frames announced")
        super().append(frame)

    def _after_encode(self) -> None:
        if self.expected is not None and self.frames != self.expected:
            raise RenderError(f"{self.path}: {self.frames} frames written, {self.expected} announced")
        if self._video_tmp is not None:
            ffmpeg.finish_video([self._video_tmp], self._out.tmp, self.frames, self.fps, self.audio)

    def _cleanup(self) -> None:
        if self._video_tmp is not None:
            with contextlib.suppress(OSError):
                os.remove(self._video_tmp)


class GifWriter(_PipeWriter):
    """Animated GIF, looping; each frame gets its own 256-colour palette so the encoder can stream."""

    kind = "gif"

    def __init__(self, path, fps, size):
        super().__init__(path, fps, size)
        vf = ("split[a][b];[a]palettegen=stats_mode=single:reserve_transparent=0[p];"
              "[b][p]paletteuse=new=1:dither=bayer:bayer_scale=4")
        self._open_pipe(["-vf", vf, "-loop", "0", "-f", "gif"])


def save_png(image: np.ndarray, path: str | os.PathLike, compress_level: int = 6) -> None:
    """Write an (H, W, 3|4) uint8 image as PNG, atomically."""
    from PIL import Image

    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise RenderError(f"{os.fspath(path)}: PNG image must be (H, W, 3|4) uint8, got {image.shape} {image.dtype}")
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG", compress_level=compress_level)


class PngWriter(FrameWriter):
    """A single PNG image: exactly one frame."""

    kind = "png"

    def __init__(self, path, fps, size):
        super().__init__(path, fps, size)
        self._frame = None

    def append(self, frame: np.ndarray) -> None:
        """Keep the one frame (a second one is an error: use a %04d pattern for sequences)."""
        frame = self._check_frame(frame)
        if self.frames:
            raise RenderError(f"{self.path}: a .png output holds one frame; use a pattern such as "
                              f"frame_%04d.png for a sequence")
        self._frame = frame.copy()
        self.frames = 1

    def close(self) -> None:
        """Write the PNG to its target path."""
        if self._closed:
            return
        self._closed = True
        if self._frame is None:
            raise RenderError(f"{self.path}: no frame was written")
        save_png(self._frame, self.path)
        self._frame = None

    def abort(self) -> None:
        """Drop the frame; nothing is written."""
        self._closed = True
        self._frame = None


class PngSequenceWriter(FrameWriter):
    """Numbered PNGs from a printf pattern (``frames/f_%04d.png``), written into a hidden temporary folder
    beside them and moved into place at close."""

    kind = "png-sequence"

    def __init__(self, path, fps, size, start_number: int = 0, compress_level: int = 1):
        super().__init__(path, fps, size)
        self.start_number = int(start_number)
        self.compress_level = int(compress_level)
        self._folder, self._pattern = os.path.split(os.path.abspath(self.path))
        # named like every atomic temporary (.NAME.part-PID-XXXX), so the next run removes a killed run's folder
        remove_leftovers(self.path)
        stem = os.path.splitext(self._pattern)[0]
        self._tmpdir = tempfile.mkdtemp(prefix=f".{stem}.part-{os.getpid()}-", dir=self._folder)

    def name(self, index: int) -> str:
        """File name of frame ``index`` (0-based within this clip)."""
        return self._pattern % (self.start_number + index)

    def append(self, frame: np.ndarray) -> None:
        """Write one (H, W, 3) uint8 frame as the next PNG."""
        from PIL import Image

        frame = self._check_frame(frame)
        Image.fromarray(frame).save(os.path.join(self._tmpdir, self.name(self.frames)), format="PNG",
                                    compress_level=self.compress_level)
        self.frames += 1

    def adopt(self, folder: str, count: int) -> None:
        """Take ``count`` PNGs already named by this pattern from ``folder`` (a worker's output) as the next frames."""
        for _ in range(count):
            os.replace(os.path.join(folder, self.name(self.frames)), os.path.join(self._tmpdir, self.name(self.frames)))
            self.frames += 1

    def close(self) -> None:
        """Move every frame into the target folder."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.frames == 0:
                raise RenderError(f"{self.path}: no frames were written")
            written = {self.name(i) for i in range(self.frames)}
            for n in written:
                os.replace(os.path.join(self._tmpdir, n), os.path.join(self._folder, n))
            # the sequence is the whole set: frames an earlier, longer render left are not part of it
            for leftover in Numbered(self.path).existing():
                if os.path.basename(leftover) not in written:
                    with contextlib.suppress(OSError):
                        os.remove(leftover)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def abort(self) -> None:
        """Remove the temporary folder and its frames."""
        self._closed = True
        shutil.rmtree(self._tmpdir, ignore_errors=True)


# ------------------------------------------------------------------------------------- output kinds


@dataclass(frozen=True)
class Kind:
    """One kind of output: the extensions that ask for it, its writer, the ffmpeg encoder it needs."""

    suffixes: tuple[str, ...]
    writer: type[FrameWriter]
    encoder: str | None = None


# kind name -> Kind; a .png whose name holds a %d field is a sequence (see output_kind)
KINDS: dict[str, Kind] = {
    "video": Kind(VIDEO_EXTENSIONS, VideoWriter, "libx264"),
    "gif": Kind((".gif",), GifWriter, "gif"),
    "png": Kind((".png",), PngWriter),
    "png-sequence": Kind((".png",), PngSequenceWriter),
}
SUFFIXES: dict[str, str] = {s: name for name, k in KINDS.items() if name != "png-sequence" for s in k.suffixes}


def unknown_kind(path: str, suffixes) -> ConfigError:
    """The error for an output whose extension names no kind ``suffixes`` knows."""
    ext = os.path.splitext(path)[1].lower()
    return ConfigError(f"output {path}: unknown kind {ext or '(no extension)'}; use one of "
                       f"{', '.join(sorted(suffixes))} or a PNG pattern like frames/f_%04d.png")


def audio_needs_video(path: str) -> ConfigError:
    """The error for an audio track given with an output that is not a video."""
    return ConfigError(f"output {path}: audio needs a video output ({', '.join(VIDEO_EXTENSIONS)})")


def output_kind(path: str | os.PathLike) -> str:
    """What an output path asks for: 'video', 'gif', 'png-sequence' or 'png'; :class:`ConfigError` otherwise."""
    path = os.fspath(path)
    kind = SUFFIXES.get(os.path.splitext(path)[1].lower())
    if kind is None:
        raise unknown_kind(path, SUFFIXES)
    if kind == "png" and FIELD.search(os.path.basename(path)):
        return "png-sequence"
    return kind


@dataclass(frozen=True)
class Target:
    """An output :func:`check_target` found writable: its path, kind, audio track and x264 options.
    Made by hand, it skips those checks (render workers do: their parent checked the output)."""

    path: str
    kind: str
    audio: str | None = None
    crf: int = 18
    preset: str = "veryfast"


def check_target(path: str | os.PathLike, audio: str | os.PathLike | None = None, crf: int = 18,
                 preset: str = "veryfast") -> Target:
    """Decide whether ``path`` can be written: its kind, its folder, the encoder it needs, the x264 options
    (video) and ``audio`` (video only; its first second is decoded). Raises one-line errors; returns the
    :class:`Target` the writers take."""
    path = os.fspath(path)
    kind = output_kind(path)
    if audio is not None and kind != "video":
        raise audio_needs_video(path)
    check_writable_folder(path)
    if kind == "png-sequence":
        try:
            os.path.basename(path) % 0
        except (TypeError, ValueError):
            raise ConfigError(f"output {path}: PNG pattern must contain exactly one %d or %0Nd") from None
    if kind == "video":
        ffmpeg.check_video_options(crf, preset)
    encoder = KINDS[kind].encoder
    if encoder is not None:
        ffmpeg.check_encoder(encoder)
    if audio is not None:
        audio = os.fspath(audio)
        ffmpeg.check_audio(audio)
    return Target(path, kind, audio, int(crf), preset)


def open_writer(path: str | os.PathLike | Target, fps, size: tuple[int, int],
                audio: str | os.PathLike | None = None, crf: int = 18, preset: str = "veryfast",
                frames: int | None = None) -> FrameWriter:
    """A writer for ``path`` chosen by its extension: .mp4/.m4v/.mov/.mkv, .gif, .png, or a %04d .png pattern.

    ``size`` is (width, height), multiples of 16. ``audio`` (video only) is any file ffmpeg reads; ``frames``,
    the clip's frame count if known, lets it be muxed in the encoding pass. A path is checked first
    (:func:`check_target`); a :class:`Target` carries its audio and x264 options, already checked.
    """
    target = path if isinstance(path, Target) else check_target(path, audio=audio, crf=crf, preset=preset)
    try:
        if target.kind == "video":
            return VideoWriter(target.path, fps, size, audio=target.audio, crf=target.crf, preset=target.preset,
                               frames=frames)
        return KINDS[target.kind].writer(target.path, fps, size)
    except FapstreamError:
        raise
    except OSError as e:
        raise RenderError(f"output {target.path}: {e}") from e

