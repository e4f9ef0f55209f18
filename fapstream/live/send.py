"""Sending a stream to a running ``fapplay serve``: a .fap file's frames in real time to ``/ingest``, and its
sound first, for the viewers to play in step (what ``fapplay say --to URL`` does)."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time

from ..errors import FapstreamError
from ..mpeg4.fapfile import format_frame, read_fap
from ..util.text import one_line
from .server import TOKEN_HEADER, require_aiohttp

log = logging.getLogger("fapstream.live")


def send_stream(url: str, fap_path: str, wav_path: str | None = None, token: str | None = None) -> int:
    """Send ``fap_path``'s frames to ``url`` (ws://HOST:PORT/ingest) at the stream's frame rate, after the audio
    ``wav_path`` (announced to start at the first frame); returns the frames sent."""
    require_aiohttp()
    if not url.startswith(("ws://", "wss://")):
        raise FapstreamError(f"server {url}: expected a WebSocket URL such as ws://127.0.0.1:8765/ingest")
    stream = read_fap(fap_path)
    audio = None
    if wav_path is not None:
        with open(wav_path, "rb") as f:
            audio = f.read()
    try:
        return asyncio.run(_send(url, stream, audio, token, os.path.basename(fap_path)))
    except OSError as e:  # aiohttp's connection errors are OSErrors
        raise FapstreamError(f"server {url}: cannot connect ({one_line(str(e))}); is fapplay serve running there?") \
            from None


async def _send(url: str, stream, audio: bytes | None, token: str | None, name: str) -> int:
    import aiohttp

    frames = stream.frames
    if not frames:
        return 0
    fps = stream.header.fps
    headers = {TOKEN_HEADER: token} if token else None
    async with aiohttp.ClientSession() as session:
        try:
            ws = await session.ws_connect(url, headers=headers, max_msg_size=1 << 20)
        except aiohttp.WSServerHandshakeError as e:
            raise FapstreamError(f"server {url}: the server refused the connection ({e.status} {e.message})") from None
        async with ws:
            async def replies():  # the server answers only with errors: show them as they come
                async for msg in ws:
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        log.warning("%s", json.loads(msg.data).get("message", msg.data))

            reader = asyncio.create_task(replies())
            await ws.send_str(f"2.1 {name} {fps:g} {len(frames)}")
            if audio is not None:
                await ws.send_str(json.dumps({"type": "audio", "frame": frames[0].number}))
                await ws.send_bytes(audio)
            t0 = time.perf_counter()
            first = frames[0].number
            for f in frames:
                await asyncio.sleep(max(0.0, t0 + (f.number - first) / fps - time.perf_counter()))
                await ws.send_str(format_frame(f))
            await asyncio.sleep(0.2)  # let the last error replies arrive
            reader.cancel()
    return len(frames)
