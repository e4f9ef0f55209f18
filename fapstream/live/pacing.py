"""Frames released at their stream times.

A frame is due at its stream time (frame number / fps) after the first frame's arrival, and released at its
time or, if it arrives later, at once. So a sender that sends in real time (Greta at 25 fps) has each frame
released as it arrives, even after a stall on either side (the frames that bunch up behind a stall are
late, so they pass straight through instead of being spaced out again, which would keep the stall's delay
for the rest of the session), and one that sends a burst (``cat clip.fap | fapplay serve -``) has its
frames played at the stream's frame rate. A header line starts a new schedule. The queue is bounded: a
sender that runs further ahead waits (back-pressure on its socket or pipe) rather than growing memory; a
sender that goes away while it waits is let go (``alive``). A jump of more than ``MAX_GAP`` seconds of stream
time between two frames (frame 0, then frame 10**6) restarts the schedule instead of holding the source for
days, so a source's queue always plays out in at most its length times ``MAX_GAP``.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Callable

from ..mpeg4.fapfile import FapFrame

log = logging.getLogger("fapstream.live")

QUEUE_FRAMES = 1024  # frames a source may be ahead of playback (about 40 s at 25 fps)
MAX_GAP = 2.0  # seconds of stream time between two frames beyond which the schedule starts again
PUT_POLL = 0.25  # seconds between checks that a sender waiting for queue room is still there


class SourceGone(ConnectionError):
    """The sender went away while its frame waited for room in the queue."""


class Pacer:
    """One source's queue and schedule; ``deliver(frame, arrival)`` is called at each frame's time, ``arrival``
    being when the frame came in or, if it waited for its time, when it was due (perf_counter seconds)."""

    def __init__(self, deliver: Callable[[FapFrame, float], None], queue_frames: int = QUEUE_FRAMES):
        self.deliver = deliver
        self.queue: asyncio.Queue = asyncio.Queue(maxsize=queue_frames)
        self._anchor: float | None = None  # perf_counter time of stream time 0
        self._task: asyncio.Task | None = None

    async def put(self, frame: FapFrame, fps: float, restart: bool = False,
                  alive: Callable[[], bool] | None = None) -> None:
        """Queue a frame that arrived now (waits while the queue is full); ``restart``: a new stream begins.
        Raises SourceGone when ``alive()`` turns false while waiting."""
        item = (frame, time.perf_counter(), fps, restart)
        while True:
            try:
                self.queue.put_nowait(item)
                return
            except asyncio.QueueFull:
                pass
            if alive is not None and not alive():
                raise SourceGone("the sender went away while its frames waited for playback")
            try:
                await asyncio.wait_for(self.queue.put(item), PUT_POLL)
                return
            except asyncio.TimeoutError:
                continue

    def start(self) -> "Pacer":
        """Start releasing frames."""
        self._task = asyncio.get_running_loop().create_task(self._run())
        return self

    async def drain(self) -> None:
        """Wait until every queued frame has been released."""
        await self.queue.join()

    async def stop(self) -> None:
        """Stop releasing (frames still queued are dropped)."""
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    async def _run(self) -> None:
        origin = last = None  # the frame number at stream time 0; the last number released
        while True:
            frame, arrival, fps, restart = await self.queue.get()
            if origin is None or restart or frame.number <= last or (frame.number - last) / fps > MAX_GAP:
                origin, self._anchor = frame.number, arrival
            last = frame.number
            t = (frame.number - origin) / fps
            due = self._anchor + t
            # always give the loop a turn: frames released back to back (late ones) would otherwise overwrite
            # one another in the viewers' mailboxes before their send tasks ever ran
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
            try:
                # a frame held for its time "arrives" when it is due: latency is then the server's own delay,
                # not how far ahead a file or a burst was read
                self.deliver(frame, max(arrival, due))
            except Exception:  # one frame that cannot be played must not stop the stream (nor the server)
                log.exception("frame %s could not be played", frame.number)
            finally:
                self.queue.task_done()
