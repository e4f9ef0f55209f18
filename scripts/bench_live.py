#!/usr/bin/env python
"""Soak benchmark of ``fapplay serve``: a sender at 25 fps for 10 minutes, three viewers, one of them slow.

The server runs as its own process (``fapplay serve --port P``, the built-in head, solver ga); this script is
the sender (``/ingest``, one frame per message, the sample clips back to back, on a 25 fps schedule) and the
viewers (``/ws``): two that read as fast as frames come and one that takes a frame only every 250 ms.
Latency is measured here, client side, from sending a frame to a fast viewer receiving its message (one
machine, one monotonic clock): so it includes the WebSocket hops, the pacing, the solve and the JSON.
Printed: median / p99 / max latency, frames dropped by the fast viewers (goal 0), frames the slow viewer
skipped (by design), and the server's resident memory at the start and the end (goal: flat).

Run from the repo root: ``python scripts/bench_live.py`` (``--minutes 1`` for a short run).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ("speech", "smile", "blink_turn", "surprise", "expressions", "visemes")


def frame_lines() -> list[tuple[str, str]]:
    """(mask line, value line without its frame number) of every frame of the samples, in order."""
    out = []
    for name in SAMPLES:
        lines = [ln for ln in (ROOT / "samples" / f"{name}.fap").read_text().splitlines()
                 if ln.strip() and not ln.startswith("#")][1:]
        for i in range(0, len(lines) - 1, 2):
            out.append((lines[i], lines[i + 1].split(" ", 1)[1] if " " in lines[i + 1] else ""))
    return out


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def soak(base: str, seconds: float, fps: float = 25.0) -> dict:
    """Send for ``seconds``; returns latencies, drops and memory."""
    import aiohttp

    pool = frame_lines()
    n = int(seconds * fps)
    sent: dict[int, float] = {}
    fast: list[list[tuple[int, float]]] = [[], []]
    slow_got: list[tuple[int, float]] = []
    async with aiohttp.ClientSession() as s:
        async with s.get(base + "stats") as r:
            mem_start = (await r.json())["rss_now_mb"]
        viewers = [await s.ws_connect(base + "ws") for _ in range(3)]
        for v in viewers:
            await v.receive()  # hello
        done = asyncio.Event()

        async def read(ws, out, pause: float = 0.0):
            """Collect (source frame, receive time); ``pause`` after each: a viewer on a slow link or a busy tab."""
            while not done.is_set():
                try:
                    msg = await ws.receive(timeout=1.0)
                except asyncio.TimeoutError:
                    continue
                if msg.type != aiohttp.WSMsgType.TEXT:
                    return
                out.append((json.loads(msg.data)["source_frame"], time.perf_counter()))
                if pause:
                    await asyncio.sleep(pause)

        tasks = [asyncio.create_task(read(viewers[i], fast[i])) for i in range(2)]
        tasks.append(asyncio.create_task(read(viewers[2], slow_got, pause=0.25)))
        mem_mid = None
        async with s.ws_connect(base + "ingest") as sender:
            await sender.send_str(f"2.1 soak {fps:g} {n}")
            t0 = time.perf_counter()
            for i in range(n):
                mask, values = pool[i % len(pool)]
                due = t0 + i / fps
                await asyncio.sleep(max(0.0, due - time.perf_counter()))
                sent[i] = time.perf_counter()
                await sender.send_str(f"{mask}\n{i} {values}")
                if i == int(60 * fps):  # after a minute: the memory a running session holds
                    async with s.get(base + "stats") as r:
                        mem_mid = (await r.json())["rss_now_mb"]
            await asyncio.sleep(1.0)
        done.set()
        await asyncio.gather(*tasks)
        async with s.get(base + "stats") as r:
            stats = await r.json()
        for v in viewers:
            await v.close()
    lat = sorted((t - sent[f]) * 1e3 for out in fast for f, t in out if f in sent)
    drops = [n - len({f for f, _ in out}) for out in fast]
    order_ok = all([f for f, _ in out] == sorted(f for f, _ in out) for out in fast)
    return {"frames": n, "latency_ms": {"median": lat[len(lat) // 2], "p99": lat[int(0.99 * len(lat))], "max": lat[-1]},
            "fast_drops": drops, "in_order": order_ok, "slow_received": len(slow_got),
            "mem_start_mb": mem_start, "mem_1min_mb": mem_mid, "mem_end_mb": stats["rss_now_mb"],
            "server_latency_ms": stats["latency_ms"], "server_errors": stats["errors"]}


def main() -> None:
    """Start the server, soak it, print the figures."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="soak length [10]")
    args = ap.parse_args()
    port = free_port()
    env = dict(os.environ, FAPSTREAM_KERNELS=os.environ.get("FAPSTREAM_KERNELS", "compiled"))
    server = subprocess.Popen([sys.executable, "-m", "fapstream", "serve", "--port", str(port), "-q"], cwd=ROOT,
                              stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = server.stderr.readline()
        if "serving" not in line:
            raise SystemExit(f"the server did not start: {line}{server.stderr.read()}")
        r = asyncio.run(soak(f"http://127.0.0.1:{port}/", args.minutes * 60.0))
    finally:
        server.terminate()
        server.wait(60)
    lat = r["latency_ms"]
    print(f"live soak: {args.minutes:g} min at 25 fps ({r['frames']} frames), built-in head, solver ga; 3 viewers "
          f"(2 fast, 1 reading every 250 ms); 2 cores, sender and viewers in one process, the server in another")
    print(f"latency send -> fast viewer: median {lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms, "
          f"max {lat['max']:.1f} ms (goals 40 / 100 ms); server side (arrival -> message): "
          f"median {r['server_latency_ms']['median']} ms, "
          f"p99 {r['server_latency_ms']['p99']} ms")
    print(f"frames dropped by the fast viewers: {r['fast_drops']} (goal 0), in order: {r['in_order']}; the slow "
          f"viewer received {r['slow_received']} of {r['frames']} (the newest each time, never a queue)")
    print(f"server memory (RSS): {r['mem_start_mb']} MB at the start, {r['mem_1min_mb']} MB after 1 minute, "
          f"{r['mem_end_mb']} MB at the end")


if __name__ == "__main__":
    main()
