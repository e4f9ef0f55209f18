"""Sending a stream to a running ``fapplay serve``: frames to ``/ingest`` in real time as they are made
(:class:`FrameSender`: ``fapplay track --to URL``, a frame as soon as it is tracked), or a .fap file's frames with
its sound first, for the viewers to play in step (:func:`send_stream`: ``fapplay say --to URL``), through it."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import queue
import threading
import time

from ..errors import FapstreamError
from ..mpeg4.fapfile import format_frame, read_fap
from ..util.text import one_line
from .server import TOKEN_HEADER, require_aiohttp

log = logging.getLogger("fapstream.live")


def send_stream(url: str, fap_path: str, wav_path: str | None = None, token: str | None = None) -> int:
    """Send ``fap_path``'s frames to ``url`` (ws://HOST:PORT/ingest) at the stream's frame rate, after the audio
    ``wav_path`` (announced to start at the first frame); returns the frames sent."""
    stream = read_fap(fap_path)
    audio = None
    if wav_path is not None:
        with open(wav_path, "rb") as f:
            audio = f.read()
    if not stream.frames:
        return 0
    with FrameSender(url, os.path.basename(fap_path), token=token, audio=audio,
                     nframes=len(stream.frames)) as sender:
        for frame in stream.frames:
            sender.send(frame, stream.header.fps)
    return sender.sent


class FrameSender:
    """Frames to ``url`` (ws://HOST:PORT/ingest) as they are made: :meth:`send` queues one and returns at once, a
    thread of its own sends them, each at its time on the stream's clock (frame number / fps after the first)
    and never before it is made. ``audio`` (a WAV's bytes) goes ahead of the first frame, for the viewers to play
    in step; ``nframes``: the stream's length, when known. Use as a context manager: leaving waits for the queue
    to drain; an error connecting or sending is raised by :meth:`send` or on leaving. ``fapplay say --to`` and
    ``fapplay track --to`` both send through it."""

    def __init__(self, url: str, name: str, token: str | None = None, audio: bytes | None = None,
                 nframes: int = 0):
        require_aiohttp()
        if not url.startswith(("ws://", "wss://")):
            raise FapstreamError(f"server {url}: expected a WebSocket URL such as ws://127.0.0.1:8765/ingest")
        self.url, self.name, self.token = url, name, token
        self.audio, self.nframes = audio, int(nframes)  # the sound, sent ahead of the first frame; the count, if known
        self.sent = 0
        self._connected = False
        self._done = threading.Event()
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="fapstream-send", daemon=True)
        self._thread.start()

    def send(self, frame, fps: float) -> None:
        """Queue one frame of a stream at ``fps`` (the sender's error, if it has stopped on one)."""
        if self._done.is_set() and self._error is not None:
            raise self._error
        self._queue.put((frame, fps))

    def close(self) -> None:
        """Send what is queued, then disconnect (once: later calls only raise the error, if there was one)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            raise self._error

    def __enter__(self) -> "FrameSender":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # the caller's error wins; the thread ends with what it has sent
            self._queue.put(None)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except OSError as e:  # aiohttp's connection errors are OSErrors
            if self._connected:
                self._error = FapstreamError(f"server {self.url}: the connection was lost after {self.sent} frames "
                                             f"({one_line(str(e))})")
            else:
                self._error = FapstreamError(f"server {self.url}: cannot connect ({one_line(str(e))}); is fapplay "
                                             "serve running there?")
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            self._error = e
        finally:
            self._done.set()

    async def _main(self) -> None:
        import aiohttp

        headers = {TOKEN_HEADER: self.token} if self.token else None
        loop = asyncio.get_running_loop()
        async with aiohttp.ClientSession() as session:
            try:
                ws = await session.ws_connect(self.url, headers=headers, max_msg_size=1 << 20)
            except aiohttp.WSServerHandshakeError as e:
                raise FapstreamError(f"server {self.url}: the server refused the connection ({e.status} "
                                     f"{e.message})") from None
            self._connected = True
            async with ws:
                async def replies():
                    async for msg in ws:
                        if msg.type == aiohttp.WSMsgType.TEXT:
                            log.warning("%s", json.loads(msg.data).get("message", msg.data))

                reader = asyncio.create_task(replies())
                t0 = first = None
                while True:
                    item = await loop.run_in_executor(None, self._queue.get)
                    if item is None:
                        break
                    frame, fps = item
                    if t0 is None:
                        await ws.send_str(f"2.1 {self.name} {fps:g} {self.nframes}")
                        if self.audio is not None:  # announced to start at the first frame
                            await ws.send_str(json.dumps({"type": "audio", "frame": frame.number}))
                            await ws.send_bytes(self.audio)
                        t0, first = time.perf_counter(), frame.number
                    await asyncio.sleep(max(0.0, t0 + (frame.number - first) / fps - time.perf_counter()))
                    await ws.send_str(format_frame(frame))
                    self.sent += 1
                await asyncio.sleep(0.2)  # let the last error replies arrive
                reader.cancel()
