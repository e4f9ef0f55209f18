"""Pictures to track: a video file, an image sequence or a camera, as (time, RGB picture) in order.

:func:`open_video` takes

- any video file FFmpeg reads, decoded with PyAV (the ``track`` extra; FFmpeg's libraries come inside its wheel).
  Each picture's time is its own presentation time, so a variable frame rate is timed as recorded (an AVI, which
  stores none, or a file whose times run backwards, is timed by the pictures' count at its frame rate);
- an image sequence, a pattern with one ``%d`` field (``frames/%04d.png``, numbered from 0 or 1), read with
  imageio at ``fps`` (25 unless given);
- a camera: ``/dev/videoN`` through FFmpeg's ``v4l2`` input.

Pictures larger than ``max_side`` on their longer side are scaled down (by FFmpeg, as they are decoded) to it:
the landmark model works at a few hundred pixels, and a 4K frame would only cost time. What cannot be read is
one :class:`~fapstream.errors.FapstreamError` naming the file (and the frame): not a video, no video stream, a
picture that does not decode, a file that ends before the frames its header states (truncated).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..errors import FapstreamError
from ..util.optional import require
from ..util.text import one_line

MAX_SIDE = 1280  # pixels: longer pictures are scaled down to this
_PATTERN = re.compile(r"%0?\d*d")


@dataclass
class VideoInfo:
    """What a source says about itself before it is read."""

    path: str
    kind: str  # "video", "images" or "camera"
    width: int  # of the pictures as given (before any scaling)
    height: int
    fps: float  # the average (or stated) frame rate
    frames: int | None  # the stated frame count (None: not known)
    scaled: tuple[int, int] | None = None  # (width, height) the pictures are scaled to, when they are


def is_image_pattern(path: str) -> bool:
    """True for an image-sequence pattern (a ``%d`` field)."""
    return bool(_PATTERN.search(os.path.basename(os.fspath(path))))


def is_camera(path: str) -> bool:
    """True for a camera device (``/dev/video0``)."""
    return os.fspath(path).startswith("/dev/video")


def _scaled(width: int, height: int, max_side: int) -> tuple[int, int] | None:
    side = max(width, height)
    if side <= max_side:
        return None
    k = max_side / side
    return max(2, int(round(width * k / 2)) * 2), max(2, int(round(height * k / 2)) * 2)


class VideoSource:
    """A source of pictures (see the module docstring); iterate for (time in seconds, (H, W, 3) uint8 RGB); use as
    a context manager, or call :meth:`close`."""

    def __init__(self, path: str | os.PathLike, fps: float | None = None, max_side: int = MAX_SIDE):
        self.path = os.fspath(path)
        self.max_side = int(max_side)
        self._container = None
        if is_image_pattern(self.path):
            self._open_images(fps)
        else:
            self._open_av(fps)

    # -- opening ----------------------------------------------------------------------------------
    def _open_images(self, fps: float | None) -> None:
        folder = os.path.dirname(self.path) or "."
        if not os.path.isdir(folder):
            raise FapstreamError(f"{self.path}: no such folder {folder}")
        start = next((i for i in (0, 1) if os.path.isfile(self.path % i)), None)
        if start is None:
            raise FapstreamError(f"{self.path}: no picture {self.path % 0} or {self.path % 1} to start the sequence")
        count = 0
        while os.path.isfile(self.path % (start + count)):
            count += 1
        self._start = start
        self._first = first = self._read_image(self.path % start)  # read once: its size, then the first picture
        h, w = first.shape[:2]
        self.info = VideoInfo(self.path, "images", w, h, float(fps or 25.0), count, _scaled(w, h, self.max_side))

    def _open_av(self, fps: float | None) -> None:
        av = require("av", "track", "reading video", "PyAV")
        camera = is_camera(self.path)
        if not camera and not os.path.isfile(self.path):
            raise FapstreamError(f"{self.path}: no such file")
        try:
            self._container = av.open(self.path, format="v4l2" if camera else None)
        except (av.FFmpegError, OSError, ValueError) as e:
            what = "a camera FFmpeg can open" if camera else "a video FFmpeg can read"
            raise FapstreamError(f"{self.path}: not {what} ({one_line(str(e))})") from None
        if not self._container.streams.video:
            self.close()
            raise FapstreamError(f"{self.path}: has no video stream (expected a video)")
        stream = self._container.streams.video[0]
        stream.thread_type = "AUTO"
        self._stream = stream
        rate = fps or (float(stream.average_rate) if stream.average_rate else None) or \
            (float(stream.guessed_rate) if stream.guessed_rate else None) or 25.0
        w, h = int(stream.codec_context.width), int(stream.codec_context.height)
        if w <= 0 or h <= 0:
            self.close()
            raise FapstreamError(f"{self.path}: its video stream has no picture size (expected a video)")
        self.info = VideoInfo(self.path, "camera" if camera else "video", w, h, float(rate),
                              int(stream.frames) or None, _scaled(w, h, self.max_side))

    # -- reading ----------------------------------------------------------------------------------
    def _read_image(self, path: str) -> np.ndarray:
        import imageio.v3 as iio

        try:
            img = np.asarray(iio.imread(path))
        except Exception as e:  # noqa: BLE001 - any reader failure is this one line
            raise FapstreamError(f"{path}: not a picture imageio can read ({one_line(str(e))})") from None
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] not in (3, 4):
            raise FapstreamError(f"{path}: expected an RGB picture, got an array of shape {img.shape}")
        if img.dtype != np.uint8:
            img = np.clip(img.astype(np.float64) / (np.iinfo(img.dtype).max if img.dtype.kind in "ui" else 1.0)
                          * 255.0 + 0.5, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(img[:, :, :3])

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        if self.info.kind == "images":
            yield from self._iter_images()
        else:
            yield from self._iter_av()

    def _iter_images(self) -> Iterator[tuple[float, np.ndarray]]:
        from PIL import Image

        for i in range(self.info.frames or 0):
            img = self._first if i == 0 else self._read_image(self.path % (self._start + i))
            if self.info.scaled:
                img = np.asarray(Image.fromarray(img).resize(self.info.scaled, Image.BILINEAR))
            yield i / self.info.fps, img

    def _iter_av(self) -> Iterator[tuple[float, np.ndarray]]:
        import av

        n, t0, last = 0, None, None
        size = self.info.scaled or (None, None)
        # AVI stores no presentation times (what PyAV gives there is guessed, out of order around B-frames): its
        # pictures are timed by their count; so is any file whose times run backwards, from that picture on
        counted = self._container.format.name == "avi"
        try:
            for frame in self._container.decode(self._stream):
                t = None if counted else frame.time
                if t is not None and last is not None and float(t) - t0 <= last:
                    counted, t = True, None
                t = (t0 or 0.0) + n / self.info.fps if t is None else float(t)
                t0 = t if t0 is None else t0
                last = t - t0
                rgb = frame.to_ndarray(format="rgb24", width=size[0], height=size[1])
                yield t - t0, rgb
                n += 1
        except av.FFmpegError as e:
            raise FapstreamError(f"{self.path}: frame {n} does not decode ({one_line(str(e))})") from None
        stated = self.info.frames
        if self.info.kind == "video" and stated and n < stated - 1:
            raise FapstreamError(f"{self.path}: ends after {n} of the {stated} frames its header states "
                                 "(a truncated file?)")
        if n == 0:
            raise FapstreamError(f"{self.path}: holds no picture that decodes")

    def close(self) -> None:
        """Release the file or device."""
        if self._container is not None:
            self._container.close()
            self._container = None

    def __enter__(self) -> "VideoSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_video(path: str | os.PathLike, fps: float | None = None, max_side: int = MAX_SIDE) -> VideoSource:
    """A :class:`VideoSource` for a video file, an image-sequence pattern or a camera device."""
    return VideoSource(path, fps=fps, max_side=max_side)
