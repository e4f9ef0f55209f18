"""One live session from start to Ctrl-C: check everything, serve, record, clean up (``fapplay serve``)."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
from typing import Callable

from ..bank.sources import load_bank
from ..gltf.writer import write_gltf
from ..mpeg4.info import fap_info
from ..pipeline.options import PlayOptions
from ..solvers.base import make_solver
from ..util.atomic import temporary_run_folder
from .record import Recorder
from .server import LiveServer, ServeConfig, require_aiohttp, web
from .solving import LiveSolver
from .sources import Source, play_file, read_stdin, serve_tcp

log = logging.getLogger("fapstream.live")

DEFAULT_FPS = 25.0  # a live sender's rate until its header says otherwise (Greta's)


def serve(source: str | None, options: PlayOptions | None = None, config: ServeConfig | None = None,
          loop: bool = False, record: str | None = None, on_ready: Callable[[str], None] | None = None,
          stop: asyncio.Event | None = None, stdin=None) -> dict:
    """Serve until SIGINT/SIGTERM (or ``stop`` is set); returns the final :meth:`LiveServer.stats` plus the
    recording's path. Everything that can be checked is checked before the port opens."""
    require_aiohttp()
    opts = (options or PlayOptions()).check()
    config = (config or ServeConfig()).check()
    src = Source.parse(source)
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
        glb = os.path.join(tmp, "bank.glb")
        write_gltf(glb, live.bank, layout=live.layout.layout, extras={"bank_spec": opts.bank, "live": True})
        server = LiveServer(live, glb, config, recorder)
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
    runner = web.AppRunner(server.app(), access_log=None, handle_signals=False)
    await runner.setup()
    cfg = server.config
    site = web.TCPSite(runner, cfg.host, cfg.port)
    await site.start()
    port = runner.addresses[0][1]
    tasks, tcp = [], None
    try:
        if src is not None:
            if src.kind == "file":
                tasks.append(aloop.create_task(play_file(server, src.detail, loop_file, strict)))
            elif src.kind == "stdin":
                tasks.append(aloop.create_task(read_stdin(server, stdin)))
            else:
                tcp = await serve_tcp(server, int(src.detail))
        url = f"http://{cfg.host if ':' not in cfg.host else f'[{cfg.host}]'}:{port}/"
        if on_ready is not None:
            on_ready(url)
        await stop.wait()
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if tcp is not None:
            tcp.close()
        await runner.cleanup()
