"""The live server: HTTP and WebSocket on one port (aiohttp).

Routes: ``GET /`` the viewer page, ``/static/...`` its scripts and three.js, ``GET /bank.glb`` the bank
(:func:`fapstream.gltf.writer.write_gltf`, the targets the solver animates), ``GET /stats`` JSON figures,
WebSocket ``/ws`` for viewers (see :mod:`.solving` for the messages) and WebSocket ``/ingest`` for
senders (``.fap`` text: an optional header line, then a mask line and a value line per frame; any
number of lines per message). A malformed line gets ``{"type": "error", "line": N, "message": ...}``
back and the stream goes on with the next frame. A sender may also hand the viewers its sound: a text
message ``{"type": "audio", "frame": N}`` then one binary message, a WAV file that starts playing at the
sender's frame N; viewers get ``{"type": "audio", "id", "source_frame": N, "fps", "format": "wav", "bytes"}``
then the same bytes.

Safety: the server binds 127.0.0.1 unless told otherwise, and a non-loopback bind needs a token, which
every request but the static files must then carry (``?token=...`` or the ``X-Fapstream-Token`` header).
Viewers and senders are counted and bounded, an ingest message is bounded in size (aiohttp closes the
socket with 1009 beyond it), and each viewer has a one-message mailbox that the newest frame overwrites:
a slow or vanished viewer skips frames and never holds up the others or grows a queue.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import os
import resource
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, FapFormatError
from ..mpeg4.fapfile import FrameFeed
from ..util.checks import number
from ..util.optional import optional, require
from ..util.text import one_line
from .pacing import QUEUE_FRAMES, Pacer
from .solving import LiveSolver

FEATURE = "the live server"
# an optional part (pip install 'fapstream[live]'): a stand-in raising MissingDependency when aiohttp is absent
web = optional("aiohttp.web", "live", FEATURE, "aiohttp")

log = logging.getLogger("fapstream.live")

WEB_DIR = Path(__file__).resolve().parent / "web"
TOKEN_HEADER = "X-Fapstream-Token"
VIEWER_MESSAGE = 4096  # viewers send nothing but small control messages
LATENCY_WINDOW = 100_000  # frames the latency figures are taken over


def require_aiohttp(feature: str = FEATURE) -> None:
    """Raise MissingDependency (one line, with the install command) if aiohttp is absent."""
    require("aiohttp.web", "live", feature, "aiohttp")


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ServeConfig:
    """Where the server listens and what a client can make it hold."""

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    max_viewers: int = 16
    max_senders: int = 4
    max_message: int = 64 * 1024  # bytes of one ingest text message
    max_audio: int = 16 << 20  # bytes of one audio clip a sender hands on to the viewers
    queue_frames: int = QUEUE_FRAMES

    def check(self) -> "ServeConfig":
        """Raise ConfigError naming the setting that cannot be used."""
        if not is_loopback(self.host) and not self.token:
            raise ConfigError(f"host {self.host}: not a loopback address, so anyone who can reach it could drive "
                              f"the face; set the token option (clients then send ?token=SECRET or the "
                              f"{TOKEN_HEADER} header)")
        number(self.port, int, 0, 65535, "port (0: any free port)")
        for name, (lo, hi) in LIMITS.items():
            number(getattr(self, name), int, lo, hi, name)
        return self


# the bounds ServeConfig.check holds these settings to
LIMITS = {"max_viewers": (1, 1024), "max_senders": (1, 64), "max_message": (1024, 16 << 20),
          "max_audio": (1024, 256 << 20)}


class Viewer:
    """One viewer's socket and its mailbox of one message (the newest frame)."""

    def __init__(self, ws, number: int):
        self.ws = ws
        self.number = number
        self.sent = 0
        self.skipped = 0  # frames overwritten before this viewer took them
        self._slot: str | None = None
        self._audio: tuple[str, bytes] | None = None  # the newest audio clip: an announcement and its bytes
        self._event = asyncio.Event()

    def offer(self, data: str) -> None:
        """Put the newest frame in the mailbox (overwriting one not yet sent)."""
        if self._slot is not None:
            self.skipped += 1
        self._slot = data
        self._event.set()

    def offer_audio(self, announce: str, data: bytes) -> None:
        """Put the newest audio clip in the mailbox (an older one not yet sent is dropped)."""
        self._audio = (announce, data)
        self._event.set()

    async def run(self) -> None:
        """Send whatever is newest, as fast as this viewer takes it (audio before the frame it starts at)."""
        while not self.ws.closed:
            await self._event.wait()
            self._event.clear()
            audio, self._audio = self._audio, None
            if audio is not None:
                await self.ws.send_str(audio[0])
                await self.ws.send_bytes(audio[1])
            data, self._slot = self._slot, None
            if data is not None:
                await self.ws.send_str(data)
                self.sent += 1


