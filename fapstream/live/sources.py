"""Where a live session's frames come from besides ``/ingest``: the SOURCE argument of ``fapplay serve``.

- a ``.fap`` file: read as it plays, at the file's own frame rate (``--loop`` starts it again);
- ``-``: standard input, read as it arrives (``some_agent | fapplay serve -``; a file piped in at once plays
  at its frame rate);
- ``tcp:PORT``: a plain TCP socket on 127.0.0.1 taking the same text as ``/ingest``, for tools without
  WebSocket; bad lines get one JSON error line back;
- ``stomp://HOST:PORT/topic/NAME``: a topic on an ActiveMQ broker over STOMP, as Greta's players subscribe to
  ``greta.FAP`` (:func:`receive_stomp`): Greta's messages (:mod:`.greta`), each read whole before any of it
  plays; the subscription kept up across broker restarts (:class:`~fapstream.live.stomp.Subscriber`).

Every source goes through a :class:`~fapstream.live.pacing.Pacer`, so all play at their stream times.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import threading
import time
from dataclasses import dataclass

from ..errors import ConfigError, FapstreamError
from ..mpeg4.fapfile import MAX_LINE_CHARS, FrameFeed, open_fap
from ..util.text import one_line
from .pacing import QUEUE_FRAMES

log = logging.getLogger("fapstream.live")


CLOCKS = ("received", "greta")  # a stomp source's frames timed from the first received, or on Greta's own clock
PENDING_FRAMES = 8 * QUEUE_FRAMES  # frames of a stomp source's messages waiting for the pacer before one is dropped


@dataclass(frozen=True)
class Source:
    """A parsed SOURCE argument: kind ("file", "stdin", "tcp", "stomp") and its detail (path, port or URL);
    ``clock``: how a stomp source's frame numbers are timed (:data:`CLOCKS`)."""

    kind: str
    detail: str = ""
    clock: str = "received"

    @classmethod
    def parse(cls, text: str | None, clock: str = "received") -> "Source | None":
        """``None`` (ingest only), ``-``, ``tcp:PORT``, ``stomp://HOST:PORT/topic/NAME`` (stomp.py is needed: checked
        here, before anything serves) or a .fap path; ConfigError naming what was expected."""
        if clock not in CLOCKS:
            raise ConfigError(f"clock {clock!r}: expected one of {', '.join(CLOCKS)}")
        if clock != "received" and not (text or "").startswith("stomp:"):
            raise ConfigError(f"clock {clock!r}: only a stomp:// source's frames are on Greta's clock; expected "
                              f"clock 'received' for {'no source' if text is None else repr(text)}")
        if text is None:
            return None
        if text == "-":
            return cls("stdin")
        if text.startswith("tcp:"):
            port = text[4:]
            if not port.isdigit() or not 1 <= int(port) <= 65535:
                raise ConfigError(f"source {text!r}: expected tcp:PORT with a port in 1..65535")
            return cls("tcp", port)
        if text.startswith("stomp:"):
            from .stomp import StompUrl, require_stomp

            StompUrl.parse(text)
            require_stomp()
            return cls("stomp", text, clock)
        if not os.path.isfile(text):
            raise FapstreamError(f"{text}: no such .fap file (a SOURCE is a .fap file, - for stdin, tcp:PORT or "
                                 "stomp://HOST:PORT/topic/NAME)")
        return cls("file", text)


async def play_file(server, path: str, loop_forever: bool, strict: bool = False) -> None:
    """Play a .fap file at its frame rate (again and again with ``loop_forever``)."""
    pacer = server.pacer()
    try:
        while True:
            restart = True
            with open_fap(path, strict=strict) as reader:
                for frame in reader:
                    await pacer.put(frame, reader.header.fps, restart=restart)
                    restart = False
            await pacer.drain()
            if not loop_forever:
                return
    finally:
        await pacer.stop()


async def read_stdin(server, stream=None) -> None:
    """Frames from standard input (or ``stream``) as lines arrive; bad lines are logged and skipped."""
    loop = asyncio.get_running_loop()
    stream = stream if stream is not None else sys.stdin
    feed = FrameFeed(name="<stdin>", fps=server.live.fps)
    pacer = server.pacer()
    done = asyncio.Event()

    async def reply(obj):
        log.warning("%s", obj["message"])

    def pump():  # a thread: reading a pipe blocks, and back-pressure blocks it too (a full queue)
        try:
            for line in iter(lambda: stream.readline(MAX_LINE_CHARS + 1), ""):
                if server.closing:
                    return
                asyncio.run_coroutine_threadsafe(server.feed_lines(feed, pacer, line, reply), loop).result()
        except Exception as e:  # noqa: BLE001 - the server lives on; say why the input stopped
            if not server.closing and not loop.is_closed():  # shutting down: the input stops with the session
                log.warning("<stdin>: input stopped: %s", _reason(e))
        finally:
            try:
                loop.call_soon_threadsafe(done.set)
            except RuntimeError:  # the session is over and its loop closed: nobody waits for this any more
                pass

    threading.Thread(target=pump, name="fapstream-stdin", daemon=True).start()
    try:
        await done.wait()
        await pacer.drain()
        log.info("<stdin>: end of input after %d frames", server.live.count)
    finally:
        await pacer.stop()


def _reason(e: BaseException) -> str:
    """Why an input stopped, in one line (some exceptions carry no message: then their kind)."""
    text = one_line(str(e))
    if isinstance(e, UnicodeDecodeError):
        return f"expected text, got bytes that are not valid text ({text})"
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


