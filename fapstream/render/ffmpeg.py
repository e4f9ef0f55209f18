"""ffmpeg: finding it, launching it, asking it what it can encode, probing audio, encoding and joining video.

The binary is imageio-ffmpeg's (:func:`imageio_ffmpeg.get_ffmpeg_exe`, which honours ``$IMAGEIO_FFMPEG_EXE``)
unless ``$FAPSTREAM_FFMPEG`` names another. Every launch goes through this module, and what one launch tells
(the version banner, the encoder list) is kept for the rest of the process: a play with audio starts ffmpeg
three times (the encoder list, the audio probe, the encoding pass that muxes the audio too).
"""

from __future__ import annotations

import functools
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
from typing import Sequence

import numpy as np

from ..errors import ConfigError, RenderError

PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
# video container extension -> ffmpeg muxer
CONTAINERS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mov", ".mkv": "matroska"}
VIDEO_EXTENSIONS = tuple(CONTAINERS)
FASTSTART = (".mp4", ".m4v", ".mov")  # containers whose index moves to the front, so players start at once
AUDIO_BITRATE = "160k"


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary: $FAPSTREAM_FFMPEG if set, else imageio-ffmpeg's (which honours
    $IMAGEIO_FFMPEG_EXE), else one on the PATH."""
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
        raise RenderError(f"no ffmpeg found (imageio-ffmpeg: {e}); install imageio-ffmpeg or set "
                          "FAPSTREAM_FFMPEG") from None


def run(args: list[str], what: str) -> subprocess.CompletedProcess:
    """Run ffmpeg with ``args`` to completion; :class:`RenderError` naming ``what`` if it fails."""
    try:
        proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", *args], capture_output=True, text=True)
    except OSError as e:
        raise RenderError(f"{what}: cannot run ffmpeg: {e}") from e
    if proc.returncode != 0:
        raise RenderError(f"{what}: ffmpeg failed: {tail(proc.stderr)}")
    return proc


def tail(text: str, lines: int = 6) -> str:
    """The last non-empty lines of ffmpeg's messages, on one line."""
    kept = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return " | ".join(kept[-lines:]) or "(no message)"


# ------------------------------------------------------------------------------------ what ffmpeg has


@dataclass(frozen=True)
class FFmpegInfo:
    """What one ``ffmpeg -encoders`` tells: the version (from its banner) and the encoder names."""

    version: str | None
    encoders: frozenset[str]


@functools.lru_cache(maxsize=None)
def ffmpeg_info(exe: str) -> FFmpegInfo:
    """The version and encoders of ``exe``, from one launch kept for the life of the process."""
    proc = subprocess.run([exe, "-nostdin", "-encoders"], capture_output=True, text=True)
    names = set()
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and len(parts[0]) == 6 and parts[0][0] in "VAS":
            names.add(parts[1])
    # the banner's first line: "ffmpeg version N-... Copyright (c) ..."
    banner = (proc.stderr or "").split("\n", 1)[0].split(" ")
    version = banner[2] if len(banner) > 2 and banner[1] == "version" else None
    return FFmpegInfo(version, frozenset(names))


def _encoders(exe: str) -> frozenset[str]:
    return ffmpeg_info(exe).encoders


def ffmpeg_version() -> str | None:
    """The ffmpeg version (as its banner says it), None if ffmpeg cannot be run."""
    try:
        return ffmpeg_info(ffmpeg_exe()).version
    except (OSError, RenderError):
        return None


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


def check_video_options(crf, preset) -> None:
    """Validate the x264 quality options; :class:`ConfigError` naming the wrong one."""
    if not isinstance(crf, (int, np.integer)) or not 0 <= int(crf) <= 51:
        raise ConfigError(f"crf {crf!r} must be an integer 0..51 (0 is lossless, 18 visually lossless)")
    if preset not in PRESETS:
        raise ConfigError(f"preset {preset!r}: choose one of {', '.join(PRESETS)}")


def x264_args(crf: int, preset: str, container: str) -> list[str]:
    """ffmpeg output options for an H.264 yuv420p stream tagged BT.709 (what players expect)."""
    args = ["-c:v", "libx264", "-preset", preset, "-crf", str(int(crf)),
            "-vf", "scale=out_color_matrix=bt709:out_range=tv,format=yuv420p",
            "-colorspace", "bt709", "-color_primaries", "bt709", "-color_trc", "bt709", "-color_range", "tv"]
    if container in FASTSTART:
        args += ["-movflags", "+faststart"]
    return args


# ------------------------------------------------------------------------------------------- audio

