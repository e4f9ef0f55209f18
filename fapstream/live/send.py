"""Sending a stream live: to a running ``fapplay serve`` (``ws://HOST:PORT/ingest``) or to a Greta topic on an
ActiveMQ broker (``stomp://HOST:PORT/topic/greta.FAP``), the URL's scheme picking the transport in one place,
:func:`sender_for`, which every front end goes through (``fapplay send``, ``say --to``, ``track --to``).

- :class:`FrameSender`: frames to ``/ingest`` over WebSocket, with a stream's sound ahead of its first frame;
- :class:`GretaSender`: frames to a topic over STOMP as Greta's players take them (:mod:`.greta`: TextMessages
  without a content-length, Greta's text and properties, frame numbers on its 25 fps clock), one message per
  frame or per ``frames_per_message``;
- :func:`send_stream`: a .fap file's frames (and its sound, where the transport carries one) through either.

Both are a :class:`QueuedSender`: :meth:`~QueuedSender.send` queues a frame and returns at once, a thread of the
sender's own sends, each frame at its time on the stream's clock (frame number / fps after the first; never before
it is made) or, not ``realtime``, as fast as the other end takes them.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import os
import queue
import threading
import time
from urllib.parse import urlsplit

from ..errors import ConfigError, FapstreamError
from ..mpeg4.fapfile import format_frame, read_fap
from ..util.text import one_line
from .server import TOKEN_HEADER, require_aiohttp

log = logging.getLogger("fapstream.live")

WS_SCHEMES = ("ws", "wss")
STOMP_SCHEMES = ("stomp",)
SENDER_NAME = "fapstream"  # the source property of the messages sent to a Greta topic


def sender_for(url: str, name: str, token: str | None = None, audio: bytes | None = None, nframes: int = 0,
               realtime: bool = True, frames_per_message: int = 1) -> "QueuedSender":
    """The sender for ``url``: :class:`FrameSender` for ws://, :class:`GretaSender` for stomp://; ConfigError
    naming the forms expected for anything else, or a setting the transport has no use for."""
    scheme = _scheme(url)
    if scheme in WS_SCHEMES:
        if frames_per_message != 1:
            raise ConfigError(f"frames per message {frames_per_message}: {url} takes frames one by one (grouping "
                              "is for stomp:// topics)")
        return FrameSender(url, name, token=token, audio=audio, nframes=nframes, realtime=realtime)
    if scheme in STOMP_SCHEMES:
        if token:
            raise ConfigError(f"token: {url} is a STOMP broker, which takes a login in the URL "
                              "(stomp://USER:PASSWORD@HOST:PORT/topic/NAME), not a fapplay serve token")
        return GretaSender(url, name, nframes=nframes, realtime=realtime, frames_per_message=frames_per_message)
    raise ConfigError(f"{one_line(url, 200)}: expected ws://HOST:PORT/ingest (a running fapplay serve) or "
                      "stomp://HOST:PORT/topic/NAME (an ActiveMQ topic, such as Greta's greta.FAP)")


def sends_audio(url: str) -> bool:
    """Whether the transport ``url`` names carries a stream's sound (a serve does; Greta's FAP topic does not)."""
    return _scheme(url) in WS_SCHEMES


def _scheme(url: str) -> str:
    try:
        return urlsplit(url).scheme.lower()
    except ValueError:
        return ""


def send_stream(url: str, fap_path: str, wav_path: str | None = None, token: str | None = None,
                realtime: bool = True, frames_per_message: int = 1) -> int:
    """Send ``fap_path``'s frames to ``url`` (:func:`sender_for`) at the stream's frame rate (as fast as the other end
    takes them, not ``realtime``), after the audio ``wav_path`` (announced to start at the first frame) where the
    transport carries sound; returns the frames sent."""
    stream = read_fap(fap_path)
    audio = None
    if wav_path is not None:
        if sends_audio(url):
            with open(wav_path, "rb") as f:
                audio = f.read()
        else:
            log.warning("%s: the sound is not sent (a STOMP topic carries the frames only)", url)
    if not stream.frames:
        return 0
    with sender_for(url, os.path.basename(fap_path), token=token, audio=audio, nframes=len(stream.frames),
                    realtime=realtime, frames_per_message=frames_per_message) as sender:
        for frame in stream.frames:
            sender.send(frame, stream.header.fps)
    return sender.sent


class QueuedSender:
    """Frames handed over by :meth:`send`, sent by a thread of the sender's own (its :meth:`_main`, reading
    :meth:`_next`). Use as a context manager: leaving waits for the queue to drain; an error connecting or sending
    is raised by :meth:`send` or on leaving."""

    def __init__(self, url: str, name: str, nframes: int = 0, realtime: bool = True):
        self.url, self.name = url, name
        self.nframes = int(nframes)  # the stream's length, when known
        self.realtime = bool(realtime)
        self.sent = 0
        self._done = threading.Event()
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._t0: float | None = None
        self._first = 0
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

    def __enter__(self) -> "QueuedSender":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # the caller's error wins; the thread ends with what it has sent
            self._queue.put(None)

    def _run(self) -> None:
        try:
            self._main()
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            self._error = self._failure(e)
        finally:
            self._done.set()

    def _main(self) -> None:
        raise NotImplementedError

    def _failure(self, e: BaseException) -> BaseException:
        """The error the caller gets for ``e``, which stopped the thread."""
        return e

    def _delay(self, frame, fps: float) -> float:
        """Seconds until ``frame`` is due on the stream's clock (0 when not real time, or when it is late)."""
        now = time.perf_counter()
        if self._t0 is None:
            self._t0, self._first = now, frame.number
        if not self.realtime:
            return 0.0
        return max(0.0, self._t0 + (frame.number - self._first) / fps - now)


