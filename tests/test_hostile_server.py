"""The live server as a target: foreign Origin and Host refused, slots of vanished and silent senders freed,
a quick shutdown with clients connected and a complete recording, one-line errors and no tracebacks for what
clients do, and a recording that would overwrite its source refused. Servers run as limited child processes
(tests/limits.py) where the whole CLI is the subject."""

import asyncio
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

aiohttp = pytest.importorskip("aiohttp")

from limits import limiter  # noqa: E402
from live_server import running_server  # noqa: E402

from fapstream.errors import ConfigError  # noqa: E402
from fapstream.live.server import Guard, ServeConfig  # noqa: E402
from fapstream.mpeg4 import read_fap  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"


def _frames(path=SAMPLES / "smile.fap") -> tuple[str, list[str]]:
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return lines[0], ["\n".join(lines[i:i + 2]) for i in range(1, len(lines) - 1, 2)]


def _serve(*args, stdin=subprocess.DEVNULL):
    """``fapplay serve --port 0 ARGS`` in a limited child; returns it and its URL."""
    p = subprocess.Popen([sys.executable, "-m", "fapstream", "serve", "--port", "0", *map(str, args)], cwd=ROOT,
                         stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=limiter(120))
    line = p.stderr.readline()
    assert "serving" in line, line + p.stderr.read()
    return p, line.split(" at ", 1)[1].split(" ", 1)[0]


def _half_open(port: int, path: str) -> socket.socket:
    """A WebSocket handshake by hand, then silence: a peer that never answers a ping (a half-open connection)."""
    s = socket.create_connection(("127.0.0.1", port))
    s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
              "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode())
    assert b" 101 " in s.recv(4096)
    return s


def test_the_guard_takes_own_names_and_refuses_others():
    g = Guard(ServeConfig(allow_host=("face.example",), allow_origin=("https://app.example",)))
    for host in ("localhost", "localhost:8765", "127.0.0.1:8765", "[::1]:8765", "LOCALHOST.", "127.0.0.2",
                 "face.example:8765", None):
        assert g.host_ok(host), host
    for host in ("attacker.example", "attacker.example:8765", "10.0.0.1", "localhost.attacker.example", ""):
        assert not g.host_ok(host), host
    assert g.origin_ok("http://127.0.0.1:8765", 8765)
    assert g.origin_ok("http://localhost:8765", 8765)
    assert g.origin_ok("http://[::1]:8765", 8765)
    assert g.origin_ok("https://app.example", 8765)
    assert g.origin_ok(None, 8765)  # not a browser
    for origin in ("http://attacker.example:8765", "http://127.0.0.1:9999", "null", "file://", "http://[::1",
                   "http://localhost:8765.attacker.example"):
        assert not g.origin_ok(origin, 8765), origin
    wild = Guard(ServeConfig(host="0.0.0.0", token="t"))
    assert wild.host_ok("192.168.1.5:8765") and not wild.host_ok("attacker.example")
    with pytest.raises(ConfigError, match="^allow_origin 'app.example': expected an origin"):
        ServeConfig(allow_origin=("app.example",)).check()
    with pytest.raises(ConfigError, match="^allow_host 'a/b': expected a host name"):
        ServeConfig(allow_host=("a/b",)).check()


@pytest.mark.slow
def test_foreign_origin_and_host_are_refused_and_the_own_ones_served():
    async def go(base, port):
        async with aiohttp.ClientSession() as s:
            for path in ("ws", "ingest"):
                with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                    await s.ws_connect(base + path, origin="http://attacker.example")
                assert e.value.status == 403, path
            for path in ("", "stats", "bank.glb", "static/viewer.js", "ws"):
                async with s.get(base + path, headers={"Host": f"attacker.example:{port}"}) as r:
                    assert r.status == 421, path
                    assert "Host" in await r.text()
            async with s.get(base + "stats", headers={"Host": f"localhost:{port}"}) as r:
                assert r.status == 200
            async with s.get(base + "stats", headers={"Host": f"face.example:{port}"}) as r:
                assert r.status == 200  # allow_host
            for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", "https://app.example"):
                ws = await s.ws_connect(base + "ws", origin=origin)
                assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
                await ws.close()
            ws = await s.ws_connect(base + "ingest")  # no Origin: the project's own sender
            await ws.close()

    cfg = ServeConfig(port=0, allow_host=("face.example",), allow_origin=("https://app.example",))
    with running_server(config=cfg) as srv:
        port = int(srv.url.rsplit(":", 1)[1].strip("/"))
        asyncio.run(go(srv.url, port))


