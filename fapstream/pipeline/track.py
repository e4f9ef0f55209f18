"""A video tracked into an MPEG-4 FAP stream, and what follows: the stream written, a report, an overlay video
of what was tracked, and the stream played on a face (video of a person in, their expressions on another face
out).

:func:`track_video` checks every output before any work (none may be the video or another output; each one's
folder writable), tracks the source a picture at a time (:mod:`fapstream.track.tracker`), hands each frame to
``on_frame`` as soon as it is known (a live sender), and writes at the end: the ``.fap`` (``fap``, or a ``.fap``
``output``), the JSON report, the overlay (drawn while tracking, committed at the end) and the play of a player
``output``. A failure anywhere leaves nothing at any output path.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import FapstreamError
from ..mpeg4.fapfile import FapFrame, write_fap
from ..render.writers import VideoWriter
from ..util.atomic import check_writable_folder, temporary_run_folder
from ..util.jsonio import write_json
from ..util.paths import check_distinct
from ..util.signals import stop_on_interrupt
from .options import PlayOptions
from .outputs import is_fap_path
from .play import PlayResult, write_and_play
from .prepare import prepare

__all__ = ["TrackDone", "draw_overlay", "track_video"]


@dataclass(frozen=True)
class TrackDone:
    """What :func:`track_video` wrote: the stream (None when it lived in a folder of its own), the report, the
    play of a player output (None without one)."""

    fap: str | None
    report: dict
    play: PlayResult | None


def draw_overlay(rgb: np.ndarray, landmarks: np.ndarray | None, label: str) -> np.ndarray:
    """The picture with FaceMesh's landmarks (small, cyan), the MPEG-4 FPs' landmarks (red) and ``label`` drawn."""
    from PIL import Image, ImageDraw

    from ..track.fdp import LANDMARK_OF_FP

    img = Image.fromarray(rgb)
    draw = ImageDraw.Draw(img)
    if landmarks is not None:
        r = max(1.0, rgb.shape[1] / 640)
        for x, y, _ in landmarks:
            draw.ellipse((x - 0.6 * r, y - 0.6 * r, x + 0.6 * r, y + 0.6 * r), fill=(60, 210, 255))
        for k in LANDMARK_OF_FP.values():
            x, y = landmarks[k, :2]
            draw.ellipse((x - 1.8 * r, y - 1.8 * r, x + 1.8 * r, y + 1.8 * r), fill=(255, 40, 40))
    draw.text((6, 4), label, fill=(255, 255, 0) if landmarks is not None else (255, 80, 80))
    return np.asarray(img)


def track_video(video: str | os.PathLike, output: str | os.PathLike | None = None, *,
                fap: str | os.PathLike | None = None, report: str | os.PathLike | None = None,
                overlay: str | os.PathLike | None = None, options: PlayOptions | None = None,
                neutral_frame: int | None = None, cutoff: float | None = None, fps: float | None = None,
                max_side: int | None = None, on_frame: Callable[[FapFrame, float], None] | None = None,
                on_end: Callable[[], None] | None = None, progress: Callable[[int], None] | None = None) -> TrackDone:
    """Track ``video`` (a file, an image pattern ``frames/%04d.png`` or ``/dev/videoN``) into a FAP stream.

    ``output``: a ``.fap`` to write the stream to, or any player output (``clip.mp4``, ``.glb``, ...) to play it
    to with ``options`` (the face: ``options.bank``); ``fap`` also keeps the stream; ``report``: the JSON
    report; ``overlay``: a video of the pictures with what was tracked drawn. ``neutral_frame``: the picture
    (from 0) of the face at rest (default: found); ``cutoff``: the One-Euro filter's cut-off at rest in Hz (0:
    off; default :data:`~fapstream.track.tracker.DEFAULT_CUTOFF`); ``fps``: the frame rate of an image sequence
    (a video's is its own); ``max_side``: the longest side pictures are scaled down to. ``on_frame(frame, fps)``
    gets each frame as it is tracked, and ``on_end()`` is called after the last one, before anything is written (a
    live sender finishes there: if it fails, nothing is written); ``progress(pictures)`` is called as pictures are
    read. A camera is read until Ctrl-C, which ends it cleanly: what was tracked is written."""
    from ..mpeg4.timeline import check_fps
    from ..track.tracker import DEFAULT_CUTOFF, Tracker, track_frames
    from ..track.tracker import report as make_report
    from ..track.video import MAX_SIDE, is_camera, is_image_pattern, open_video

    video = os.fspath(video)
    outputs = {"output": output, "fap": fap, "report": report, "overlay": overlay}
    outputs = {k: os.fspath(v) for k, v in outputs.items() if v is not None}
    if not outputs and on_frame is None:
        raise FapstreamError("nothing to write: give an output (a .fap or a player output), a report or an overlay")
    check_distinct({} if is_camera(video) else {"video": video}, outputs)
    for path in outputs.values():
        check_writable_folder(path)
    if neutral_frame is not None and (isinstance(neutral_frame, bool) or int(neutral_frame) < 0):
        raise FapstreamError(f"neutral frame {neutral_frame!r}: expected a picture number >= 0")
    if fps is not None:
        if not is_image_pattern(video):
            raise FapstreamError(f"fps {fps!r}: the frame rate of an image sequence; {video} is timed by its own "
                                 "pictures' times")
        check_fps(fps)
    cutoff = DEFAULT_CUTOFF if cutoff is None else float(cutoff)
    if not (np.isfinite(cutoff) and cutoff >= 0):
        raise FapstreamError(f"filter cut-off {cutoff!r}: expected a frequency >= 0 Hz (0: no filter)")

    player = output is not None and not is_fap_path(output)
    with contextlib.ExitStack() as stack:
        folder = stack.enter_context(temporary_run_folder("track"))
        if player:  # the face, the options and the output are checked now, not after a long video is tracked
            blank = os.path.join(folder, "check.fap")
            write_fap(blank, [FapFrame.from_values(0, {})], 25.0)
            prepare(blank, options, output=os.fspath(output), render=False,
                    inputs={} if is_camera(video) else {"video": video})
        source = stack.enter_context(open_video(video, fps=fps, max_side=max_side or MAX_SIDE))
        info = source.info
        tracker = Tracker(info.fps, neutral_frame=neutral_frame, cutoff=cutoff or None)
        stack.callback(tracker.close)
        writer = None
        if overlay:
            w, h = info.scaled or (info.width, info.height)
            # the video writer takes multiples of 16: the pictures are padded on the right and below
            writer = VideoWriter(overlay, info.fps, (-(-w // 16) * 16, -(-h // 16) * 16))
            stack.callback(lambda: writer.abort() if writer is not None else None)
        pictures = {}  # picture index -> RGB, kept for the overlay until the picture's frame is known
        frames, rows = [], []

        # a camera has no end: Ctrl-C ends it, and what was tracked is written
        stop = stack.enter_context(stop_on_interrupt(info.kind == "camera"))

        def source_pictures():
            for i, (t, rgb) in enumerate(source):
                if stop.is_set():
                    break
                if writer is not None:
                    pictures[i] = rgb
                if progress is not None:
                    progress(i + 1)
                yield t, rgb

        for tf in track_frames(source_pictures(), tracker):
            if writer is not None:
                rgb = pictures.pop(tf.index)
                label = f"{tf.index}  frame {tf.frame.number if tf.frame else '-'}  confidence {tf.confidence:.2f}"
                pic = draw_overlay(rgb, tf.landmarks, label)
                pic = np.pad(pic, ((0, -pic.shape[0] % 16), (0, -pic.shape[1] % 16), (0, 0)))
                writer.append(pic)
            tf.landmarks = None  # a long video's landmarks are not kept
            rows.append(tf)
            if tf.frame is not None:
                frames.append(tf.frame)
                if on_frame is not None:
                    on_frame(tf.frame, info.fps)
        if on_end is not None:
            on_end()
        summary = make_report(video, info, tracker, rows)

        kept = fap or (output if is_fap_path(output) else None)
        name = f"tracked from {os.path.basename(video) or 'camera'}"
        _, result = write_and_play(lambda path: write_fap(path, frames, info.fps, name=name), output, fap,
                                   options or PlayOptions(), folder, "tracked.fap")
        if report:
            write_json(report, summary)
        if writer is not None:
            writer.close()
            writer = None
        return TrackDone(fap=kept, report=summary, play=result)
