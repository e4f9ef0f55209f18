"""The live server: HTTP and WebSocket on one port (aiohttp).

Routes: ``GET /`` the viewer page, ``/static/...`` its scripts and three.js, ``GET /bank.glb`` the bank
(:func:`fapstream.gltf.writer.write_gltf`, the targets the solver animates; for a bank built from a glTF or VRM
avatar, that file itself, read when asked: a ``.gltf`` packed as one ``.glb`` by
:func:`fapstream.gltf.avatar.avatar_glb`; a file gone or changed since the server started is a one-line 404 or 409
and nothing else stops), ``GET /stats`` JSON figures, WebSocket ``/ws`` for viewers (see :mod:`.solving` for the
messages; ``/ws?weights=arkit`` adds ARKit-52 weights to the hello and every frame, :class:`.solving.ArkitFeed`,
any other ``weights`` value is a 400) and WebSocket ``/ingest`` for senders (``.fap`` text: an optional header
line, then a mask line and a value line per frame; any number of lines per message). A malformed line gets
``{"type": "error", "line": N, "message": ...}`` back and the stream goes on with the next frame. A sender may
also hand the viewers its sound: a text message ``{"type": "audio", "frame": N}`` then one binary message, a WAV
file that starts playing at the sender's frame N; viewers get ``{"type": "audio", "id", "source_frame": N, "fps",
"format": "wav", "bytes"}`` then the same bytes.

Safety: the server binds 127.0.0.1 unless told otherwise, and a non-loopback bind needs a token, which
every request but the static files must then carry (``?token=...`` or the ``X-Fapstream-Token`` header).
Every request's ``Host`` must be a loopback name, the bound address (any IP address when bound to all of
them) or in the allow_host option, so a web page whose name was re-pointed at 127.0.0.1 (DNS rebinding)
gets 421; a WebSocket whose ``Origin`` is not the server's own (a loopback name, the bound address or an
allowed host, at the server's port) nor in the allow_origin option gets 403, so a page the user visits
cannot drive or watch the face. Clients that send no ``Origin`` (not browsers: :mod:`.send`) are let in.
Slots free as soon as a client goes; a client that stops answering the heartbeat ping (a half-open
connection) is dropped. On shutdown every socket is closed with a short timeout.
Viewers and senders are counted and bounded, an ingest message is bounded in size (aiohttp closes the
socket with 1009 beyond it), and each viewer has a mailbox of one message per source that the source's
newest frame overwrites: a slow or vanished viewer skips frames and never holds up the others or grows a
queue, and two sources' frames released at the same moment both reach a viewer that keeps up.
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
from urllib.parse import urlsplit

from ..errors import BankError, ConfigError, FapFormatError, FapstreamError
from ..mpeg4.fapfile import FrameFeed
from ..util.checks import number
from ..util.optional import optional, require
from ..util.text import one_line
from .pacing import QUEUE_FRAMES, Pacer, SourceGone
from .solving import ArkitFeed, LiveSolver

FEATURE = "the live server"
# an optional part (pip install 'fapstream[live]'): a stand-in raising MissingDependency when aiohttp is absent
web = optional("aiohttp.web", "live", FEATURE, "aiohttp")

log = logging.getLogger("fapstream.live")

WEB_DIR = Path(__file__).resolve().parent / "web"
TOKEN_HEADER = "X-Fapstream-Token"
VIEWER_MESSAGE = 4096  # viewers send nothing but small control messages
FAST_BUFFER = 64 * 1024  # bytes waiting in a viewer's socket below which a frame is written to it at once
CLOSE_TIMEOUT = 0.5  # seconds a socket is given to answer our close before it is cut
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
WILDCARD = ("0.0.0.0", "::", "")
WS_PATHS = ("/ws", "/ingest")
LATENCY_WINDOW = 100_000  # frames the latency figures are taken over
REPLY_CHARS = 1000  # an error reply's message is one line cut there (a bad line may quote 64 KiB of tokens)
WEIGHTS_KINDS = ("arkit",)  # what a viewer may ask for with /ws?weights=KIND besides the bank's own weights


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
    allow_origin: tuple[str, ...] = ()  # WebSocket origins let in besides the server's own (scheme://host:port)
    allow_host: tuple[str, ...] = ()  # Host names served besides the loopback names and the bound address
    heartbeat: float = 10.0  # seconds between pings; a client silent for 1.5 times that is dropped

    def check(self) -> "ServeConfig":
        """Raise ConfigError naming the setting that cannot be used."""
        for origin in self.allow_origin:
            parts = urlsplit(str(origin))
            if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/") \
                    or parts.query or parts.fragment:
                raise ConfigError(f"allow_origin {origin!r}: expected an origin such as http://example.org:8080 "
                                  "(scheme, host and optional port, nothing after)")
        for host in self.allow_host:
            if not isinstance(host, str) or not host or any(c in host for c in "/ @?#") or host != host.strip():
                raise ConfigError(f"allow_host {host!r}: expected a host name or address such as face.example")
        number(self.heartbeat, float, 0.1, 3600.0, "heartbeat (seconds)")
        if not is_loopback(self.host) and not self.token:
            raise ConfigError(f"host {self.host}: not a loopback address, so anyone who can reach it could drive "
                              f"the face; set the token option (clients then send ?token=SECRET or the "
                              f"{TOKEN_HEADER} header)")
        number(self.port, int, 0, 65535, "port (0: any free port)")
        for name, (lo, hi) in LIMITS.items():
            number(getattr(self, name), int, lo, hi, name)
        return self


def host_name(host: str) -> str:
    """The name part of a Host header (``[::1]:8765`` -> ``::1``, ``Face.Example.:80`` -> ``face.example``)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    if host.count(":") == 1:
        host = host.split(":", 1)[0]
    return host.rstrip(".")


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