@pytest.mark.slow
def test_vanished_and_silent_senders_free_their_slots():
    header, messages = _frames()

    async def stats(s, base):
        async with s.get(base + "stats") as r:
            return await r.json()

    async def wait_senders(s, base, n, within):
        t0 = time.perf_counter()
        while (await stats(s, base))["senders"] != n:
            assert time.perf_counter() - t0 < within, await stats(s, base)
            await asyncio.sleep(0.1)
        return time.perf_counter() - t0

    async def go(base, port):
        async with aiohttp.ClientSession() as s:
            # a few frames, far apart in stream time and more than the queue holds, then gone without a close
            gone = await s.ws_connect(base + "ingest")
            await gone.send_str("2.1 slow 1 100")
            for i, m in enumerate(messages[:12]):
                await gone.send_str(m.split("\n")[0] + "\n" + f"{i} " + m.split("\n")[1].split(" ", 1)[1])
            await asyncio.sleep(0.3)
            gone._response.connection.transport.abort()
            await wait_senders(s, base, 0, 3.0)
            # a connection that goes silent (no close, no pong): dropped by the heartbeat
            silent = _half_open(port, "/ingest")
            assert (await stats(s, base))["senders"] == 1
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:  # the only slot is taken meanwhile
                await s.ws_connect(base + "ingest")
            assert e.value.status == 503
            await wait_senders(s, base, 0, 5.0)
            silent.close()
            async with s.ws_connect(base + "ingest") as nxt:  # the next sender gets the slot
                await nxt.send_str(header + "\n" + messages[0])
            return await stats(s, base)

    cfg = ServeConfig(port=0, max_senders=1, heartbeat=0.5, queue_frames=4)
    with running_server(config=cfg) as srv:
        port = int(srv.url.rsplit(":", 1)[1].strip("/"))
        final = asyncio.run(go(srv.url, port))
    assert final["errors"] == 0, final  # neither a vanished sender nor a heartbeat timeout is bad input


@pytest.mark.slow
def test_shutdown_with_clients_connected_is_quick_quiet_and_keeps_the_recording(tmp_path):
    header, messages = _frames()
    record = tmp_path / "session.fap"
    stdin = subprocess.PIPE
    p, url = _serve("-", "--record", record, stdin=stdin)  # stdin stays open: Ctrl-C while it is the source
    p.stdin.write(header + "\n" + "\n".join(messages[:5]) + "\n")
    p.stdin.flush()

    async def connect():
        s = aiohttp.ClientSession()
        viewer = await s.ws_connect(url + "ws", origin=url.rstrip("/"))  # what a browser tab sends
        await viewer.receive(timeout=10)
        sender = await s.ws_connect(url + "ingest")
        await sender.send_str(header)
        for m in messages[5:40]:  # a burst: most wait in the queue when the signal comes
            await sender.send_str(m)
        await viewer.receive(timeout=10)
        _ = _half_open(int(url.rsplit(":", 1)[1].strip("/")), "/ws")  # and a silent tab
        await asyncio.sleep(0.5)
        t0 = time.perf_counter()
        p.send_signal(signal.SIGTERM)
        while p.poll() is None and time.perf_counter() - t0 < 30:
            msg = await viewer.receive(timeout=30)  # a viewer that keeps reading sees the close
            if msg.type != aiohttp.WSMsgType.TEXT:
                break
        await asyncio.get_running_loop().run_in_executor(None, p.wait, 30)
        dt = time.perf_counter() - t0
        await s.close()
        return dt

    try:
        dt = asyncio.run(connect())
    finally:
        if p.poll() is None:
            p.kill()
        out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    print(f"shutdown took {dt:.2f} s")
    assert dt < 5.0, dt  # the goal is < 2 s; loosely here, as a behaviour check on a busy machine
    assert "Traceback" not in err and "Event loop is closed" not in err, err
    assert "recorded" in err
    rec = read_fap(record)
    assert rec.header.nframes == len(rec.frames) >= 5
    assert [f.number for f in rec.frames] == list(range(len(rec.frames)))