# seconds of audio check_audio decodes: enough to prove ffmpeg reads an audio stream, independent of its length
AUDIO_PROBE_SECONDS = 1.0
_DURATION = re.compile(r"^\s*Duration:\s*(\d+):(\d\d):(\d\d(?:\.\d+)?)", re.MULTILINE)


def check_audio(path: str | os.PathLike) -> float | None:
    """Prove ffmpeg decodes the first audio stream of ``path`` (its first second only); return the duration the
    file states, or None."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise RenderError(f"audio {path}: no such file")
    # input -t: the demuxer stops after the probe, so a 10-hour track costs what a 1-second one does;
    # the default log level keeps the input summary, whose Duration line is the stated length
    proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-t", f"{AUDIO_PROBE_SECONDS:g}",
                           "-i", path, "-map", "0:a:0", "-f", "null", "-"], capture_output=True)
    messages = proc.stderr.decode("utf-8", "replace")
    if proc.returncode != 0:
        raise RenderError(f"audio {path}: ffmpeg cannot read an audio stream from it: {tail(messages)}")
    m = _DURATION.search(messages)
    return None if m is None else int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3))


def audio_input(audio: str, seconds: str) -> list[str]:
    """Input options for an audio track read only as far as ``seconds`` (a long track is never decoded whole)."""
    return ["-t", seconds, "-i", audio]


def audio_output(seconds: str, bitrate: str = AUDIO_BITRATE) -> list[str]:
    """Output options that encode the audio as AAC, pad a short track with silence and cut every stream to
    exactly ``seconds``."""
    return ["-c:a", "aac", "-b:a", bitrate, "-af", "apad", "-t", seconds]


def clip_seconds(frames: int, fps: Fraction) -> str:
    """``frames / fps`` as ffmpeg's duration text."""
    return f"{float(frames / fps):.6f}"


def fps_fraction(fps) -> Fraction:
    """The frame rate as an exact fraction (29.97 -> 2997/100); :class:`ConfigError` if not positive and finite."""
    try:
        f = Fraction(fps) if isinstance(fps, (int, Fraction, str)) else Fraction(float(fps)).limit_denominator(1001000)
    except (TypeError, ValueError, ZeroDivisionError):
        raise ConfigError(f"fps {fps!r} is not a number") from None
    if not f > 0 or (isinstance(fps, float) and not math.isfinite(fps)) or f > 1000:
        raise ConfigError(f"fps {fps!r} must be positive (and at most 1000)")
    return f


# ----------------------------------------------------------------------------------- encoding pipe


class FFmpegPipe:
    """An ffmpeg process fed raw RGB frames on stdin by a background thread, so rendering the next frame
    overlaps handing this one to the encoder. At most ``QUEUE_FRAMES`` frames wait: memory stays flat.
    ``inputs`` are further inputs after the frames (input 1 on: an audio track). ffmpeg's messages go to a
    temporary file (an unread stderr pipe could fill and stall it)."""

    QUEUE_FRAMES = 3

    def __init__(self, what: str, size: tuple[int, int], fps: Fraction, output_args: list[str],
                 inputs: Sequence[str] = ()):
        self.what = what
        w, h = size
        self._log = tempfile.TemporaryFile()
        args = [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y",
                "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-framerate", str(fps), "-i", "pipe:0",
                *inputs, *output_args]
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
        return tail(self._log.read().decode("utf-8", "replace"))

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


def finish_video(inputs: list[str], output: str, frames: int, fps: Fraction, audio: str | None = None,
                 audio_bitrate: str = AUDIO_BITRATE) -> None:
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
    if audio:
        seconds = clip_seconds(frames, fps)
        args += [*audio_input(audio, seconds), "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy",
                 *audio_output(seconds, audio_bitrate)]
    else:
        args += ["-map", "0:v:0", "-c", "copy"]
    if container in FASTSTART:
        args += ["-movflags", "+faststart"]
    if container in CONTAINERS:
        args += ["-f", CONTAINERS[container]]
    try:
        run(["-loglevel", "error", "-y", *args, output], f"{output}: joining video")
    finally:
        if len(inputs) > 1:
            try:
                os.remove(output + ".txt")
            except OSError:
                pass


def count_frames(path: str | os.PathLike) -> int:
    """The exact number of video frames in ``path`` (decodes it: :func:`imageio_ffmpeg.count_frames_and_secs`)."""
    import imageio_ffmpeg

    path = os.fspath(path)
    try:
        return imageio_ffmpeg.count_frames_and_secs(path)[0]
    except (RuntimeError, OSError) as e:
        raise RenderError(f"{path}: counting frames: {tail(str(e))}") from None
