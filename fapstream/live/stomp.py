"""STOMP, the text protocol ActiveMQ speaks besides OpenWire, through stomp.py (``pip install 'fapstream[greta]'``,
imported when a STOMP URL is first used): the bus Greta's FAP frames travel on.

- :class:`StompUrl`: ``stomp://[USER:PASSWORD@]HOST[:PORT]/topic/NAME`` (or ``/queue/NAME``), checked, the
  password never shown;
- :class:`Connection`: one STOMP 1.2 connection (heart-beats both ways, so a broker that vanishes without closing
  the socket is noticed): :meth:`~Connection.open` waits for the broker's CONNECTED within ``CONNECT_TIMEOUT`` and
  says in one line why it could not connect; :meth:`~Connection.send_text` sends a text body *without* a
  content-length header, which ActiveMQ delivers to JMS consumers as a TextMessage (with one it makes a
  BytesMessage, which Greta ignores); :meth:`~Connection.subscribe` waits for the broker's receipt;
- :class:`Subscriber`: a subscription kept up by a thread of its own: reconnects with a backoff from
  ``BACKOFF_FIRST`` to ``BACKOFF_MAX`` seconds when the broker is down at the start or goes away, one log line
  when the connection fails or is lost and one when it is back, never one per attempt;
- :class:`FrameGuard`: every incoming STOMP frame is measured while it arrives (its headers, then its
  content-length or up to its NUL); one beyond ``MAX_MESSAGE`` bytes cuts the connection before it is held whole
  (stomp.py itself buffers a frame until its end), and the subscriber reconnects: a non-durable topic subscription
  does not get the message again.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable
from urllib.parse import unquote, urlsplit

from ..errors import ConfigError, FapstreamError
from ..util.optional import require
from ..util.text import one_line

log = logging.getLogger("fapstream.live")

FEATURE = "STOMP (Greta's ActiveMQ topics)"
DEFAULT_PORT = 61613  # ActiveMQ's STOMP connector
MAX_MESSAGE = 1 << 20  # bytes of one incoming frame: over 2,000 frames of all 68 FAPs (80 s of Greta at 25 fps)
CONNECT_TIMEOUT = 10.0  # seconds for the socket, the broker's CONNECTED, a receipt
HEARTBEAT_MS = 4000  # heart-beats asked for both ways; silence for 1.5 times that is a lost connection
BACKOFF_FIRST = 0.25  # seconds before the first reconnection attempt, doubled after each failure
BACKOFF_MAX = 5.0  # seconds between attempts at most
CLOSE_WAIT = 2.0  # seconds a closing connection waits for the broker's DISCONNECT receipt (frames sent before it)
SUBSCRIPTION_ID = "fapstream"
SCHEMES = ("stomp",)


class BrokerUnavailable(FapstreamError, ConnectionError):
    """The broker could not be reached or refused us: the message says why, in one line."""


def require_stomp():
    """stomp.py (MissingDependency naming the extra when it is absent), its own log lines silenced: every failure
    they would report (each connection attempt's) is reported here once, in one line."""
    stomp = require("stomp", "greta", FEATURE, "stomp.py")
    quiet = logging.getLogger("stomp.py")
    if quiet.level == logging.NOTSET:  # an application that set a level keeps it
        quiet.setLevel(logging.CRITICAL)
    return stomp


@dataclass(frozen=True)
class StompUrl:
    """A broker and a destination: ``stomp://[USER:PASSWORD@]HOST[:PORT]/topic/NAME``."""

    host: str
    port: int
    destination: str  # /topic/NAME or /queue/NAME, as STOMP names it
    login: str | None = None
    passcode: str | None = None

    @classmethod
    def parse(cls, text: str) -> "StompUrl":
        """The URL's parts; ConfigError naming what was expected."""
        expected = "expected stomp://HOST:PORT/topic/NAME (such as stomp://127.0.0.1:61613/topic/greta.FAP)"
        try:
            parts = urlsplit(text)
            port = parts.port
        except ValueError as e:
            raise ConfigError(f"{one_line(text, 200)}: {one_line(e, 100)}; {expected}") from None
        if parts.scheme not in SCHEMES or not parts.hostname:
            raise ConfigError(f"{one_line(text, 200)}: {expected}")
        if parts.query or parts.fragment:
            raise ConfigError(f"{one_line(text, 200)}: nothing may follow the destination; {expected}")
        kind, _, name = parts.path.lstrip("/").partition("/")
        if kind not in ("topic", "queue") or not name or any(c.isspace() or ord(c) < 32 for c in name):
            raise ConfigError(f"{one_line(text, 200)}: destination {parts.path or '(none)'!r}: {expected} or "
                              "/queue/NAME")
        return cls(parts.hostname, port or DEFAULT_PORT, f"/{kind}/{name}",
                   unquote(parts.username) if parts.username else None,
                   unquote(parts.password) if parts.password is not None else None)

    def __str__(self) -> str:  # never the password
        host = f"[{self.host}]" if ":" in self.host else self.host
        user = f"{self.login}@" if self.login else ""
        return f"stomp://{user}{host}:{self.port}{self.destination}"


class FrameGuard:
    """Wraps a stomp.py transport's ``receive()``: measures each STOMP frame while it arrives and, once one grows past
    ``limit`` bytes, calls ``on_oversized(size)``, hands on the complete frames read before it and then answers as a
    closed socket would (no bytes)."""

    def __init__(self, receive: Callable[[], bytes], limit: int, on_oversized: Callable[[int], None]):
        self._receive = receive
        self.limit = int(limit)
        self._on_oversized = on_oversized
        self.tripped = False
        self._reset()

    def _reset(self) -> None:
        self._size = 0  # bytes of the frame so far
        self._line = bytearray()  # the header line being read
        self._command = False  # its command line is in
        self._length: int | None = None  # its content-length header
        self._body: int | None = None  # body bytes (and the NUL) still to come: None before the body, -1 up to a NUL

    def __call__(self) -> bytes:
        if self.tripped:
            return b""
        data = self._receive()
        cut = self._scan(data) if data else None
        if cut is not None:  # the frames before the big one still go through; the next read ends the connection
            self.tripped = True
            self._on_oversized(self._size)
            return data[:cut]
        return data

    def _scan(self, data: bytes) -> int | None:
        """Follow ``data`` through the frames; once a frame is over the limit, where it starts in ``data`` (0 when
        it started in an earlier read), else None."""
        i, n = 0, len(data)
        start = 0  # where the frame being read starts in data
        while i < n:
            if self._body is None:  # the command and the headers, a line at a time
                if self._size == 0:
                    while i < n and data[i] in b"\r\n":  # heart-beats between frames
                        i += 1
                    if i == n:
                        return None
                    start = i
                k = data.find(b"\n", i)
                end = n if k < 0 else k + 1
                self._size += end - i
                if self._size > self.limit:
                    return start
                self._line += data[i:n if k < 0 else k]
                i = end
                if k >= 0:
                    line = bytes(self._line).rstrip(b"\r")
                    self._line.clear()
                    if not self._command:
                        self._command = True
                    elif not line:  # the blank line after the headers
                        self._body = -1 if self._length is None else self._length + 1
                    elif self._length is None and line.startswith(b"content-length:"):
                        try:
                            self._length = max(0, int(line[15:].strip()))
                        except ValueError:
                            pass
                continue
            if self._body < 0:  # a body up to its NUL
                k = data.find(b"\x00", i)
                end = n if k < 0 else k + 1
            else:  # content-length bytes, then the NUL
                k = i + self._body - 1 if n - i >= self._body else -1
                end = n if k < 0 else k + 1
                self._body -= end - i
            self._size += end - i
            i = end
            if self._size > self.limit:
                return start
            if k >= 0:
                self._reset()
        return None


class _Listener:
    """stomp.py's callbacks for one :class:`Connection` (stomp.py calls ``on_<frame>`` by name)."""

    def __init__(self, owner: "Connection"):
        self.owner = owner

    def on_connected(self, frame):
        self.owner.connected.set()

    def on_error(self, frame):
        body = frame.body[:200].decode("utf-8", "replace") if isinstance(frame.body, bytes) else str(frame.body)
        self.owner.broker_error(frame.headers.get("message") or one_line(body) or "no reason given")

    def on_receipt(self, frame):
        self.owner.receipts.add(frame.headers.get("receipt-id"))
        self.owner.receipt.set()

    def on_message(self, frame):
        if self.owner.on_message is not None:
            self.owner.on_message(frame.headers, frame.body)

    def on_heartbeat_timeout(self):
        self.owner.lost_reason = self.owner.lost_reason or \
            f"no heart-beat from the broker for {1.5 * HEARTBEAT_MS / 1000:g} s"

    def on_disconnected(self):
        self.owner.closed()


class Connection:
    """One STOMP 1.2 connection to ``url``'s broker; ``on_message(headers, body_bytes)`` is called from stomp.py's
    thread, ``on_lost(reason)`` once when an open connection ends without :meth:`close`."""

    def __init__(self, url: StompUrl, on_message=None, on_lost=None, limit: int = MAX_MESSAGE):
        stomp = require_stomp()
        self.url = url
        self.on_message, self.on_lost = on_message, on_lost
        self.connected = threading.Event()
        self.gone = threading.Event()
        self.receipt = threading.Event()
        self.receipts: set = set()
        self.error: str | None = None
        self.lost_reason: str | None = None
        self._closing = False
        # auto_content_length=False: a text body goes without content-length (a TextMessage for JMS consumers);
        # auto_decode=False: bodies stay bytes (decoded by the caller, so bad text is reported, not replaced)
        self._conn = stomp.Connection12([(url.host, url.port)], reconnect_attempts_max=1, try_loopback_connect=False,
                                        timeout=CONNECT_TIMEOUT, heartbeats=(HEARTBEAT_MS, HEARTBEAT_MS),
                                        auto_content_length=False, auto_decode=False)
        transport = self._conn.transport
        self.guard = FrameGuard(transport.receive, limit, self._oversized)
        transport.receive = self.guard  # the instance's receive: stomp.py's reader calls self.receive()
        self._conn.set_listener("fapstream", _Listener(self))

    # -- called from stomp.py's threads -----------------------------------------------------------------
    def broker_error(self, message: str) -> None:
        self.error = one_line(message, 300)
        self.receipt.set()

    def _oversized(self, size: int) -> None:
        self.lost_reason = (f"a message of over {self.guard.limit} bytes (at {size} bytes when cut) was refused: the "
                            f"connection was cut before it was held whole")

    def closed(self) -> None:
        first = not self.gone.is_set()
        self.gone.set()
        self.receipt.set()
        if first and self.connected.is_set() and not self._closing and self.on_lost is not None:
            self.on_lost(self.lost_reason or (f"the broker closed the connection ({self.error})" if self.error
                                              else "the broker closed the connection"))

    # -- the caller's ----------------------------------------------------------------------------------
    def open(self) -> "Connection":
        """Connect and wait for CONNECTED; BrokerUnavailable saying why not."""
        stomp = require_stomp()
        closed = ("the connection closed before the broker answered; expected its STOMP connector at port "
                  f"{self.url.port}")
        try:
            self._conn.connect(self.url.login, self.url.passcode, wait=False)
        except stomp.exception.ConnectFailedException:  # no TCP connection (stomp.py keeps the reason: asked again)
            raise BrokerUnavailable(f"cannot connect ({_socket_reason(self.url)})") from None
        except (stomp.exception.NotConnectedException, OSError, TypeError):
            # connected, then closed by the other end before CONNECT went out (OSError: writing to it; TypeError:
            # stomp.py reading the closed socket's host)
            self.abort()
            raise BrokerUnavailable(closed) from None
        end = time.monotonic() + CONNECT_TIMEOUT
        while not self.connected.is_set() and not self.gone.is_set() and self.error is None:
            if time.monotonic() > end:
                self.abort()
                raise BrokerUnavailable(f"no answer to STOMP CONNECT within {CONNECT_TIMEOUT:g} s; expected the "
                                        f"broker's STOMP connector at port {self.url.port} (not its OpenWire one)")
            self.connected.wait(0.05)
        if not self.connected.is_set():
            self.abort()
            raise BrokerUnavailable(f"the broker refused the connection: {self.error}" if self.error else closed)
        return self

    def _await_receipt(self, rid: str, what: str) -> None:
        end = time.monotonic() + CONNECT_TIMEOUT
        while rid not in self.receipts:
            if self.error is not None:
                raise BrokerUnavailable(f"the broker refused {what}: {self.error}")
            if self.gone.is_set():
                raise BrokerUnavailable(f"the connection closed during {what}")
            if time.monotonic() > end:
                raise BrokerUnavailable(f"no receipt for {what} within {CONNECT_TIMEOUT:g} s")
            self.receipt.wait(0.05)
            self.receipt.clear()

    def subscribe(self) -> None:
        """Subscribe to the URL's destination and wait for the broker's receipt (then messages flow)."""
        rid = f"subscribe-{id(self)}"
        self._conn.subscribe(self.url.destination, id=SUBSCRIPTION_ID, ack="auto", headers={"receipt": rid})
        self._await_receipt(rid, f"the subscription to {self.url.destination}")

    def send_text(self, body: str, headers: dict[str, str]) -> None:
        """One text message to the URL's destination, without content-length (a JMS TextMessage); ConnectionError
        if the connection is gone."""
        if self.gone.is_set():
            raise BrokerUnavailable(self.lost_reason or "the broker closed the connection")
        try:
            self._conn.send(self.url.destination, body, headers=dict(headers))
        except Exception as e:  # stomp.py's NotConnectedException, socket errors
            raise BrokerUnavailable(self.lost_reason or f"sending failed ({one_line(e, 120) or type(e).__name__})") \
                from None

    def close(self, wait: float = CLOSE_WAIT) -> None:
        """Disconnect: a DISCONNECT with a receipt (so the broker has taken every frame sent before it), waited for at
        most ``wait`` seconds; then the socket is closed whatever happened."""
        self._closing = True
        if self.connected.is_set() and not self.gone.is_set() and wait > 0:
            try:
                self._conn.disconnect()
            except Exception:  # noqa: BLE001 - the socket is closed below either way
                pass
            self.gone.wait(wait)
        self.abort()

    def abort(self) -> None:
        """Close the socket now."""
        self._closing = True
        try:
            self._conn.transport.disconnect_socket()
        except Exception:  # noqa: BLE001 - already closed
            pass


def _socket_reason(url: StompUrl) -> str:
    """Why a TCP connection to the broker fails, from one plain attempt (stomp.py keeps the error to itself)."""
    try:
        with socket.create_connection((url.host, url.port), timeout=CONNECT_TIMEOUT):
            return f"{url.host}:{url.port} answers now; the broker may have been starting"
    except OSError as e:
        return f"{url.host}:{url.port}: {one_line(e.strerror or str(e), 120) or type(e).__name__}"


class Subscriber:
    """A subscription to ``url`` kept up by a thread of its own until :meth:`stop`: ``on_message(headers, body)``
    from stomp.py's thread for every message. The broker down at the start, or gone later: one log line, then
    attempts with a backoff (``BACKOFF_FIRST`` doubling up to ``BACKOFF_MAX`` seconds) and one line once subscribed
    again."""

    def __init__(self, url: StompUrl, on_message: Callable[[dict, bytes], None], limit: int = MAX_MESSAGE,
                 on_refused: Callable[[], None] | None = None):
        require_stomp()
        self.url, self.on_message, self.limit = url, on_message, limit
        self.on_refused = on_refused  # called (from the thread) for a message refused by the size bound
        self.subscriptions = 0  # times subscribed (1 + reconnections)
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._lost: str | None = None
        self._conn: Connection | None = None
        self._thread = threading.Thread(target=self._run, name="fapstream-stomp", daemon=True)

    def start(self) -> "Subscriber":
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """End the subscription (the socket is closed at once) and the thread."""
        self._stop.set()
        self._wake.set()
        conn = self._conn
        if conn is not None:
            conn.abort()
        self._thread.join(timeout)

    def _on_lost(self, reason: str) -> None:
        self._lost = reason
        self._wake.set()

    def _run(self) -> None:
        delay, down_since, why = BACKOFF_FIRST, None, None
        while not self._stop.is_set():
            conn = Connection(self.url, self.on_message, self._on_lost, self.limit)
            self._conn = conn
            try:
                conn.open()
                conn.subscribe()
            except BrokerUnavailable as e:
                conn.abort()
                if down_since is None:
                    down_since = time.monotonic()
                    log.warning("%s: %s; trying again every %g-%g s", self.url, e, BACKOFF_FIRST, BACKOFF_MAX)
                elif str(e) != why:
                    log.debug("%s: %s", self.url, e)
                why = str(e)
                self._stop.wait(delay)
                delay = min(delay * 2, BACKOFF_MAX)
                continue
            except Exception as e:  # noqa: BLE001 - a bug must not end the source silently: say it, try again
                conn.abort()
                log.warning("%s: %s: %s; trying again", self.url, type(e).__name__, one_line(e, 200))
                self._stop.wait(BACKOFF_MAX)
                continue
            self.subscriptions += 1
            if down_since is not None and self.subscriptions > 1:
                log.warning("%s: subscribed again after %.1f s", self.url, time.monotonic() - down_since)
            elif down_since is not None:
                log.warning("%s: subscribed after %.1f s of trying", self.url, time.monotonic() - down_since)
            else:
                log.info("%s: subscribed", self.url)
            delay, down_since, why = BACKOFF_FIRST, None, None
            self._wake.wait()
            self._wake.clear()
            if self._stop.is_set():
                conn.abort()
                break
            down_since = time.monotonic()
            log.warning("%s: connection lost: %s; reconnecting", self.url, self._lost)
            conn.abort()
            if conn.guard.tripped and self.on_refused is not None:
                self.on_refused()
            self._stop.wait(BACKOFF_FIRST)
