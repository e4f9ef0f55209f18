"""One live session from start to Ctrl-C: check everything, serve, record, clean up (``fapplay serve``).

Before the port opens: the source file, the options, the bank (an avatar bank's file read again: the one it was built
from, :class:`~fapstream.gltf.avatar.AvatarPoser`), and that the recording (with its side files)
is neither the source nor another file the session reads. On SIGINT/SIGTERM: the sources stop, every socket
is closed with a short timeout, the listener is given at most ``SHUTDOWN_TIMEOUT`` for what is left, and the
recording is written from every frame played.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import signal
from typing import Callable

from ..bank.sources import load_bank
from ..errors import ConfigError
from ..gltf.writer import write_gltf
from ..mpeg4.info import fap_info
from ..pipeline.options import PlayOptions
from ..solvers.base import make_solver
from ..util.atomic import temporary_run_folder
from ..util.paths import check_distinct
from ..util.text import one_line
from .record import Recorder
from .server import LiveServer, ServeConfig, require_aiohttp, web
from .solving import ArkitFeed, LiveSolver
from .sources import Source, play_file, read_stdin, receive_stomp, serve_tcp

log = logging.getLogger("fapstream.live")

DEFAULT_FPS = 25.0  # a live sender's rate until its header says otherwise (Greta's)
SHUTDOWN_TIMEOUT = 0.5  # seconds aiohttp waits for requests still running once the sockets are closed


def record_files(record: str) -> dict[str, str]:
    """The files a recording writes, by role: the recording and the side files its kind implies (a video's
    manifest, a ``.gltf``'s buffer)."""
    out = {"record": record}
    low = record.lower()
    if low.endswith(".gltf"):
        out["record buffer"] = os.path.splitext(record)[0] + ".bin"
    elif not low.endswith((".fap", ".glb")):
        out["record manifest"] = record + ".json"
    return out


def serve(source: str | None, options: PlayOptions | None = None, config: ServeConfig | None = None,
          loop: bool = False, record: str | None = None, on_ready: Callable[[str], None] | None = None,
          stop: asyncio.Event | None = None, stdin=None, clock: str = "received") -> dict:
    """Serve until SIGINT/SIGTERM (or ``stop`` is set); returns the final :meth:`LiveServer.stats` plus the
    recording's path (``clock``: how a stomp source is timed, :data:`.sources.CLOCKS`). Everything that can be
    checked is checked before the port opens."""
    require_aiohttp()
    opts = (options or PlayOptions()).check()
    config = (config or ServeConfig()).check()
    src = Source.parse(source, clock)
    if record is not None:
        inputs = {"source": src.detail if src is not None and src.kind == "file" else None,
                  "bank": opts.bank if isinstance(opts.bank, str) and os.path.isfile(opts.bank) else None}
        check_distinct(inputs, record_files(os.fspath(record)))
    used, fps = None, DEFAULT_FPS
    if src is not None and src.kind == "file":
        info = fap_info(src.detail, strict=opts.strict)  # a bad file fails here, with its line, before serving
        used, fps = info.faps_used, info.fps
    bank = load_bank(opts.bank)
    # fields=False: a viewer gets bank weights, so the residual step stays in the bank's span
    solver = make_solver(opts.solver, bank, seed=opts.seed, fields=False, **opts.solver_options)
    live = LiveSolver(bank, solver, opts.masked, used, fps)
    with temporary_run_folder("serve") as tmp:
        recorder = Recorder(record, tmp, fps, opts) if record else None
        glb = None  # an avatar bank's viewers load its own file
        if live.avatar is None:
            glb = os.path.join(tmp, "bank.glb")
            write_gltf(glb, live.bank, layout=live.layout.layout, extras={"bank_spec": opts.bank, "live": True})
        server = LiveServer(live, glb, config, recorder, ArkitFeed(live, seed=opts.seed))
        try:
            asyncio.run(_run(server, src, loop, opts.strict, on_ready, stop, stdin))
        finally:
            path = recorder.finish(tmp) if recorder is not None else None
    out = server.stats()
    out["record"] = path
    return out


async def _run(server: LiveServer, src: Source | None, loop_file: bool, strict: bool, on_ready, stop, stdin) -> None:
    stop = stop or asyncio.Event()
    aloop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            aloop.add_signal_handler(sig, stop.set)
        except (RuntimeError, ValueError):  # not the main thread (tests): ``stop`` ends the session
            pass
    runner = web.AppRunner(server.app(), access_log=None, handle_signals=False, shutdown_timeout=SHUTDOWN_TIMEOUT)
    await runner.setup()
    cfg = server.config
    tasks, tcp = [], None
    try:
        site = web.TCPSite(runner, cfg.host, cfg.port)
        await _listen(site.start(), cfg.host, cfg.port, "the server")
        port = runner.addresses[0][1]
        if src is not None:
            if src.kind == "file":
                tasks.append(aloop.create_task(play_file(server, src.detail, loop_file, strict)))
            elif src.kind == "stdin":
                tasks.append(aloop.create_task(read_stdin(server, stdin)))
            elif src.kind == "stomp":
                tasks.append(aloop.create_task(receive_stomp(server, src)))
            else:
                tcp = await _listen(serve_tcp(server, int(src.detail)), "127.0.0.1", int(src.detail), "the tcp source")
        url = f"http://{cfg.host if ':' not in cfg.host else f'[{cfg.host}]'}:{port}/"
        if on_ready is not None:
            on_ready(url)
        await stop.wait()
    finally:
        server.closing = True
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if tcp is not None:
            tcp.close()
        for t in list(server.tasks):
            t.cancel()
        await server.close_all()
        await runner.cleanup()


async def _listen(start, host: str, port: int, what: str):
    """Await ``start`` (opening a listener); a port in use or an address not here is one ConfigError."""
    try:
        return await start
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            why = "already in use (another server is running there?); expected a free port, or 0 for any"
        elif e.errno == errno.EACCES:
            why = "not allowed (ports below 1024 need privileges); expected a port from 1024 up, or 0 for any"
        else:
            why = f"cannot listen there ({one_line(e.strerror or str(e))})"
        raise ConfigError(f"{what}: port {port} on {host}: {why}") from None
