"""A live server in a background thread for tests: ``with running_server(...) as srv: srv.url``."""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time

from fapstream.live.server import ServeConfig
from fapstream.live.session import serve
from fapstream.pipeline.options import PlayOptions


class ClientThread(threading.Thread):
    """A test's WebSocket client on a thread of its own: ``run`` drives the coroutine ``_run``; whatever it raises
    is kept in ``error`` for the test, and ``connected`` is set once it is in (or has failed)."""

    def __init__(self):
        super().__init__(daemon=True)
        self.error: BaseException | None = None
        self.connected = threading.Event()

    def run(self):
        try:
            asyncio.run(self._run())
        except BaseException as e:  # noqa: BLE001 - handed to the test
            self.error = e
        finally:
            self.connected.set()

    async def _run(self):
        raise NotImplementedError


class Viewer(ClientThread):
    """A /ws viewer of its own (``url``: ws://HOST:PORT/ws, a query if any: :func:`ws_url`), keeping its hello and
    every frame message in arrival order (:attr:`by_number`: by the server's frame number) until :meth:`stop`."""

    def __init__(self, url: str):
        super().__init__()
        self.url = url
        self.hello: dict | None = None
        self.frames: list[dict] = []
        self._quit = threading.Event()

    @property
    def by_number(self) -> dict[int, dict]:
        return {m["frame"]: m for m in self.frames}

    async def _run(self):
        import aiohttp

        async with aiohttp.ClientSession() as session, session.ws_connect(self.url) as ws:
            self.hello = await ws.receive_json(timeout=60)
            assert self.hello["type"] == "hello", self.hello
            self.connected.set()
            while not self._quit.is_set():
                try:
                    msg = await ws.receive(timeout=0.1)
                except asyncio.TimeoutError:
                    continue
                if msg.type != aiohttp.WSMsgType.TEXT:
                    break
                m = json.loads(msg.data)
                if m.get("type") == "frame":
                    self.frames.append(m)

    def stop(self) -> None:
        """Disconnect; the client's error, if it had one, is raised."""
        self._quit.set()
        self.join(10)
        if self.error is not None:
            raise self.error

    def wait(self, n: int, timeout: float = 30.0) -> None:
        """Until ``n`` frames are in."""
        end = time.monotonic() + timeout
        while len(self.frames) < n and time.monotonic() < end and self.is_alive():
            time.sleep(0.05)
        assert len(self.frames) >= n, f"{len(self.frames)} frames in {timeout:g} s (error: {self.error})"


def ws_url(http_url: str, path: str = "ws", query: str = "") -> str:
    """The server's WebSocket URL for ``path`` (``ws``, ``ingest``) from its page URL, with ``query``."""
    return http_url.replace("http://", "ws://").rstrip("/") + "/" + path + query


class RunningServer:
    """The server's URL while it runs, and its final stats once stopped."""

    def __init__(self):
        self.url: str | None = None
        self.result: dict | None = None
        self.error: BaseException | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.stop: asyncio.Event | None = None


@contextlib.contextmanager
def running_server(source=None, options: PlayOptions | None = None, config: ServeConfig | None = None, **kw):
    """Serve in a thread until the block ends (port 0: any free port); the server's stats land in ``.result``."""
    srv = RunningServer()
    ready = threading.Event()
    stop = asyncio.Event()
    srv.stop = stop

    def on_ready(url):
        srv.url = url
        srv.loop = asyncio.get_running_loop()
        ready.set()

    def run():
        try:
            srv.result = serve(source, options or PlayOptions(), config or ServeConfig(port=0), on_ready=on_ready,
                               stop=stop, **kw)
        except BaseException as e:  # noqa: BLE001 - handed to the test
            srv.error = e
        finally:
            ready.set()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    ready.wait(120)
    if srv.error is not None:
        raise srv.error
    try:
        yield srv
    finally:
        if srv.loop is not None:
            srv.loop.call_soon_threadsafe(stop.set)
        t.join(120)
        if srv.error is not None:
            raise srv.error
