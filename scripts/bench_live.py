#!/usr/bin/env python
"""Soak benchmark of ``fapplay serve``: a sender at 25 fps for 10 minutes, three viewers, one of them slow.

The server runs as its own process (``fapplay serve --port P``, the built-in head, solver ga); this script is
the sender (``/ingest``, one frame per message, the sample clips back to back, on a 25 fps schedule) and the
viewers (``/ws``): two that read as fast as frames come and one that takes a frame only every 250 ms.
Latency is measured here, client side, from sending a frame to a fast viewer receiving its message (one
machine, one monotonic clock): so it includes the WebSocket hops, the pacing, the solve and the JSON.
Printed: median / p99 / max latency, frames dropped by the fast viewers (goal 0), frames the slow viewer
skipped (by design), and the server's resident memory at the start and the end (goal: flat).

Load run (``--load``): 100 viewers that read as fast as frames come and 4 senders at 25 fps each (frame
numbers apart, so a viewer's message names its sender's frame), with a viewer that takes a frame only every
250 ms and a flood of tiny messages (blank .fap text on /ingest, small control messages on /ws) alongside,
for ``--load-minutes`` (5). Printed: the fast viewers' received-frame ratio (goal 1), latency median / p99
(goal p99 <= 50 ms), the server's memory at the start and the end, and the tracebacks on its stderr (goal 0).

Run from the repo root: ``python scripts/bench_live.py`` (``--minutes 1`` for a short run), or
``python scripts/bench_live.py --load`` (``--load-minutes 1`` for a short run).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import socket
import subprocess
import sys
import threading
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


LOAD_VIEWERS = int(os.environ.get("BENCH_VIEWERS", 100))
LOAD_SENDERS = 4
SENDER_STRIDE = 1_000_000  # sender k's frames are numbered from k * SENDER_STRIDE
FLOOD_RATE = 1000  # tiny messages a second, on each of /ingest and /ws
SOURCE_FRAME = re.compile(r'"source_frame":(\d+)')


def quantile(sorted_values: list[float], p: float) -> float | None:
    """The ``p`` quantile of sorted values (None for none)."""
    return sorted_values[min(len(sorted_values) - 1, int(p * len(sorted_values)))] if sorted_values else None


async def load(base: str, seconds: float, fps: float = 25.0) -> dict:
    """100 fast viewers, a slow one, 4 senders and a flood for ``seconds``; returns ratios, latency, memory."""
    import aiohttp

    pool = frame_lines()
    n = int(seconds * fps)
    sent: dict[int, float] = {}
    lat: list[float] = []
    done = asyncio.Event()
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as s:
        async with s.get(base + "stats") as r:
            mem_start = (await r.json())["rss_now_mb"]
        fast = [await s.ws_connect(base + "ws") for _ in range(LOAD_VIEWERS)]
        slow = await s.ws_connect(base + "ws")
        for v in (*fast, slow):
            await v.receive()  # hello
        got = [set() for _ in fast]
        slow_got: list[int] = []

        async def read(ws, out: set | list, pause: float = 0.0):
            while not done.is_set():
                try:
                    msg = await ws.receive(timeout=1.0)
                except asyncio.TimeoutError:
                    continue
                if msg.type != aiohttp.WSMsgType.TEXT:
                    return
                t = time.perf_counter()
                m = SOURCE_FRAME.search(msg.data)
                if m is None:
                    continue
                f = int(m.group(1))
                if pause:
                    out.append(f)
                    await asyncio.sleep(pause)
                else:
                    out.add(f)
                    if f in sent:
                        lat.append(t - sent[f])

        async def send(k: int):
            async with s.ws_connect(base + "ingest") as ws:
                await ws.send_str(f"2.1 load{k} {fps:g} {n}")
                t0 = time.perf_counter() + k / (fps * LOAD_SENDERS)  # the senders spread over a frame's time
                for i in range(n):
                    mask, values = pool[(i + 37 * k) % len(pool)]
                    await asyncio.sleep(max(0.0, t0 + i / fps - time.perf_counter()))
                    number = k * SENDER_STRIDE + i
                    sent[number] = time.perf_counter()
                    await ws.send_str(f"{mask}\n{number} {values}")
                await asyncio.sleep(1.0)

        async def flood(path: str, text: str):
            async with s.ws_connect(base + path) as ws:
                while not done.is_set():
                    for _ in range(FLOOD_RATE // 100):
                        await ws.send_str(text)
                    await asyncio.sleep(0.01)

        readers = [asyncio.create_task(read(v, out)) for v, out in zip(fast, got, strict=True)]
        readers.append(asyncio.create_task(read(slow, slow_got, pause=0.25)))
        floods = [asyncio.create_task(flood("ingest", " ")), asyncio.create_task(flood("ws", "{}"))]
        cpu0 = time.process_time()
        await asyncio.gather(*(send(k) for k in range(LOAD_SENDERS)))
        cpu = time.process_time() - cpu0
        done.set()
        await asyncio.gather(*readers, *floods)
        async with s.get(base + "stats") as r:
            stats = await r.json()
        for v in (*fast, slow):
            await v.close()
    total = n * LOAD_SENDERS
    ratios = [len(g & sent.keys()) / total for g in got]
    lat.sort()
    return {"frames": total, "ratio_min": min(ratios), "ratio_mean": sum(ratios) / len(ratios),
            "latency_ms": {"median": quantile(lat, 0.5) * 1e3, "p99": quantile(lat, 0.99) * 1e3,
                           "max": lat[-1] * 1e3}, "slow_received": len(slow_got),
            "mem_start_mb": mem_start, "mem_end_mb": stats["rss_now_mb"], "server_errors": stats["errors"],
            "client_cpu_share": cpu / seconds}


def start_server(port: int, *extra: str):
    """``fapplay serve`` on ``port`` in its own process, its stderr collected by a thread; returns (process,
    lines)."""
    env = dict(os.environ, FAPSTREAM_KERNELS=os.environ.get("FAPSTREAM_KERNELS", "compiled"))
    server = subprocess.Popen([sys.executable, "-m", "fapstream", "serve", "--port", str(port), "-q", *extra],
                              cwd=ROOT, stderr=subprocess.PIPE, text=True, env=env)
    line = server.stderr.readline()
    if "serving" not in line:
        raise SystemExit(f"the server did not start: {line}{server.stderr.read()}")
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(server.stderr), daemon=True).start()
    return server, lines


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (from /proc; 0 elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        return 0.0


def stop_server(server) -> float:
    """SIGTERM the server; returns the seconds it took to exit."""
    t0 = time.perf_counter()
    server.terminate()
    server.wait(60)
    return time.perf_counter() - t0


def main_load(minutes: float) -> None:
    """The load run: start the server, load it, print the figures."""
    port = free_port()
    server, lines = start_server(port, "--max-viewers", str(LOAD_VIEWERS + 2), "--max-senders",
                                 str(LOAD_SENDERS + 1))
    try:
        cpu0 = cpu_seconds(server.pid)
        r = asyncio.run(load(f"http://127.0.0.1:{port}/", minutes * 60.0))
        server_cpu = (cpu_seconds(server.pid) - cpu0) / (minutes * 60.0)
    finally:
        shutdown = stop_server(server)
    time.sleep(0.2)
    tracebacks = sum("Traceback" in ln for ln in lines)
    lat = r["latency_ms"]
    print(f"live load: {minutes:g} min, {LOAD_VIEWERS} viewers reading as frames come, {LOAD_SENDERS} senders at "
          f"25 fps ({r['frames']} frames), a viewer reading every 250 ms, {FLOOD_RATE} tiny messages/s on each of "
          f"/ingest and /ws; built-in head, solver ga; clients in one process "
          f"({r['client_cpu_share']:.0%} of a core), the server in another ({server_cpu:.0%} of a core); machine "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"fast viewers' received-frame ratio: min {r['ratio_min']:.4f}, mean {r['ratio_mean']:.4f} (goal 1)")
    print(f"latency send -> fast viewer: median {lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms, "
          f"max {lat['max']:.1f} ms (goal p99 <= 50 ms); the slow viewer received {r['slow_received']}")
    print(f"server memory (RSS): {r['mem_start_mb']} MB at the start, {r['mem_end_mb']} MB at the end; "
          f"tracebacks on its stderr: {tracebacks}; bad input counted: {r['server_errors']}; "
          f"shutdown (SIGTERM to exit): {shutdown:.2f} s")


def main() -> None:
    """Start the server, soak (or load) it, print the figures."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="soak length [10]")
    ap.add_argument("--load", action="store_true", help="the load run (100 viewers, 4 senders) instead of the soak")
    ap.add_argument("--load-minutes", type=float, default=5.0, help="load run length [5]")
    args = ap.parse_args()
    if args.load:
        return main_load(args.load_minutes)
    port = free_port()
    server, _ = start_server(port)
    try:
        r = asyncio.run(soak(f"http://127.0.0.1:{port}/", args.minutes * 60.0))
    finally:
        stop_server(server)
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
