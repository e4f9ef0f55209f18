"""Frame writers: MP4 (libx264), animated GIF, PNG sequence and single PNG, chosen by the output path.

Video and GIF frames stream through a pipe into imageio-ffmpeg's bundled ffmpeg, so memory does not grow
with clip length. Every output is written under a temporary name in the target folder and renamed only
when it is complete (:mod:`fapstream.util.atomic`): an interrupted or failed render leaves nothing at the target.
An audio track is muxed in at the end, when the frame count is known, padded with silence or cut so that
it lasts exactly frames / fps; only that much of it is read, and checking it up front decodes one second,
so a track hours long costs no more than the clip.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import queue
import re
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ..util.atomic import atomic_path, check_writable_folder, remove_leftovers, temp_path_for
from ..errors import ConfigError, FapstreamError, RenderError
from .settings import check_size

log = logging.getLogger("fapstream.render")

VIDEO_EXTENSIONS = (".mp4", ".m4v", ".mov", ".mkv")
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
_PATTERN = re.compile(r"%0?(\d*)d")


# ---------------------------------------------------------------------------------------------- ffmpeg


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary: $FAPSTREAM_FFMPEG if set, else the one bundled with imageio-ffmpeg."""
    exe = os.environ.get("FAPSTREAM_FFMPEG")
    if exe:
        return exe
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as e:
        found = shutil.which("ffmpeg")
        if found:
            return found
        raise RenderError(f"no ffmpeg found (imageio-ffmpeg: {e}); install imageio-ffmpeg or set FAPSTREAM_FFMPEG")


def _run(args: list[str], what: str) -> subprocess.CompletedProcess:
    try:
        proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", *args], capture_output=True, text=True)
    except OSError as e:
        raise RenderError(f"{what}: cannot run ffmpeg: {e}") from e
    if proc.returncode != 0:
        raise RenderError(f"{what}: ffmpeg failed: {_tail(proc.stderr)}")
    return proc


def _tail(text: str, lines: int = 6) -> str:
    kept = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return " | ".join(kept[-lines:]) or "(no message)"


@functools.lru_cache(maxsize=None)
def _encoders(exe: str) -> frozenset[str]:
    out = subprocess.run([exe, "-hide_banner", "-nostdin", "-encoders"], capture_output=True, text=True).stdout
    names = set()
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and len(parts[0]) == 6 and parts[0][0] in "VAS":
            names.add(parts[1])
    return frozenset(names)


def check_encoder(codec: str) -> None:
    """Raise :class:`RenderError` now if ffmpeg has no encoder named ``codec``."""
    exe = ffmpeg_exe()
    try:
        available = _encoders(exe)
    except OSError as e:
        raise RenderError(f"cannot run ffmpeg ({exe}): {e}") from e
    if codec not in available:
        raise RenderError(f"ffmpeg ({exe}) has no {codec} encoder; install an ffmpeg built with it "
                          f"(imageio-ffmpeg's bundled binary has libx264) or set FAPSTREAM_FFMPEG")


# seconds of audio check_audio decodes: enough to prove ffmpeg reads an audio stream, independent of its length
AUDIO_PROBE_SECONDS = 1.0
_DURATION = re.compile(r"^\s*Duration:\s*(\d+):(\d\d):(\d\d(?:\.\d+)?)", re.MULTILINE)


def check_audio(path: str | os.PathLike) -> float | None:
    """Prove ffmpeg decodes the first audio stream of ``path`` (its first second only); return the duration the file states, or None."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise RenderError(f"audio {path}: no such file")
    # input -t: the demuxer stops after the probe, so a 10-hour track costs what a 1-second one does;
    # the default log level keeps the input summary, whose Duration line is the stated length
    proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-t", f"{AUDIO_PROBE_SECONDS:g}",
                           "-i", path, "-map", "0:a:0", "-f", "null", "-"], capture_output=True)
    messages = proc.stderr.decode("utf-8", "replace")
    if proc.returncode != 0:
        raise RenderError(f"audio {path}: ffmpeg cannot read an audio stream from it: {_tail(messages)}")
    m = _DURATION.search(messages)
    return None if m is None else int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3))


def fps_fraction(fps) -> Fraction:
    """The frame rate as an exact fraction (29.97 -> 2997/100); :class:`ConfigError` if not positive and finite."""
    try:
        f = Fraction(fps) if isinstance(fps, (int, Fraction, str)) else Fraction(float(fps)).limit_denominator(1001000)
    except (TypeError, ValueError, ZeroDivisionError):
        raise ConfigError(f"fps {fps!r} is not a number") from None
    if not f > 0 or (isinstance(fps, float) and not math.isfinite(fps)) or f > 1000:
        raise ConfigError(f"fps {fps!r} must be positive (and at most 1000)")
    return f


# --------------------------------------------------------------------------------------------- writers


# extension -> output kind; a .png whose name holds a %d field is a sequence (see output_kind)
KINDS = {**{ext: "video" for ext in VIDEO_EXTENSIONS}, ".gif": "gif", ".png": "png"}


def output_kind(path: str | os.PathLike) -> str:
    """What an output path asks for: 'video', 'gif', 'png-sequence' or 'png'; :class:`ConfigError` otherwise."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    kind = KINDS.get(ext)
    if kind is None:
        raise ConfigError(f"output {path}: unknown kind {ext or '(no extension)'}; use one of "
                          f"{', '.join(VIDEO_EXTENSIONS)}, .gif, .png or a PNG pattern like frames/f_%04d.png")
    if kind == "png" and _PATTERN.search(os.path.basename(path)):
        return "png-sequence"
    return kind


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