class Guard:
    """The Host and Origin checks of one server (its bound address and the allow options)."""

    def __init__(self, config: ServeConfig):
        self.bound = host_name(config.host) if ":" not in config.host else config.host.strip("[]").lower()
        self.names = {*LOOPBACK_NAMES, self.bound, *(host_name(h) for h in config.allow_host)}
        self.origins = {str(o).lower().rstrip("/") for o in config.allow_origin}

    def host_ok(self, host: str | None) -> bool:
        """True for no Host (not a browser), a loopback name or address, the bound address or an allowed host;
        bound to every address, any IP address (a name there could be re-pointed, an address cannot)."""
        if host is None:
            return True
        name = host_name(host)
        if name in self.names or (_is_ip(name) and is_loopback(name)):
            return True
        return self.bound in WILDCARD and _is_ip(name)

    def origin_ok(self, origin: str | None, port: int | None) -> bool:
        """True for no Origin, an allowed origin, or the server's own: http(s) to a host :meth:`host_ok` takes,
        at ``port`` (the port the request came in on)."""
        if origin is None:
            return True
        if origin.lower().rstrip("/") in self.origins:
            return True
        try:
            parts = urlsplit(origin)
            given = parts.port or {"http": 80, "https": 443}.get(parts.scheme)
        except ValueError:
            return False
        return parts.scheme in ("http", "https") and bool(parts.hostname) and given == port \
            and self.host_ok(f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname)


# the bounds ServeConfig.check holds these settings to
LIMITS = {"max_viewers": (1, 1024), "max_senders": (1, 64), "max_message": (1024, 16 << 20),
          "max_audio": (1024, 256 << 20)}


def utf8_size(text: str) -> int:
    """Bytes of ``text`` in UTF-8, as it came over the wire (a character may take up to four)."""
    return len(text) if text.isascii() else len(text.encode())


async def send_text(ws, data: bytes) -> None:
    """Send UTF-8 ``data`` as a text message (encoded once for every viewer, where aiohttp can take bytes)."""
    send_frame = getattr(ws, "send_frame", None)
    if send_frame is not None:
        await send_frame(data, web.WSMsgType.TEXT)
    else:
        await ws.send_str(data.decode())


def text_frame(payload: bytes) -> bytes:
    """``payload`` as one unmasked, uncompressed WebSocket text frame (RFC 6455 5.2): what a server sends."""
    n = len(payload)
    if n < 126:
        head = bytes((0x81, n))
    elif n < 1 << 16:
        head = bytes((0x81, 126)) + n.to_bytes(2, "big")
    else:
        head = bytes((0x81, 127)) + n.to_bytes(8, "big")
    return head + payload