class FrameSender(QueuedSender):
    """Frames to ``url`` (ws://HOST:PORT/ingest) as they are made. ``audio`` (a WAV's bytes) goes ahead of the first
    frame, for the viewers to play in step; ``nframes``: the stream's length, when known."""

    carries_audio = True

    def __init__(self, url: str, name: str, token: str | None = None, audio: bytes | None = None,
                 nframes: int = 0, realtime: bool = True):
        require_aiohttp()
        if _scheme(url) not in WS_SCHEMES:
            raise FapstreamError(f"server {url}: expected a WebSocket URL such as ws://127.0.0.1:8765/ingest")
        self.token, self.audio = token, audio  # the sound, sent ahead of the first frame
        self._connected = False
        super().__init__(url, name, nframes, realtime)

    def _main(self) -> None:
        asyncio.run(self._session())

    def _failure(self, e: BaseException) -> BaseException:
        if not isinstance(e, OSError):  # aiohttp's connection errors are OSErrors
            return e
        if self._connected:
            return FapstreamError(f"server {self.url}: the connection was lost after {self.sent} frames "
                                  f"({one_line(str(e))})")
        return FapstreamError(f"server {self.url}: cannot connect ({one_line(str(e))}); is fapplay serve running "
                              "there?")

    async def _session(self) -> None:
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
                while True:
                    item = await loop.run_in_executor(None, self._queue.get)
                    if item is None:
                        break
                    frame, fps = item
                    if self._t0 is None:
                        await ws.send_str(f"2.1 {self.name} {fps:g} {self.nframes}")
                        if self.audio is not None:  # announced to start at the first frame
                            await ws.send_str(json.dumps({"type": "audio", "frame": frame.number}))
                            await ws.send_bytes(self.audio)
                    await asyncio.sleep(self._delay(frame, fps))
                    await ws.send_str(format_frame(frame))
                    self.sent += 1
                await asyncio.sleep(0.2)  # let the last error replies arrive
                reader.cancel()


class GretaSender(QueuedSender):
    """Frames to a topic (stomp://HOST:PORT/topic/greta.FAP) as Greta sends them: a TextMessage per
    ``frames_per_message`` frames (the last may hold fewer), sent when its first frame is due, in Greta's text with
    Greta's properties; frame numbers moved onto Greta's 25 fps clock (a stream at another rate keeps its times;
    above 25 fps, frames landing on a number already sent are dropped). ``messages``: how many were sent."""

    carries_audio = False

    def __init__(self, url: str, name: str, nframes: int = 0, realtime: bool = True, frames_per_message: int = 1):
        from .stomp import StompUrl, require_stomp

        require_stomp()
        self.target = StompUrl.parse(url)
        if not isinstance(frames_per_message, int) or frames_per_message < 1:
            raise ConfigError(f"frames per message {frames_per_message!r}: expected a whole number from 1")
        self.frames_per_message = frames_per_message
        self.messages = 0
        self.dropped = 0  # frames of a stream above 25 fps that landed on a Greta frame already sent
        self._conn = None
        super().__init__(str(self.target), name, nframes, realtime)

    def _failure(self, e: BaseException) -> BaseException:
        from .stomp import BrokerUnavailable

        if not isinstance(e, BrokerUnavailable):
            return e
        if self._conn is not None and self._conn.connected.is_set():
            return FapstreamError(f"{self.url}: the connection was lost after {self.sent} frames ({e})")
        return FapstreamError(f"{self.url}: {e}; is the broker running, with its STOMP connector enabled?")

    def _main(self) -> None:
        from .greta import PROPERTIES, format_message, greta_numbers
        from .stomp import Connection

        self._conn = conn = Connection(self.target).open()
        try:
            batch: list = []
            number = None
            while True:
                item = self._queue.get()
                if item is not None:
                    frame, fps = item
                    if number is None:
                        number = greta_numbers(frame.number, fps)
                    g = number(frame.number)
                    if g is None:
                        self.dropped += 1
                    else:
                        batch.append((dataclasses.replace(frame, number=g), frame, fps))
                if batch and (item is None or len(batch) >= self.frames_per_message):
                    time.sleep(self._delay(batch[0][1], batch[0][2]))
                    props = dict(PROPERTIES, source=SENDER_NAME,
                                 **{"content-id": f"{self.name}-{int(time.time() * 1000)}"})
                    conn.send_text(format_message([f for f, _, _ in batch]), props)
                    self.sent += len(batch)
                    self.messages += 1
                    batch = []
                if item is None:
                    break
        finally:
            conn.close()