@pytest.mark.slow
def test_clients_that_vanish_leave_no_traceback():
    header, messages = _frames()
    p, url = _serve()

    async def go():
        async with aiohttp.ClientSession() as s:
            for _ in range(3):
                ws = await s.ws_connect(url + "ingest")
                await ws.send_str(header)
                await ws.send_str("1 1 1\nbad")  # an error reply goes back to a sender already gone
                for m in messages[:20]:
                    await ws.send_str(m)
                ws._response.connection.transport.abort()
                v = await s.ws_connect(url + "ws")
                v._response.connection.transport.abort()
            await asyncio.sleep(1.0)
            async with s.get(url + "stats") as r:
                return await r.json()

    try:
        stats = asyncio.run(go())
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert stats["senders"] == 0 and stats["viewers"] == [], stats
    assert "Traceback" not in err and "Error handling request" not in err, err


@pytest.mark.slow
def test_a_port_in_use_is_one_line_naming_it(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for args in (["--port", str(port)], ["tcp:" + str(port), "--port", "0"]):
            r = subprocess.run([sys.executable, "-m", "fapstream", "serve", *args], capture_output=True, text=True,
                               cwd=ROOT, timeout=120, preexec_fn=limiter(60))
            lines = r.stderr.strip().splitlines()
            assert r.returncode == 2, r.stderr
            assert len(lines) == 1, r.stderr
            assert f"port {port}" in lines[0] and "in use" in lines[0], lines


def test_a_recording_over_its_source_is_refused_before_serving(fapplay, tmp_path):
    src = tmp_path / "src.fap"
    src.write_bytes((SAMPLES / "smile.fap").read_bytes())
    before = src.read_bytes()
    (tmp_path / "link.fap").symlink_to(src)
    for record in (src, tmp_path / "link.fap", tmp_path / "sub" / ".." / "src.fap"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        code, out, err = fapplay("serve", str(src), "--port", "0", "--record", str(record))
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1, err
        assert "record" in err and "source" in err, err
    assert src.read_bytes() == before


def test_why_an_input_stopped_is_always_said():
    import concurrent.futures

    from fapstream.live.sources import _reason

    assert _reason(concurrent.futures.CancelledError()) == "CancelledError"
    assert _reason(OSError(5, "Input/output error")) == "OSError: [Errno 5] Input/output error"
    bad = UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte")
    assert _reason(bad).startswith("expected text, got bytes that are not valid text")


@pytest.mark.slow
def test_control_messages_python_cannot_read_and_wide_text_get_one_line_replies(caplog):
    """Found by the fuzz (tests/fuzz_inputs.py): JSON nested deeper than Python recurses or with an integer of
    over 4300 digits crashed the ingest handler (a traceback, the sender cut off); a bad line quoting a long
    token got a reply of 5,000 characters; the text bound counted characters, not the bytes it promises."""
    header, messages = _frames()

    async def go(base):
        async with aiohttp.ClientSession() as s:
            viewer = await s.ws_connect(base + "ws")
            await viewer.receive(timeout=10)
            ws = await s.ws_connect(base + "ingest", compress=0)
            for bad in ('{"a": ' + "[" * 3000 + "]" * 3000 + "}", '{"type": "audio", "frame": ' + "9" * 4400 + "}",
                        "9" * 4900, "\u3000" * 1700):  # the last: 1,700 characters, 5,100 bytes
                await ws.send_str(bad)
                reply = json.loads((await ws.receive(timeout=10)).data)
                assert reply["type"] == "error" and "\n" not in reply["message"], reply
                assert len(reply["message"]) <= 1000, len(reply["message"])
            assert "at most 5000 bytes, got 5100" in reply["message"], reply
            await ws.send_str(header + "\n" + messages[0])
            while json.loads((await viewer.receive(timeout=10)).data).get("source_frame") != 0:
                pass
            await ws.close()
            await viewer.close()

    with caplog.at_level("WARNING"), running_server(config=ServeConfig(port=0, max_message=5000)) as srv:
        asyncio.run(go(srv.url))
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= 40], caplog.text