class Viewer:
    """One viewer's socket and its mailbox: the newest frame of each source (at most one message a source).

    A viewer that keeps up (nothing waiting in its mailbox, its socket's buffer nearly empty) gets a frame
    written straight to its socket, the frame built once for every viewer: a hundred viewers then cost a
    hundred writes, not a hundred task switches and encodings. Any other goes through the mailbox."""

    def __init__(self, ws, number: int, transport=None, arkit: bool = False):
        self.ws = ws
        self.arkit = arkit  # it asked for ARKit weights (/ws?weights=arkit): it gets the frames that carry them
        self.transport = transport  # the socket under ws (its viewers' WebSocket is uncompressed)
        self._sending = False
        self.number = number
        self.sent = 0
        self.skipped = 0  # frames overwritten before this viewer took them
        self._slots: dict = {}  # source -> its newest frame message not yet sent
        self._audio: tuple[str, bytes] | None = None  # the newest audio clip: an announcement and its bytes
        self._event = asyncio.Event()

    def offer(self, data: bytes, source=None, frame: bytes | None = None) -> None:
        """Send the newest frame of ``source`` now (``frame``: ``data`` as a WebSocket frame) if this viewer
        keeps up, else put it in the mailbox (overwriting that source's one not yet sent)."""
        t = self.transport
        if frame is not None and t is not None and not self._sending and not self._slots and self._audio is None \
                and not self.ws.closed and not t.is_closing() and t.get_write_buffer_size() < FAST_BUFFER:
            t.write(frame)
            self.sent += 1
            return
        if self._slots.pop(source, None) is not None:
            self.skipped += 1
        self._slots[source] = data
        self._event.set()

    def offer_audio(self, announce: str, data: bytes) -> None:
        """Put the newest audio clip in the mailbox (an older one not yet sent is dropped)."""
        self._audio = (announce, data)
        self._event.set()

    async def run(self) -> None:
        """Send whatever is newest, as fast as this viewer takes it (audio before the frame it starts at)."""
        while not self.ws.closed:
            self._sending = False
            await self._event.wait()
            self._event.clear()
            self._sending = True
            audio, self._audio = self._audio, None
            if audio is not None:
                await self.ws.send_str(audio[0])
                await self.ws.send_bytes(audio[1])
            frames, self._slots = self._slots, {}  # a frame offered meanwhile waits for the next round
            for data in frames.values():
                await send_text(self.ws, data)
                self.sent += 1