async def serve_tcp(server, port: int):
    """A TCP listener on 127.0.0.1:``port`` taking .fap text; returns the asyncio server."""

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        if server.closing or server.slots_full():
            writer.write(b'{"type": "error", "line": null, "message": "too many senders"}\n')
            writer.close()
            return
        server.senders += 1
        task = asyncio.current_task()
        server.tasks.add(task)
        peer = writer.get_extra_info("peername")
        feed = FrameFeed(name=f"tcp:{peer[1] if peer else '?'}", fps=server.live.fps)
        pacer = server.pacer()

        async def reply(obj):
            writer.write((json.dumps(obj) + "\n").encode())
            await writer.drain()

        clean = False
        try:
            while True:
                try:
                    line = await reader.readline()
                except (ValueError, asyncio.LimitOverrunError):  # a line beyond the limit: the connection ends
                    await reply({"type": "error", "line": None,
                                 "message": f"{feed.path}: a line longer than {MAX_LINE_CHARS} characters"})
                    break
                if not line:
                    break
                await server.feed_lines(feed, pacer, line.decode("latin-1"), reply,
                                        lambda: not writer.is_closing())
            clean = True
        except ConnectionError:  # the sender is gone (reset, or went away while its frames waited)
            pass
        finally:
            server.senders -= 1
            server.tasks.discard(task)
            writer.close()
            await server.play_out(pacer, clean)

    return await asyncio.start_server(handle, "127.0.0.1", port, limit=MAX_LINE_CHARS + 2)


async def receive_stomp(server, source: Source) -> None:
    """Frames from a STOMP topic (Greta's ``greta.FAP`` on ActiveMQ) until cancelled.

    Each message is read whole on the subscription's thread (:func:`.greta.parse_message`) and played whole or not
    at all: a malformed one, a foreign one (another ``datatype``, text that is not FAP frames), a BytesMessage (a
    ``content-length`` header: Greta's players take TextMessages only), text that is not UTF-8, is one log line
    naming the message and what was wrong, and the stream goes on. A message over the subscription's size limit cuts
    the connection, which is made again. With ``source.clock`` "greta" each frame waits for its time on Greta's clock
    (:class:`.greta.GretaClock`) before the pacer, so pauses between Greta's messages are kept; by default the pacer
    times a message's frames from their arrival. Messages whose frames would put more than ``PENDING_FRAMES`` behind
    the pacer (playback cannot keep up) are dropped, one line each: a topic's sender is never held up."""
    from .greta import DATATYPE, GretaClock, parse_message
    from .stomp import StompUrl, Subscriber

    url = StompUrl.parse(source.detail)
    loop = asyncio.get_running_loop()
    pacer = server.pacer()
    ready: asyncio.Queue = asyncio.Queue()
    pending = 0  # frames handed over and not yet in the pacer
    fps = server.live.fps  # a header line in a message changes it for the ones after
    clock = GretaClock() if source.clock == "greta" else None

    def refuse(message: str) -> None:  # on the loop
        server.errors += 1
        log.warning("%s", one_line(message, 1000))

    def arrived(label: str, played) -> None:  # on the loop
        nonlocal pending
        if pending + len(played) > PENDING_FRAMES:
            refuse(f"{label}: dropped: {pending} frames wait for playback already (at most {PENDING_FRAMES}); "
                   "playback cannot keep up with the topic")
            return
        pending += len(played)
        ready.put_nowait(played)

    def on_message(headers: dict, body: bytes) -> None:  # on the subscription's thread
        nonlocal fps
        label = f"{url} [message {one_line(headers.get('message-id', '?'), 120)}]"
        try:
            if "content-length" in headers:
                raise FapstreamError(f"{label}: a BytesMessage ({headers['content-length']} bytes with a "
                                     "content-length header); expected a TextMessage, as Greta's players take")
            kind = headers.get("datatype")
            if kind is not None and kind != DATATYPE:
                raise FapstreamError(f"{label}: datatype {one_line(kind, 60)!r}; expected {DATATYPE}")
            try:
                text = body.decode("utf-8")
            except UnicodeDecodeError as e:
                raise FapstreamError(f"{label}: expected UTF-8 text, got bytes that are not ({one_line(e, 120)})") \
                    from None
            played = parse_message(text, label, fps)
            fps = played[-1].fps
            call, args = arrived, (label, played)
        except FapstreamError as e:
            call, args = refuse, (str(e),)
        except Exception as e:  # noqa: BLE001 - a bug must cost this message only, not the subscription
            call, args = refuse, (f"{label}: could not be read ({type(e).__name__}: {one_line(e, 200)})",)
        try:
            loop.call_soon_threadsafe(call, *args)
        except RuntimeError:  # the session is over and its loop closed
            pass

    def oversized() -> None:  # on the subscription's thread (the subscriber logs the line): counted on the loop
        try:
            loop.call_soon_threadsafe(refused)
        except RuntimeError:  # the session is over and its loop closed
            pass

    def refused() -> None:
        server.errors += 1

    subscriber = Subscriber(url, on_message, on_refused=oversized).start()
    try:
        while True:
            played = await ready.get()
            for p in played:
                if clock is not None:
                    await asyncio.sleep(max(0.0, clock.due(p.frame.number, p.fps) - time.perf_counter()))
                await pacer.put(p.frame, p.fps, restart=p.restart)
                pending -= 1
    finally:
        await loop.run_in_executor(None, subscriber.stop)
        await pacer.stop()
