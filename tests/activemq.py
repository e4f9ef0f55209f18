"""A throwaway ActiveMQ broker for tests, and Greta's side of the bus played by ActiveMQ's own JMS console tools.

The broker is Debian's ``activemq`` package (``.ci/run`` installs it; it pulls a headless JRE): an instance
folder copied from the package's ``main`` instance into a temporary folder, its connectors rewritten to OpenWire
and STOMP on free loopback ports (no persistence: nothing to recover), run as ``java -jar activemq.jar start`` in a
process of its own and stopped by its PID. The broker logs, at debug level, each consumer it adds and removes,
which tells a test when a subscriber (fapstream's or the console consumer) is in before anything is published:
a topic keeps nothing for subscribers that come later.

The JMS side is ``activemq producer`` / ``activemq consumer`` over OpenWire (``tcp://``), so fapstream's STOMP code
never judges itself: :meth:`Broker.produce` sends one message (a TextMessage of a file's text, or a BytesMessage),
:meth:`Broker.consumer` runs a consumer whose log prints each TextMessage's text and, for
any other message, its message id.

``broker``: the fixture (module scope: one broker per test module that imports ``broker_fixture``), skipped with
the reason where java or the package is absent.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

ACTIVEMQ_HOME = Path(os.environ.get("ACTIVEMQ_HOME", "/usr/share/activemq"))
JAR = ACTIVEMQ_HOME / "bin" / "activemq.jar"
INSTANCE = Path("/etc/activemq/instances-available/main")  # the package's instance folder, copied per broker
TOPIC = "greta.FAP"
START_TIMEOUT = 90.0  # seconds for the broker to listen on both ports (a cold JVM on a busy 2-core machine)
TOOL_TIMEOUT = 60.0  # seconds for one console producer run
# a JVM for the console tools: client compiler only (they run for well under a second)
TOOL_JAVA = ["-XX:TieredStopAtLevel=1", "-Xmx128m", "-Djava.awt.headless=true"]
MARK = "@@LOG@@"  # starts every log line of the console tools: a message's text may span lines

TOOLS_LOG4J = f"""log4j.rootLogger=INFO, out
log4j.appender.out=org.apache.log4j.ConsoleAppender
log4j.appender.out.layout=org.apache.log4j.PatternLayout
log4j.appender.out.layout.ConversionPattern={MARK}%d{{HH:mm:ss,SSS}}|%m%n
"""
BROKER_LOG4J = """log4j.rootLogger=WARN, out
log4j.logger.org.apache.activemq.broker.region.AbstractRegion=DEBUG
log4j.appender.out=org.apache.log4j.ConsoleAppender
log4j.appender.out.layout=org.apache.log4j.PatternLayout
log4j.appender.out.layout.ConversionPattern=%p %m%n
"""


def missing() -> str | None:
    """Why no broker can run here (None when one can)."""
    if shutil.which("java") is None:
        return "no java on PATH (Debian's activemq package pulls a headless JRE)"
    if not JAR.is_file() or not (INSTANCE / "activemq.xml").is_file():
        return f"ActiveMQ is not installed ({JAR} or {INSTANCE}/activemq.xml absent: apt-get install activemq)"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def clock_seconds(stamp: str) -> float:
    """Seconds since midnight of a log4j ``HH:mm:ss,SSS`` time."""
    h, m, rest = stamp.split(":")
    s, ms = rest.split(",")
    return int(h) * 3600 + int(m) * 60 + int(s) + int(ms) / 1000


def now_seconds() -> float:
    """Seconds since midnight now, on the clock the console tools log with."""
    t = time.time()
    lt = time.localtime(t)
    return lt.tm_hour * 3600 + lt.tm_min * 60 + lt.tm_sec + (t % 1)


class Broker:
    """One broker instance in ``folder``: OpenWire and STOMP on two free loopback ports, kept across restarts."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.conf = self.folder / "conf"
        self.tools = self.folder / "tools"  # the console tools' log configuration
        shutil.copytree(INSTANCE, self.conf)
        self.tools.mkdir()
        (self.folder / "data").mkdir()
        (self.folder / "tmp").mkdir()
        self.openwire_port, self.stomp_port = free_port(), free_port()
        xml = (self.conf / "activemq.xml").read_text()
        xml = re.sub(r"<persistenceAdapter>.*?</persistenceAdapter>", "", xml, flags=re.S)
        xml = xml.replace("<broker ", '<broker persistent="false" ', 1)
        xml, n = re.subn(r"<transportConnectors>.*?</transportConnectors>",
                         "<transportConnectors>\n"
                         f'  <transportConnector name="openwire" uri="tcp://127.0.0.1:{self.openwire_port}"/>\n'
                         f'  <transportConnector name="stomp" uri="stomp://127.0.0.1:{self.stomp_port}"/>\n'
                         "</transportConnectors>", xml, flags=re.S)
        assert n == 1, "the package's activemq.xml has no transportConnectors block to rewrite"
        (self.conf / "activemq.xml").write_text(xml)
        (self.conf / "log4j.properties").write_text(BROKER_LOG4J)
        (self.tools / "log4j.properties").write_text(TOOLS_LOG4J)
        self.log_path = self.folder / "broker.log"
        self.proc: subprocess.Popen | None = None
        self._log_from = 0  # where this run's lines start in the log
        self.start_seconds: list[float] = []  # how long each start took

    @property
    def openwire(self) -> str:
        return f"tcp://127.0.0.1:{self.openwire_port}"

    def stomp_url(self, topic: str = TOPIC) -> str:
        return f"stomp://127.0.0.1:{self.stomp_port}/topic/{topic}"

    def _java(self, *args: str, conf: Path, extra: list[str]) -> list[str]:
        return ["java", *extra, f"-Dactivemq.home={ACTIVEMQ_HOME}", f"-Dactivemq.base={self.folder}",
                f"-Dactivemq.conf={conf}", f"-Dactivemq.data={self.folder / 'data'}",
                f"-Djava.io.tmpdir={self.folder / 'tmp'}", "-jar", str(JAR), *args]

    def start(self) -> float:
        """Start the broker; returns the seconds until both its ports listened."""
        assert self.proc is None, "already running"
        self._log_from = self.log_path.stat().st_size if self.log_path.exists() else 0
        t0 = time.monotonic()
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                self._java("start", f"xbean:file:{self.conf / 'activemq.xml'}", conf=self.conf,
                           extra=["-Xms64m", "-Xmx256m", "-Djava.awt.headless=true"]),
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        while not (listening(self.openwire_port) and listening(self.stomp_port)):
            if self.proc.poll() is not None:
                raise RuntimeError(f"the broker exited ({self.proc.returncode}): {self.log_tail()}")
            if time.monotonic() - t0 > START_TIMEOUT:
                self.stop()
                raise RuntimeError(f"the broker did not listen within {START_TIMEOUT:g} s: {self.log_tail()}")
            time.sleep(0.05)
        self.start_seconds.append(time.monotonic() - t0)
        return self.start_seconds[-1]

    def stop(self) -> None:
        """Stop the broker by its PID (SIGTERM: its shutdown hook closes every connection; SIGKILL after 20 s)."""
        proc, self.proc = self.proc, None
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)

    def log_tail(self, chars: int = 2000) -> str:
        return self.log_path.read_text(errors="replace")[-chars:] if self.log_path.exists() else ""

    def consumers(self, destination: str = f"topic://{TOPIC}") -> int:
        """Consumers on ``destination`` now, from this run's log (added minus removed)."""
        text = self.log_path.read_bytes()[self._log_from:].decode(errors="replace")
        added = len(re.findall(rf"adding consumer: \S+ for destination: {re.escape(destination)}\s", text))
        removed = len(re.findall(rf"removing consumer: \S+ for destination: {re.escape(destination)}\s", text))
        return added - removed

    def wait_consumers(self, n: int, destination: str = f"topic://{TOPIC}", timeout: float = 30.0) -> None:
        """Until ``destination`` has ``n`` consumers."""
        end = time.monotonic() + timeout
        while self.consumers(destination) != n:
            assert time.monotonic() < end, f"{self.consumers(destination)} consumers on {destination}, expected {n}"
            time.sleep(0.05)

    def produce(self, text: str | None = None, destination: str = f"topic://{TOPIC}",
                bytes_size: int | None = None) -> float:
        """One message from ActiveMQ's console producer over OpenWire: a TextMessage of ``text`` (read from a file:
        its --payloadUrl) or else a BytesMessage of ``bytes_size`` bytes. Returns when it was sent (seconds since
        midnight, :func:`now_seconds`'s clock)."""
        args = ["producer", "--brokerUrl", self.openwire, "--destination", destination, "--messageCount", "1",
                "--persistent", "false"]
        if text is not None:
            body = self.folder / f"payload-{time.monotonic_ns()}.txt"
            body.write_text(text, encoding="utf-8")
            args += ["--payloadUrl", body.as_uri()]
        else:
            args += ["--messageSize", str(bytes_size)]
        r = subprocess.run(self._java(*args, conf=self.tools, extra=TOOL_JAVA), capture_output=True, text=True,
                           timeout=TOOL_TIMEOUT)
        assert r.returncode == 0 and "Produced: 1 messages" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
        # "Started to calculate elapsed time" is logged just before the send
        started = [line for line in r.stdout.split(MARK) if "Started to calculate elapsed time" in line]
        return clock_seconds(started[0].split("|", 1)[0])

    def consumer(self, count: int, destination: str = f"topic://{TOPIC}") -> "Consumer":
        """ActiveMQ's console consumer over OpenWire, for ``count`` messages, subscribed once this returns."""
        before = self.consumers(destination)
        c = Consumer(subprocess.Popen(
            self._java("consumer", "--brokerUrl", self.openwire, "--destination", destination, "--messageCount",
                       str(count), conf=self.tools, extra=TOOL_JAVA),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        self.wait_consumers(before + 1, destination)
        return c


class Consumer:
    """A running console consumer, its output read as it comes (a full pipe would stall it and so the broker's
    deliveries): :meth:`messages` once it has its count."""

    PREFIX = "consumer-1 Received "

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self._out: list[str] = []
        self._reader = threading.Thread(target=lambda: self._out.extend(iter(proc.stdout.readline, "")), daemon=True)
        self._reader.start()

    def messages(self, timeout: float = 60.0) -> list[tuple[float, str]]:
        """(time received, seconds since midnight; the text, or the message id of a message that is not a
        TextMessage) for every message, once the consumer has taken its count and exited."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"the console consumer did not get its messages in {timeout:g} s: "
                                 f"{''.join(self._out)[-3000:]}") from None
        self._reader.join(10)
        found = []
        for entry in "".join(self._out).split(MARK):
            stamp, _, text = entry.partition("|")
            if text.startswith(self.PREFIX):
                found.append((clock_seconds(stamp), text[len(self.PREFIX):].removesuffix("\n")))
        return found

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._reader.join(10)


@pytest.fixture(scope="module", name="broker")
def broker_fixture(tmp_path_factory):
    """A running broker for the module (restarted by a test that stops it); stopped by its PID at the end."""
    reason = missing()
    if reason:
        pytest.skip(reason)
    b = Broker(tmp_path_factory.mktemp("activemq"))
    b.start()
    try:
        yield b
    finally:
        b.stop()