class LiveServer:
    """The server of one live session: a solver, the bank asset, viewers, senders, an optional recorder."""

    def __init__(self, live: LiveSolver, glb_path: str | None, config: ServeConfig | None = None, recorder=None,
                 arkit: ArkitFeed | None = None):
        self.live = live
        self.glb_path = glb_path  # the bank's .glb (unused for an avatar bank: its file is served)
        self.avatar_file = _file_identity(live.avatar.source) if live.avatar is not None else None
        self.arkit = arkit if arkit is not None else ArkitFeed(live)
        self._arkit_build = None  # the future of the fitted mapping's solver being built, once a viewer asked
        self._hello_arkit: str | None = None
        self.latest_arkit: tuple[int, bytes] | None = None  # (frame count, the newest frame message with ARKit weights)
        self.config = (config or ServeConfig()).check()
        self.recorder = recorder
        self.viewers: set[Viewer] = set()
        self.senders = 0  # connected senders (WebSocket and TCP)
        self.playing_out = 0  # senders gone after a clean close whose queued frames still play (they keep a slot)
        self.sockets: set = set()  # every open WebSocket, closed on shutdown
        self.tasks: set = set()  # the tasks of other clients (TCP senders), cancelled on shutdown
        self.closing = False  # shutting down: no draining, no new clients
        self.guard = Guard(self.config)
        self.latest: bytes | None = None  # the newest frame message, UTF-8
        self.latest_audio: tuple[str, bytes] | None = None
        self.audio_clips = 0
        self.latency = deque(maxlen=LATENCY_WINDOW)  # seconds from a frame's arrival to its message
        self.errors = 0
        self._numbers = 0
        self._t0: float | None = None
        self._hello = json.dumps(live.hello(), separators=(",", ":"))

    # -- frames -------------------------------------------------------------------------------------
    def push(self, frame, arrival: float, source=None) -> None:
        """Solve a frame released at its time and hand it to every viewer (``source``: its mailbox key)."""
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        msg = self.live.solve(frame, now - self._t0)
        lat = time.perf_counter() - arrival
        msg["latency_ms"] = round(lat * 1e3, 3)
        data = json.dumps(msg, separators=(",", ":")).encode()
        self.latest = data
        self.latency.append(lat)
        wire = text_frame(data)
        adata = awire = None
        if any(v.arkit for v in self.viewers) and self.arkit.ready:
            msg["arkit"] = self.arkit.frame(frame, now - self._t0)
            msg["latency_ms"] = round((time.perf_counter() - arrival) * 1e3, 3)
            adata = json.dumps(msg, separators=(",", ":")).encode()
            self.latest_arkit = (self.live.count, adata)
            awire = text_frame(adata)
        else:
            self.arkit.skip(frame)
        for v in self.viewers:
            if v.arkit:
                v.offer(adata, source, awire)
            else:
                v.offer(data, source, wire)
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
        """A new source's pacer, releasing into :meth:`push` under a key of its own."""
        key = object()
        return Pacer(lambda frame, arrival: self.push(frame, arrival, key), self.config.queue_frames).start()

    async def feed_lines(self, feed: FrameFeed, pacer: Pacer, text: str, reply, alive=None) -> None:
        """Parse ``text`` (lines of .fap text) into frames for ``pacer``; a bad line is reported through
        ``reply(dict)`` (awaitable) and skipped; ``alive()`` false while waiting for queue room: SourceGone."""
        for line in text.splitlines():
            headers = feed.headers
            try:
                frame = feed.feed(line)
            except FapFormatError as e:
                self.errors += 1
                await reply({"type": "error", "line": e.line, "message": one_line(str(e), REPLY_CHARS)})
                continue
            if frame is not None:
                await pacer.put(frame, feed.header.fps, restart=feed.headers != headers, alive=alive)

    async def _control(self, text: str, refuse) -> int | None:
        """A sender's JSON control message; returns the frame an announced audio clip starts at (else None)."""
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            await refuse(f"expected a JSON control message, got invalid JSON ({e.msg} at character {e.pos})")
            return None
        except (ValueError, RecursionError) as e:  # an integer of over 4300 digits, nesting deeper than Python goes
            await refuse(f"expected a JSON control message, got JSON that cannot be read ({one_line(e, 120)})")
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
                "senders": self.senders, "playing_out": self.playing_out, "errors": self.errors,
                "audio_clips": self.audio_clips,
                "rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
                "rss_now_mb": _rss_now_mb()}

    # -- HTTP ---------------------------------------------------------------------------------------
    def app(self):
        """The aiohttp application."""
        app = web.Application(middlewares=[self._guard_middleware(), self._auth_middleware()])
        app.router.add_get("/", self._index)
        app.router.add_get("/bank.glb", self._bank)
        app.router.add_get("/stats", self._stats)
        app.router.add_get("/ws", self._viewer)
        app.router.add_get("/ingest", self._ingest)
        app.router.add_static("/static/", WEB_DIR, follow_symlinks=False)
        return app

    def _guard_middleware(self):
        """Host on every request (DNS rebinding), Origin on the WebSockets (other web pages)."""
        @web.middleware
        async def guard(request, handler):
            host = request.headers.get("Host")
            if not self.guard.host_ok(host):
                raise web.HTTPMisdirectedRequest(text=f"fapstream: Host {one_line(host)[:100]!r} is not this "
                                                      "server's; expected a loopback name, the bound address or "
                                                      "an allowed host\n")
            origin = request.headers.get("Origin")
            if request.path in WS_PATHS and origin is not None:
                sock = request.transport.get_extra_info("sockname") if request.transport is not None else None
                if not self.guard.origin_ok(origin, sock[1] if sock else None):
                    raise web.HTTPForbidden(text=f"fapstream: a WebSocket from origin {one_line(origin)[:100]!r} "
                                                 "is refused; expected this server's own origin or an allowed "
                                                 "origin\n")
            return await handler(request)
        return guard

    def _websocket(self, max_msg_size: int, compress: bool = True):
        """A WebSocket with this server's heartbeat and close timeout (``compress``: accept permessage-deflate;
        off for viewers, where deflating every frame once per viewer costs more than the bytes it saves)."""
        return web.WebSocketResponse(heartbeat=self.config.heartbeat, max_msg_size=max_msg_size,
                                     timeout=CLOSE_TIMEOUT, compress=compress)

    async def close_all(self) -> None:
        """Shutdown: refuse new clients, close every socket (going away), cut those that do not answer in time."""
        self.closing = True
        socks = list(self.sockets)

        async def close(ws):
            try:
                await asyncio.wait_for(ws.close(code=1001, message=b"server shutting down"), CLOSE_TIMEOUT)
            except (asyncio.TimeoutError, ConnectionError, RuntimeError):
                pass

        await asyncio.gather(*(close(ws) for ws in socks), return_exceptions=True)
        for ws in socks:
            req = getattr(ws, "_req", None)
            if req is not None and req.transport is not None and not req.transport.is_closing():
                req.transport.abort()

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
        if self.live.avatar is None:
            return web.FileResponse(self.glb_path, headers={"Content-Type": "model/gltf-binary"})
        source = self.live.avatar.source
        now = _file_identity(source)
        if now is None:
            raise self._bank_refused(web.HTTPNotFound, f"{source}: no such avatar file (it was there when the server "
                                                         "started: moved or deleted?)")
        if now != self.avatar_file:
            raise self._bank_refused(web.HTTPConflict, f"{source}: the avatar file changed since the server started, "
                                                         "and the frames drive the targets it had then; restart the "
                                                         "server to serve it")
        if not source.lower().endswith(".gltf"):
            return web.FileResponse(source, headers={"Content-Type": "model/gltf-binary"})
        from ..gltf.avatar import avatar_glb

        try:  # its buffers and images packed as one .glb
            data = await asyncio.get_running_loop().run_in_executor(None, avatar_glb, source)
        except (BankError, OSError) as e:  # a part of it gone (its .bin, an image)
            raise self._bank_refused(web.HTTPNotFound, str(e)) from None
        return web.Response(body=data, content_type="model/gltf-binary")

    def _bank_refused(self, kind, message: str):
        """The answer of kind ``kind`` (an aiohttp HTTP error) to /bank.glb: one line, logged; the server goes on."""
        self.errors += 1
        message = one_line(message, REPLY_CHARS)
        log.warning("/bank.glb: %s", message)
        return kind(text=f"fapstream: {message}\n")

    async def _stats(self, request):
        return web.json_response(self.stats())

    async def _arkit_hello(self) -> str:
        """The hello of a viewer that asked for ARKit weights, once the feed can answer (the fitted mapping's solver
        is built off the loop when the first such viewer comes; a failure is raised to every one)."""
        if not self.arkit.ready:
            if self._arkit_build is None:
                self._arkit_build = asyncio.get_running_loop().run_in_executor(None, self.arkit.prepare)
            await asyncio.shield(self._arkit_build)
        if self._hello_arkit is None:
            self._hello_arkit = json.dumps(dict(self.live.hello(), arkit=self.arkit.hello()), separators=(",", ":"))
        return self._hello_arkit

    async def _viewer(self, request):
        if self.closing:
            raise web.HTTPServiceUnavailable(text="fapstream: the server is shutting down\n")
        if len(self.viewers) >= self.config.max_viewers:
            raise web.HTTPServiceUnavailable(text=f"fapstream: {self.config.max_viewers} viewers already watch "
                                                  "(the max_viewers limit)\n")
        kind = request.query.get("weights")
        if kind is not None and kind not in WEIGHTS_KINDS:
            raise web.HTTPBadRequest(text=f"fapstream: weights={one_line(kind)[:40]!r}: expected weights=arkit "
                                          "(ARKit-52 weights in every frame) or no weights parameter\n")
        ws = self._websocket(VIEWER_MESSAGE, compress=False)
        await ws.prepare(request)
        self._numbers += 1
        viewer = Viewer(ws, self._numbers, request.transport, arkit=kind == "arkit")
        self.sockets.add(ws)
        task = None
        try:
            if viewer.arkit:
                try:
                    hello = await self._arkit_hello()
                except FapstreamError as e:
                    self.errors += 1
                    log.warning("ARKit weights: %s", one_line(str(e)))
                    await ws.send_json({"type": "error", "line": None,
                                        "message": f"ARKit weights: {one_line(str(e), REPLY_CHARS)}"})
                    await ws.close(code=1011, message=b"no ARKit weights")
                    return ws
            else:
                hello = self._hello
            await ws.send_str(hello)
            self.viewers.add(viewer)  # frames after the hello
            if self.latest_audio is not None:
                viewer.offer_audio(*self.latest_audio)
            if viewer.arkit:
                if self.latest_arkit is not None and self.latest_arkit[0] == self.live.count:
                    viewer.offer(self.latest_arkit[1])
            elif self.latest is not None:
                viewer.offer(self.latest)
            task = asyncio.get_running_loop().create_task(viewer.run())
            async for _ in ws:  # viewers only listen; reading keeps the close handshake and heartbeats working
                pass
        except ConnectionError:
            pass  # a viewer gone before its hello: nothing to tell anyone
        finally:
            self.viewers.discard(viewer)
            self.sockets.discard(ws)
            if task is not None:
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, ConnectionError, RuntimeError):
                    pass  # a vanished viewer's last send fails; nothing to tell anyone
        return ws

    def slots_full(self) -> bool:
        """True when every sender slot is taken (connected senders, and gone ones whose frames still play)."""
        return self.senders + self.playing_out >= self.config.max_senders

    async def play_out(self, pacer: Pacer, clean: bool) -> None:
        """After a sender left: play its queued frames if it closed cleanly (keeping its slot meanwhile; a
        frame is held at most the pacer's MAX_GAP), else drop them; then stop its pacer."""
        try:
            if clean and not self.closing:
                self.playing_out += 1
                try:
                    await pacer.drain()
                finally:
                    self.playing_out -= 1
        finally:
            await pacer.stop()

    async def _ingest(self, request):
        if self.closing:
            raise web.HTTPServiceUnavailable(text="fapstream: the server is shutting down\n")
        if self.slots_full():
            raise web.HTTPServiceUnavailable(text=f"fapstream: {self.config.max_senders} senders already connected\n")
        cfg = self.config
        # aiohttp bounds every message by the largest kind (an audio clip); text is held to max_message below
        ws = self._websocket(max(cfg.max_message, cfg.max_audio))
        await ws.prepare(request)
        self.senders += 1
        self.sockets.add(ws)
        self._numbers += 1
        feed = FrameFeed(name=f"ingest#{self._numbers}", fps=self.live.fps)
        pacer = self.pacer()
        audio_at: int | None = None  # an audio announcement's frame, waiting for its bytes
        clean = False  # the sender closed with a close handshake (not vanished, not timed out)

        def alive():
            return not ws.closed and request.transport is not None and not request.transport.is_closing()

        async def reply(obj):
            if alive():
                try:
                    await ws.send_json(obj)
                except ConnectionError:  # the sender is gone: its answers go nowhere
                    pass

        async def refuse(message):
            self.errors += 1
            await reply({"type": "error", "line": None, "message": f"{feed.path}: {message}"})

        try:
            async for msg in ws:
                if msg.type == web.WSMsgType.TEXT and utf8_size(msg.data) > cfg.max_message:
                    await refuse(f"expected a text message of at most {cfg.max_message} bytes, got "
                                 f"{utf8_size(msg.data)}")
                elif msg.type == web.WSMsgType.TEXT and msg.data.lstrip().startswith("{"):
                    audio_at = await self._control(msg.data, refuse)
                elif msg.type == web.WSMsgType.TEXT:
                    await self.feed_lines(feed, pacer, msg.data, reply, alive)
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
                elif msg.type == web.WSMsgType.ERROR:
                    exc = ws.exception()
                    if isinstance(exc, (asyncio.TimeoutError, ConnectionError)):  # heartbeat timeout, reset
                        log.info("%s: gone (%s)", feed.path, one_line(str(exc)) or type(exc).__name__)
                    else:  # e.g. a message over aiohttp's limit: it closes with 1009
                        self.errors += 1
                        log.warning("%s: %s", feed.path, one_line(str(exc)) or type(exc).__name__)
            clean = ws.close_code in (1000, 1001) and ws.exception() is None
        except (SourceGone, ConnectionError) as e:
            log.info("%s: gone (%s)", feed.path, one_line(str(e)) or type(e).__name__)
        finally:
            self.senders -= 1
            self.sockets.discard(ws)
            # a sender that sent a burst and left cleanly still gets its frames played
            await self.play_out(pacer, clean)
        return ws


def _file_identity(path: str) -> tuple[int, int] | None:
    """(size, modification time in ns) of the file at ``path``, or None when there is none."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_size, st.st_mtime_ns) if os.path.isfile(path) else None


def _rss_now_mb() -> float | None:
    """This process's resident memory now (MB), from /proc (None elsewhere)."""
    try:
        with open(f"/proc/{os.getpid()}/statm") as f:
            return round(int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6, 1)
    except OSError:
        return None
