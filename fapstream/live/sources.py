"""Where a live session's frames come from besides ``/ingest``: the SOURCE argument of ``fapplay serve``.

- a ``.fap`` file: read as it plays, at the file's own frame rate (``--loop`` starts it again);
- ``-``: standard input, read as it arrives (``some_agent | fapplay serve -``; a file piped in at once plays
  at its frame rate);
- ``tcp:PORT``: a plain TCP socket on 127.0.0.1 taking the same text as ``/ingest``, for tools without
  WebSocket; bad lines get one JSON error line back.

Every source goes through a :class:`~fapstream.live.pacing.Pacer`, so all play at their stream times.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import threading
from dataclasses import dataclass

from ..errors import ConfigError, FapstreamError
from ..mpeg4.fapfile import MAX_LINE_CHARS, FrameFeed, open_fap
from ..util.text import one_line

log = logging.getLogger("fapstream.live")


@dataclass(frozen=True)
class Source:
    """A parsed SOURCE argument: kind ("file", "stdin", "tcp") and its detail (path or port)."""

    kind: str
    detail: str = ""

    @classmethod
    def parse(cls, text: str | None) -> "Source | None":
        """``None`` (ingest only), ``-``, ``tcp:PORT`` or a .fap path; ConfigError naming what was expected."""
        if text is None:
            return None
        if text == "-":
            return cls("stdin")
        if text.startswith("tcp:"):
            port = text[4:]
            if not port.isdigit() or not 1 <= int(port) <= 65535:
                raise ConfigError(f"source {text!r}: expected tcp:PORT with a port in 1..65535")
            return cls("tcp", port)
        if not os.path.isfile(text):
            raise FapstreamError(f"{text}: no such .fap file (a SOURCE is a .fap file, - for stdin, or tcp:PORT)")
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