class LiveServer:
    """The server of one live session: a solver, the bank asset, viewers, senders, an optional recorder."""

    def __init__(self, live: LiveSolver, glb_path: str, config: ServeConfig | None = None, recorder=None):
        self.live = live
        self.glb_path = glb_path
        self.config = (config or ServeConfig()).check()
        self.recorder = recorder
        self.viewers: set[Viewer] = set()
        self.senders = 0
        self.latest: str | None = None
        self.latest_audio: tuple[str, bytes] | None = None
        self.audio_clips = 0
        self.latency = deque(maxlen=LATENCY_WINDOW)  # seconds from a frame's arrival to its message
        self.errors = 0
        self._numbers = 0
        self._t0: float | None = None
        self._hello = json.dumps(live.hello(), separators=(",", ":"))

    # -- frames -------------------------------------------------------------------------------------
    def push(self, frame, arrival: float) -> None:
        """Solve a frame released at its time and hand it to every viewer."""
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        msg = self.live.solve(frame, now - self._t0)
        lat = time.perf_counter() - arrival
        msg["latency_ms"] = round(lat * 1e3, 3)
        data = json.dumps(msg, separators=(",", ":"))
        self.latest = data
        self.latency.append(lat)
        for v in self.viewers:
            v.offer(data)
        if self.recorder is not None:
            self.recorder.add(frame)

    def relay_audio(self, data: bytes, source_frame: int, sender: str, fps: float) -> None:
        """Hand a sender's audio clip (WAV bytes, starting at its frame ``source_frame`` of a ``fps`` stream) to
        every viewer."""
        self.audio_clips += 1
        announce = json.dumps({"type": "audio", "id": self.audio_clips, "source_frame": int(source_frame),
                               "fps": float(fps), "sender": sender, "format": "wav", "bytes": len(data)},
                              separators=(",", ":"))
        self.latest_audio = (announce, data)
        for v in self.viewers:
            v.offer_audio(announce, data)

    def pacer(self) -> Pacer:
        """A new source's pacer, releasing into :meth:`push`."""
        return Pacer(self.push, self.config.queue_frames).start()

    async def feed_lines(self, feed: FrameFeed, pacer: Pacer, text: str, reply) -> None:
        """Parse ``text`` (lines of .fap text) into frames for ``pacer``; a bad line is reported through
        ``reply(dict)`` (awaitable) and skipped."""
        for line in text.splitlines():
            headers = feed.headers
            try:
                frame = feed.feed(line)
            except FapFormatError as e:
                self.errors += 1
                await reply({"type": "error", "line": e.line, "message": one_line(str(e))})
                continue
            if frame is not None:
                await pacer.put(frame, feed.header.fps, restart=feed.headers != headers)

    async def _control(self, text: str, refuse) -> int | None:
        """A sender's JSON control message; returns the frame an announced audio clip starts at (else None)."""
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            await refuse(f"expected a JSON control message, got invalid JSON ({e.msg} at character {e.pos})")
            return None
        frame = obj.get("frame") if isinstance(obj, dict) else None
        if not isinstance(obj, dict) or obj.get("type") != "audio" or not isinstance(frame, int) or frame < 0:
            await refuse('expected {"type": "audio", "frame": N} (N >= 0: the frame the audio starts at), got '
                         f"{one_line(text[:80])}")
            return None
        return frame

    def stats(self) -> dict:
        """Frames, latency (ms: median, p99, max over the last frames), viewers, errors, memory."""
        lat = sorted(self.latency)

        def q(p):
            return round(lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3, 3) if lat else None

        return {"frames": self.live.count, "latency_ms": {"median": q(0.5), "p99": q(0.99), "max": q(1.0)},
                "viewers": [{"id": v.number, "sent": v.sent, "skipped": v.skipped} for v in self.viewers],
                "senders": self.senders, "errors": self.errors, "audio_clips": self.audio_clips,
                "rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
                "rss_now_mb": _rss_now_mb()}

    # -- HTTP ---------------------------------------------------------------------------------------
    def app(self):
        """The aiohttp application."""
        app = web.Application(middlewares=[self._auth_middleware()])
        app.router.add_get("/", self._index)
        app.router.add_get("/bank.glb", self._bank)
        app.router.add_get("/stats", self._stats)
        app.router.add_get("/ws", self._viewer)
        app.router.add_get("/ingest", self._ingest)
        app.router.add_static("/static/", WEB_DIR, follow_symlinks=False)
        return app

    def _auth_middleware(self):
        """Every request but the static files carries the token, when the server has one."""
        @web.middleware
        async def auth(request, handler):
            token = self.config.token
            if token and not request.path.startswith("/static/"):
                given = request.query.get("token") or request.headers.get(TOKEN_HEADER) or ""
                if not hmac.compare_digest(given.encode(), token.encode()):
                    raise web.HTTPUnauthorized(text=f"fapstream: this server needs its token (?token=... or the "
                                                    f"{TOKEN_HEADER} header)\n")
            return await handler(request)
        return auth

    async def _index(self, request):
        return web.FileResponse(WEB_DIR / "index.html", headers={"Cache-Control": "no-store"})

    async def _bank(self, request):
        return web.FileResponse(self.glb_path, headers={"Content-Type": "model/gltf-binary"})

    async def _stats(self, request):
        return web.json_response(self.stats())

    async def _viewer(self, request):
        if len(self.viewers) >= self.config.max_viewers:
            raise web.HTTPServiceUnavailable(text=f"fapstream: {self.config.max_viewers} viewers already watch "
                                                  "(the max_viewers limit)\n")
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=VIEWER_MESSAGE)
        await ws.prepare(request)
        self._numbers += 1
        viewer = Viewer(ws, self._numbers)
        await ws.send_str(self._hello)
        if self.latest_audio is not None:
            viewer.offer_audio(*self.latest_audio)
        if self.latest is not None:
            viewer.offer(self.latest)
        self.viewers.add(viewer)
        task = asyncio.get_running_loop().create_task(viewer.run())
        try:
            async for _ in ws:  # viewers only listen; reading keeps the close handshake and heartbeats working
                pass
        finally:
            self.viewers.discard(viewer)
            task.cancel()
            try:
                await task
            except (asyncio.CancelledError, ConnectionError, RuntimeError):
                pass  # a vanished viewer's last send fails; nothing to tell anyone
        return ws

    async def _ingest(self, request):
        if self.senders >= self.config.max_senders:
            raise web.HTTPServiceUnavailable(text=f"fapstream: {self.config.max_senders} senders already connected\n")
        cfg = self.config
        # aiohttp bounds every message by the largest kind (an audio clip); text is held to max_message below
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=max(cfg.max_message, cfg.max_audio))
        await ws.prepare(request)
        self.senders += 1
        self._numbers += 1
        feed = FrameFeed(name=f"ingest#{self._numbers}", fps=self.live.fps)
        pacer = self.pacer()
        audio_at: int | None = None  # an audio announcement's frame, waiting for its bytes

        async def reply(obj):
            if not ws.closed:
                await ws.send_json(obj)

        async def refuse(message):
            self.errors += 1
            await reply({"type": "error", "line": None, "message": f"{feed.path}: {message}"})

        try:
            async for msg in ws:
                if msg.type == web.WSMsgType.TEXT and len(msg.data) > cfg.max_message:
                    await refuse(f"expected a text message of at most {cfg.max_message} bytes, got {len(msg.data)}")
                elif msg.type == web.WSMsgType.TEXT and msg.data.lstrip().startswith("{"):
                    audio_at = await self._control(msg.data, refuse)
                elif msg.type == web.WSMsgType.TEXT:
                    await self.feed_lines(feed, pacer, msg.data, reply)
                elif msg.type == web.WSMsgType.BINARY and audio_at is not None:
                    if msg.data[:4] == b"RIFF" and msg.data[8:12] == b"WAVE" and len(msg.data) <= cfg.max_audio:
                        self.relay_audio(msg.data, audio_at, feed.path, feed.header.fps)
                    else:
                        await refuse(f"expected a WAV file of at most {cfg.max_audio} bytes after the audio "
                                     f"announcement, got {len(msg.data)} bytes starting {msg.data[:4]!r}")
                    audio_at = None
                elif msg.type == web.WSMsgType.BINARY:
                    await refuse(f"expected text messages (.fap lines), got {len(msg.data)} bytes of binary "
                                 "(audio goes after an {\"type\": \"audio\", \"frame\": N} message)")
                elif msg.type == web.WSMsgType.ERROR:  # e.g. a message over aiohttp's limit: it closes with 1009
                    self.errors += 1
                    log.warning("%s: %s", feed.path, one_line(str(ws.exception())))
            await pacer.drain()  # a sender that sent a burst and left still gets its frames played
        finally:
            self.senders -= 1
            await pacer.stop()
        return ws


def _rss_now_mb() -> float | None:
    """This process's resident memory now (MB), from /proc (None elsewhere)."""
    try:
        with open(f"/proc/{os.getpid()}/statm") as f:
            return round(int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6, 1)
    except OSError:
        return None