class _FFmpegPipe:
    """An ffmpeg process fed raw RGB frames on stdin by a background thread, so rendering the next frame
    overlaps handing this one to the encoder. At most ``QUEUE_FRAMES`` frames wait: memory stays flat.
    ffmpeg's messages go to a temporary file (an unread stderr pipe could fill and stall it)."""

    QUEUE_FRAMES = 3

    def __init__(self, what: str, size: tuple[int, int], fps: Fraction, output_args: list[str]):
        self.what = what
        w, h = size
        self._log = tempfile.TemporaryFile()
        args = [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y",
                "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-framerate", str(fps), "-i", "pipe:0",
                *output_args]
        try:
            self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log)
        except OSError as e:
            self._log.close()
            raise RenderError(f"{what}: cannot start ffmpeg: {e}") from e
        try:  # a pipe that holds a whole frame lets the writer thread hand it over without waiting (Linux)
            import fcntl

            fcntl.fcntl(self.proc.stdin.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        except (ImportError, OSError):
            pass
        self._queue: queue.Queue = queue.Queue(maxsize=self.QUEUE_FRAMES)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._pump, name="fapstream-ffmpeg-writer", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self.proc.stdin.write(item)
                except (BrokenPipeError, OSError, ValueError) as e:
                    self._error = e

    def _messages(self) -> str:
        self._log.seek(0)
        return _tail(self._log.read().decode("utf-8", "replace"))

    def _failed(self) -> RenderError:
        self.proc.wait()
        return RenderError(f"{self.what}: ffmpeg stopped: {self._messages()}")

    def write(self, data: bytes) -> None:
        """Queue one frame's bytes (the caller must not reuse ``data``)."""
        if self._error is not None or self.proc.poll() is not None:
            raise self._failed()
        self._queue.put(data)

    def finish(self) -> None:
        """Send what is queued, close ffmpeg's input and wait for it to finish the file."""
        self._queue.put(None)
        self._thread.join()
        if self._error is not None:
            raise self._failed()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        code = self.proc.wait()
        msg = self._messages() if code else ""
        self._log.close()
        if code:
            raise RenderError(f"{self.what}: ffmpeg failed (exit {code}): {msg}")

    def kill(self) -> None:
        """Stop ffmpeg now, dropping queued frames."""
        if self._error is None:
            self._error = RenderError("aborted")
        try:
            self.proc.kill()
        except OSError:
            pass
        while self._thread.is_alive():
            try:
                self._queue.put(None, timeout=0.1)
            except queue.Full:
                continue
            self._thread.join(1.0)
        try:
            self.proc.stdin.close()
        except (OSError, ValueError):
            pass
        self.proc.wait()
        if not self._log.closed:
            self._log.close()


def x264_args(crf: int, preset: str, container: str) -> list[str]:
    """ffmpeg output options for an H.264 yuv420p stream tagged BT.709 (what players expect)."""
    args = ["-c:v", "libx264", "-preset", preset, "-crf", str(int(crf)),
            "-vf", "scale=out_color_matrix=bt709:out_range=tv,format=yuv420p",
            "-colorspace", "bt709", "-color_primaries", "bt709", "-color_trc", "bt709", "-color_range", "tv"]
    if container in (".mp4", ".m4v", ".mov"):
        args += ["-movflags", "+faststart"]
    return args


def check_video_options(crf, preset) -> None:
    """Validate the x264 quality options; :class:`ConfigError` naming the wrong one."""
    if not isinstance(crf, (int, np.integer)) or not 0 <= int(crf) <= 51:
        raise ConfigError(f"crf {crf!r} must be an integer 0..51 (0 is lossless, 18 visually lossless)")
    if preset not in PRESETS:
        raise ConfigError(f"preset {preset!r}: choose one of {', '.join(PRESETS)}")


class _PipeWriter(FrameWriter):
    """A writer that streams frames into one ffmpeg process writing a temporary beside the target."""

    def _open_pipe(self, output_args: list[str], target: str | None = None) -> None:
        """Start ffmpeg writing ``target`` (default: the atomic temporary of the output)."""
        self._out = _Atomic(self.path)
        try:
            self._pipe = _FFmpegPipe(self.path, (self.width, self.height), self.fps,
                                     output_args + [target or self._out.tmp])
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
    """H.264 (libx264, yuv420p) video; an optional audio track is fitted to the video's length at close."""

    kind = "video"

    def __init__(self, path, fps, size, audio=None, crf: int = 18, preset: str = "veryfast"):
        super().__init__(path, fps, size)
        check_video_options(crf, preset)
        check_encoder("libx264")
        self.audio = None if audio is None else os.fspath(audio)
        if self.audio is not None:
            check_audio(self.audio)
        self.crf, self.preset = int(crf), preset
        container = os.path.splitext(self.path)[1].lower()
        # with audio the video goes to a second temporary first: muxing needs the final frame count
        audio_tmp = temp_path_for(self.path) if self.audio else None
        self._open_pipe(x264_args(self.crf, self.preset, container), audio_tmp)
        self._video_tmp = audio_tmp or self._out.tmp

    def _after_encode(self) -> None:
        if self.audio:
            finish_video([self._video_tmp], self._out.tmp, self.frames, self.fps, self.audio)

    def _cleanup(self) -> None:
        if self._video_tmp != self._out.tmp:
            try:
                os.remove(self._video_tmp)
            except OSError:
                pass


def finish_video(inputs: list[str], output: str, frames: int, fps: Fraction, audio: str | None = None,
                 audio_bitrate: str = "160k") -> None:
    """Join H.264 ``inputs`` without re-encoding (concat demuxer) into ``output``, adding ``audio`` fitted to
    exactly ``frames / fps`` seconds (silence-padded or cut)."""
    container = os.path.splitext(output)[1].lower()
    if len(inputs) == 1:
        args = ["-i", inputs[0]]
    else:
        listing = output + ".txt"
        with open(listing, "w") as f:
            for p in inputs:
                f.write("file '" + os.path.abspath(p).replace("'", "'\\''") + "'\n")
        args = ["-f", "concat", "-safe", "0", "-i", listing]
    duration = f"{float(frames / fps):.6f}"
    if audio:
        # the input -t stops reading the audio at the clip's length (a long track is never decoded whole);
        # apad then fills a short one and the output -t cuts both streams to exactly frames / fps
        args += ["-t", duration, "-i", audio, "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac",
                 "-b:a", audio_bitrate, "-af", "apad", "-t", duration]
    else:
        args += ["-map", "0:v:0", "-c", "copy"]
    if container in (".mp4", ".m4v", ".mov"):
        args += ["-movflags", "+faststart"]
    if container in VIDEO_EXTENSIONS:
        args += ["-f", {".mkv": "matroska", ".mov": "mov"}.get(container, "mp4")]
    try:
        _run(["-loglevel", "error", "-y", *args, output], f"{output}: joining video")
    finally:
        if len(inputs) > 1:
            try:
                os.remove(output + ".txt")
            except OSError:
                pass


class GifWriter(_PipeWriter):
    """Animated GIF, looping; each frame gets its own 256-colour palette so the encoder can stream."""

    kind = "gif"

    def __init__(self, path, fps, size):
        super().__init__(path, fps, size)
        check_encoder("gif")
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
        check_writable_folder(self.path)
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
        check_writable_folder(self.path)
        self.start_number = int(start_number)
        self.compress_level = int(compress_level)
        self._folder, self._pattern = os.path.split(os.path.abspath(self.path))
        try:
            self._pattern % 0
        except (TypeError, ValueError):
            raise ConfigError(f"output {self.path}: PNG pattern must contain exactly one %d or %0Nd") from None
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
        for i in range(count):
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
            for n in os.listdir(self._folder):
                if n not in written and _pattern_regex(self._pattern).fullmatch(n):
                    with contextlib.suppress(OSError):
                        os.remove(os.path.join(self._folder, n))
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def abort(self) -> None:
        """Remove the temporary folder and its frames."""
        self._closed = True
        shutil.rmtree(self._tmpdir, ignore_errors=True)


def _pattern_regex(pattern: str) -> "re.Pattern":
    """The file names a printf pattern such as ``f_%04d.png`` produces, as a regular expression."""
    m = _PATTERN.search(pattern)
    return re.compile(re.escape(pattern[: m.start()]) + r"\d+" + re.escape(pattern[m.end():]))


WRITERS = {"video": VideoWriter, "gif": GifWriter, "png-sequence": PngSequenceWriter, "png": PngWriter}


def open_writer(path: str | os.PathLike, fps, size: tuple[int, int], audio: str | os.PathLike | None = None,
                crf: int = 18, preset: str = "veryfast") -> FrameWriter:
    """A writer for ``path`` chosen by its extension: .mp4/.m4v/.mov/.mkv, .gif, .png, or a %04d .png pattern.

    ``size`` is (width, height), multiples of 16. ``audio`` (video only) is any file ffmpeg reads. All
    checks (size, codec, audio, folder) happen here, before any frame is rendered.
    """
    kind = output_kind(path)
    check_size(*size)
    if audio is not None and kind != "video":
        raise ConfigError(f"output {os.fspath(path)}: audio needs a video output ({', '.join(VIDEO_EXTENSIONS)})")
    try:
        if kind == "video":
            return VideoWriter(path, fps, size, audio=audio, crf=crf, preset=preset)
        return WRITERS[kind](path, fps, size)
    except FapstreamError:
        raise
    except OSError as e:
        raise RenderError(f"output {os.fspath(path)}: {e}") from e


# ---------------------------------------------------------------------------------------------- probing


@dataclass(frozen=True)
class MediaInfo:
    """What a video file holds: frame count, frame rate, size, and stream durations in seconds."""

    frames: int
    fps: Fraction
    width: int
    height: int
    video_duration: float
    audio_duration: float | None  # None when there is no audio stream
    codec: str
    pix_fmt: str


def probe_media(path: str | os.PathLike) -> MediaInfo:
    """Inspect a video by decoding it with ffmpeg (exact frame count and audio length; no ffprobe needed)."""
    path = os.fspath(path)
    header = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", path], capture_output=True,
                            text=True).stderr
    line = next((ln for ln in header.splitlines() if re.search(r"Stream #.*: Video: ", ln)), None)
    if line is None:
        raise RenderError(f"{path}: no video stream found: {_tail(header)}")
    desc = line.split(": Video: ", 1)[1]
    codec = re.split(r"[\s,]", desc)[0]
    pix_fmt = re.split(r"[,(]", desc.split(", ")[1])[0].strip() if ", " in desc else "?"
    size = re.search(r", (\d+)x(\d+)", desc)
    width, height = (int(size.group(1)), int(size.group(2))) if size else (0, 0)
    rate = re.search(r"([\d.]+k?) (?:fps|tbr)", desc)
    counted = _run(["-i", path, "-map", "0:v:0", "-f", "null", "-progress", "pipe:1", "-nostats", "-"],
                   f"{path}: counting frames").stdout
    frames = int(re.findall(r"^frame=(\d+)", counted, re.MULTILINE)[-1])
    fps = Fraction(0)
    if rate:
        r = rate.group(1)
        fps = fps_fraction(float(r[:-1]) * 1000 if r.endswith("k") else r)
    audio_duration = None
    if re.search(r"Stream #\S+.*?: Audio:", header):
        pcm = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-i", path, "-map", "0:a:0",
                              "-f", "s16le", "-ac", "1", "-ar", "48000", "-"], capture_output=True).stdout
        audio_duration = len(pcm) / 2 / 48000.0
    return MediaInfo(frames=frames, fps=fps, width=width, height=height,
                     video_duration=float(frames / fps) if fps else 0.0, audio_duration=audio_duration,
                     codec=codec, pix_fmt=pix_fmt)


def read_video_frames(path: str | os.PathLike) -> np.ndarray:
    """(N, H, W, 3) uint8: every frame of a video or GIF, decoded to RGB (for tests and small clips)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(os.fspath(path), pix_fmt="rgb24")
    meta = next(gen)
    w, h = meta["size"]
    return np.stack([np.frombuffer(buf, np.uint8).reshape(h, w, 3) for buf in gen])
