"""A live server in a background thread for tests: ``with running_server(...) as srv: srv.url``."""

from __future__ import annotations

import asyncio
import contextlib
import threading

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
