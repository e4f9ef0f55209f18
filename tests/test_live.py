"""fapplay serve: frames pushed to /ingest arrive on /ws in order and make the player's meshes; bad frames,
oversized messages, tokens, vanished and slow viewers, and the file, stdin and TCP sources."""

import asyncio
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

aiohttp = pytest.importorskip("aiohttp")

from live_server import running_server  # noqa: E402

from fapstream.bank.posed import frame_positions  # noqa: E402
from fapstream.bank.sources import load_bank  # noqa: E402
from fapstream.errors import ConfigError, FapFormatError  # noqa: E402
from fapstream.live.server import ServeConfig  # noqa: E402
from fapstream.mpeg4 import FrameFeed, read_fap  # noqa: E402
from fapstream.pipeline.options import PlayOptions  # noqa: E402
from fapstream.pipeline.play import play  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"


def _frames_text(path) -> tuple[str, list[str]]:
    """A .fap file as (header line, one 'mask\\nvalues' message per frame)."""
    lines = [ln for ln in Path(path).read_text(encoding="latin-1").splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    return lines[0], ["\n".join(lines[i:i + 2]) for i in range(1, len(lines) - 1, 2)]


async def _push_and_collect(base: str, messages: list[str], expect: int, fps: float = 25.0, header: str | None = None,
                            viewers: int = 1, replies: list | None = None, timeout: float = 60.0):
    """Push ``messages`` to /ingest at ``fps`` while ``viewers`` clients collect ``expect`` frame messages."""
    async with aiohttp.ClientSession() as s:
        socks = [await s.ws_connect(base + "ws") for _ in range(viewers)]
        hellos = [json.loads((await ws.receive()).data) for ws in socks]
        got = [[] for _ in socks]

        async def collect(ws, out):
            while len(out) < expect:
                m = json.loads((await ws.receive()).data)
                if m["type"] == "frame":
                    out.append(m)

        tasks = [asyncio.create_task(collect(ws, out)) for ws, out in zip(socks, got, strict=True)]
        async with s.ws_connect(base + "ingest") as sender:
            if header:
                await sender.send_str(header)
            t0 = time.perf_counter()
            for i, msg in enumerate(messages):
                await sender.send_str(msg)
                await asyncio.sleep(max(0.0, t0 + (i + 1) / fps - time.perf_counter()))
            await asyncio.wait_for(asyncio.gather(*tasks), timeout)
            if replies is not None:
                while True:
                    try:
                        r = await sender.receive(timeout=0.5)
                    except asyncio.TimeoutError:
                        break
                    if r.type != aiohttp.WSMsgType.TEXT:
                        break
                    replies.append(json.loads(r.data))
        for ws in socks:
            await ws.close()
        return hellos, got


@pytest.mark.slow
def test_ingested_frames_arrive_in_order_and_make_the_players_meshes(tmp_path, corpus_dir):
    fap = corpus_dir / "xface-new__Faps__joy_crlf.fap"  # one mask throughout, contiguous frame numbers
    header, messages = _frames_text(fap)
    with running_server(options=PlayOptions(seed=5)) as srv:
        (hello,), (frames,) = asyncio.run(_push_and_collect(srv.url, messages, len(messages), header=header))
    assert [m["frame"] for m in frames] == list(range(len(messages)))
    assert [m["source_frame"] for m in frames] == [f.number for f in read_fap(fap).frames]
    assert hello["type"] == "hello"
    assert len(hello["targets"]) == len(hello["target_names"])
    meshes = tmp_path / "m.npz"
    # the viewer's frames are bank weights, so the server's residual step stays in the bank's span
    # (residual=auto there is bank); the player's default adds the smooth field on top
    play(fap, None, PlayOptions(seed=5, video=False, export_meshes=str(meshes), solver_options={"residual": "bank"}))
    bank = load_bank("default").with_layout(hello["layout"])  # the layout the server's weights blend with
    size = float(np.ptp(bank.neutral[bank.skin_vertices], axis=0).max())
    with np.load(meshes) as z:
        ref = z["positions"]
    worst = max(np.abs(frame_positions(bank, m["weights"], m["head"], m["eyes"], m["thrust"]) - ref[i]).max()
                for i, m in enumerate(frames))
    assert worst <= 1e-4 * size, f"{worst / size:.2e} of the face size"
    assert srv.result["frames"] == len(messages)
    assert srv.result["latency_ms"]["median"] is not None


@pytest.mark.slow
def test_malformed_frames_get_error_replies_and_the_stream_goes_on():
    header, messages = _frames_text(SAMPLES / "smile.fap")
    bad = ["1 0 1\n3 4", messages[5].split("\n")[0] + "\n6 not-a-number", "\x00\x01garbage"]
    mixed = messages[:5] + bad[:2] + messages[5:10] + [bad[2]] + messages[10:20]
    replies = []
    with running_server() as srv:
        _, (frames,) = asyncio.run(_push_and_collect(srv.url, mixed, 20, header=header, replies=replies))
        assert srv.url
    assert [m["source_frame"] for m in frames] == list(range(20))
    errors = [r for r in replies if r["type"] == "error"]
    assert len(errors) >= 3, replies
    assert all("ingest#" in e["message"] and "expected" in e["message"] for e in errors)
    assert any("mask flags" in e["message"] for e in errors)
    assert any("value line" in e["message"] for e in errors)
    assert srv.result["errors"] >= 3


@pytest.mark.slow
def test_oversized_messages_are_refused_and_the_server_goes_on():
    async def go(base):
        async with aiohttp.ClientSession() as s:
            viewer = await s.ws_connect(base + "ws")
            await viewer.receive()
            header, messages = _frames_text(SAMPLES / "smile.fap")
            sender = await s.ws_connect(base + "ingest")
            await sender.send_str("0 " * 3_000)  # text beyond max_message: refused, the sender may go on
            err = json.loads((await sender.receive(timeout=10)).data)
            assert err["type"] == "error"
            assert "at most 4096 bytes" in err["message"]
            await sender.send_str(header + "\n" + messages[0])
            assert json.loads((await viewer.receive(timeout=10)).data)["type"] == "frame"
            big = await s.ws_connect(base + "ingest")
            await big.send_bytes(b"RIFF" + b"\0" * 20_000)  # beyond every limit: aiohttp closes it with 1009
            msg = await big.receive(timeout=10)
            assert msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING)
            assert big.close_code == 1009, big.close_code
            await sender.send_str(messages[1])  # the first sender and the viewer are unaffected
            assert json.loads((await viewer.receive(timeout=10)).data)["source_frame"] == 1
            await viewer.close()
            await sender.close()

    with running_server(config=ServeConfig(port=0, max_message=4096, max_audio=8192)) as srv:
        asyncio.run(go(srv.url))


@pytest.mark.slow
def test_a_senders_audio_reaches_every_viewer_before_its_frames(tmp_path):
    import wave

    wav = tmp_path / "a.wav"
    with wave.open(str(wav), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000), w.writeframes(b"\0\0" * 1600)
    header, messages = _frames_text(SAMPLES / "smile.fap")

    async def go(base):
        async with aiohttp.ClientSession() as s:
            viewer = await s.ws_connect(base + "ws")
            await viewer.receive()
            async with s.ws_connect(base + "ingest") as sender:
                await sender.send_str(header)
                await sender.send_str('{"type": "audio", "frame": 0}')
                await sender.send_bytes(wav.read_bytes())
                await sender.send_str(messages[0])
                await sender.send_bytes(b"not after an announcement")
                err = json.loads((await sender.receive(timeout=10)).data)
                assert "audio goes after" in err["message"]
                await sender.send_str('{"type": "video"}')
                err = json.loads((await sender.receive(timeout=10)).data)
                assert '"type": "audio", "frame": N' in err["message"]
            announce = json.loads((await viewer.receive(timeout=10)).data)
            data = await viewer.receive(timeout=10)
            frame = json.loads((await viewer.receive(timeout=10)).data)
            await viewer.close()
            return announce, data, frame

    with running_server() as srv:
        announce, data, frame = asyncio.run(go(srv.url))
    assert announce["type"] == "audio"
    assert announce["source_frame"] == 0
    assert announce["bytes"] == wav.stat().st_size
    assert data.type == aiohttp.WSMsgType.BINARY
    assert data.data == wav.read_bytes()
    assert frame["type"] == "frame"
    assert frame["source_frame"] == 0


@pytest.mark.slow
def test_send_stream_plays_a_file_on_a_running_server_in_real_time(tmp_path):
    from fapstream.live.send import send_stream

    with running_server() as srv:
        url = srv.url.replace("http://", "ws://") + "ingest"
        t0 = time.perf_counter()
        n = send_stream(url, str(SAMPLES / "smile.fap"))
        dt = time.perf_counter() - t0
    assert n == 75
    assert dt >= 74 / 25.0 * 0.9
    assert srv.result["frames"] == 75
    with pytest.raises(Exception, match="cannot connect|refused"):
        send_stream("ws://127.0.0.1:9/ingest", str(SAMPLES / "smile.fap"))


def test_a_missing_aiohttp_names_the_extra_when_the_server_is_used(monkeypatch):
    from fapstream.errors import MissingDependency
    from fapstream.live import server
    from fapstream.util.optional import optional

    monkeypatch.setitem(sys.modules, "aiohttp.web", None)  # as if aiohttp were not installed
    message = r"^the live server needs aiohttp, which is not installed: pip install 'fapstream\[live\]'$"
    with pytest.raises(MissingDependency, match=message):
        server.require_aiohttp()
    web = optional("aiohttp.web", "live", "the live server", "aiohttp")  # what the server module holds then
    assert not web
    with pytest.raises(MissingDependency, match=message):
        web.Application()
    with pytest.raises(AttributeError):  # introspection gets the usual answer, not the error
        web.__wrapped__  # noqa: B018


@pytest.mark.slow
def test_a_non_local_bind_needs_a_token_and_clients_without_it_are_refused():
    with pytest.raises(ConfigError, match="^host 0.0.0.0: not a loopback address.*set the token option"):
        ServeConfig(host="0.0.0.0").check()
    with pytest.raises(ConfigError, match=r"^max_viewers: expected a whole number in 1\.\.1024, got 0$"):
        ServeConfig(max_viewers=0).check()
    with pytest.raises(ConfigError, match=r"^port \(0: any free port\): expected a whole number in 0\.\.65535"):
        ServeConfig(port=70000).check()

    async def go(base):
        async with aiohttp.ClientSession() as s:
            for path in ("", "bank.glb", "stats"):
                async with s.get(base + path) as r:
                    assert r.status == 401, path
                    assert "token" in await r.text()
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await s.ws_connect(base + "ingest")
            assert e.value.status == 401
            async with s.get(base + "stats?token=s3cret") as r:
                assert r.status == 200
            async with s.get(base + "stats", headers={"X-Fapstream-Token": "s3cret"}) as r:
                assert r.status == 200
            async with s.get(base + "static/viewer.js") as r:  # the viewer's code is not a secret
                assert r.status in (200, 404)
            ws = await s.ws_connect(base + "ws?token=s3cret")
            assert json.loads((await ws.receive()).data)["type"] == "hello"
            await ws.close()

    with running_server(config=ServeConfig(host="0.0.0.0", port=0, token="s3cret")) as srv:
        port = srv.url.rsplit(":", 1)[1].strip("/")
        asyncio.run(go(f"http://127.0.0.1:{port}/"))


@pytest.mark.slow
def test_vanished_and_slow_viewers_never_stall_the_others():
    header, messages = _frames_text(SAMPLES / "speech.fap")
    messages = messages[:150]

    async def go(base):
        async with aiohttp.ClientSession() as s:
            gone = await s.ws_connect(base + "ws")
            await gone.receive()
            slow = await s.ws_connect(base + "ws", max_msg_size=0)  # connected, never reads
            gone._response.connection.transport.abort()  # vanishes without a close handshake
            hellos, got = await _push_and_collect(base, messages, len(messages), header=header, viewers=2, fps=100)
            for frames in got:
                assert [m["frame"] for m in frames] == list(range(len(messages)))
            async with s.get(base + "stats") as r:
                stats = await r.json()
            await slow.close()
            return stats

    with running_server() as srv:
        stats = asyncio.run(go(srv.url))
    assert len(stats["viewers"]) >= 1


@pytest.mark.slow
def test_the_viewer_count_is_bounded():
    async def go(base):
        async with aiohttp.ClientSession() as s:
            first = await s.ws_connect(base + "ws")
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await s.ws_connect(base + "ws")
            assert e.value.status == 503
            await first.close()

    with running_server(config=ServeConfig(port=0, max_viewers=1)) as srv:
        asyncio.run(go(srv.url))


@pytest.mark.slow
def test_a_file_source_plays_at_its_rate_and_loops():
    async def go(base, n):
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(base + "ws")
            await ws.receive()
            t0 = time.perf_counter()
            got = []
            while len(got) < n:
                m = json.loads((await ws.receive(timeout=30)).data)
                got.append(m)
            await ws.close()
            return got, time.perf_counter() - t0

    frames = len(read_fap(SAMPLES / "smile.fap").frames)
    with running_server(str(SAMPLES / "smile.fap"), loop=True) as srv:
        got, dt = asyncio.run(go(srv.url, frames + 10))
    numbers = [m["source_frame"] for m in got]
    assert frames - 1 in numbers
    assert numbers[-1] < numbers[-12]  # it went round again
    assert dt >= (frames + 5) / 25.0 * 0.8  # played at 25 fps, not dumped


def _serve_cli(*args, stdin=None):
    p = subprocess.Popen([sys.executable, "-m", "fapstream", "serve", "--port", "0", *map(str, args)], cwd=ROOT,
                         stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stderr.readline()
    assert "serving" in line, line + p.stderr.read()
    return p, line.split(" at ", 1)[1].split(" ", 1)[0]


@pytest.mark.slow
def test_stdin_source_plays_a_piped_file_live_and_ctrl_c_ends_cleanly(tmp_path):
    record = tmp_path / "session.fap"
    with open(SAMPLES / "smile.fap") as f:
        p, url = _serve_cli("-", "--record", record, stdin=f)

    async def go():
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(url + "ws")
            await ws.receive()
            got = []
            while not got or got[-1]["source_frame"] < 74:
                got.append(json.loads((await ws.receive(timeout=30)).data))
            await ws.close()
            return got

    try:
        got = asyncio.run(go())
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert len(got) >= 20  # played over its 3 s, not as one burst
    assert "served" in err
    assert "recorded" in err
    rec = read_fap(record)
    assert rec.header.fps == 25
    assert [f.number for f in rec.frames] == list(range(len(rec.frames)))
    assert len(rec.frames) == 75
    src = read_fap(SAMPLES / "smile.fap").frames
    assert all(np.array_equal(a.values, b.values) and np.array_equal(a.mask, b.mask)
               for a, b in zip(rec.frames, src, strict=True))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_tcp_source_takes_text_frames_and_answers_bad_lines():
    port = _free_port()
    header, messages = _frames_text(SAMPLES / "smile.fap")
    with running_server(f"tcp:{port}") as srv:
        async def go():
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(srv.url + "ws")
                await ws.receive()
                reader, writer = await asyncio.open_connection("127.0.0.1", port)
                writer.write((header + "\n" + messages[0] + "\n" + "1 1 1\n" + messages[1] + "\n").encode())
                await writer.drain()
                err = json.loads(await asyncio.wait_for(reader.readline(), 10))
                got = [json.loads((await ws.receive(timeout=10)).data) for _ in range(2)]
                writer.close()
                await ws.close()
                return err, got

        err, got = asyncio.run(go())
    assert err["type"] == "error"
    assert "mask" in err["message"]
    assert [m["source_frame"] for m in got] == [0, 1]


@pytest.mark.slow
def test_recording_a_session_as_video_renders_what_was_played(tmp_path):
    header, messages = _frames_text(SAMPLES / "smile.fap")
    out = tmp_path / "rec.mp4"
    with running_server(record=str(out), options=PlayOptions(size=(160, 128))) as srv:
        asyncio.run(_push_and_collect(srv.url, messages[:10], 10, header=header))
    assert srv.result["record"] == str(out)
    assert out.stat().st_size > 0
    manifest = json.loads(Path(str(out) + ".json").read_text())
    assert manifest["frames"] == 10


@pytest.mark.slow
def test_bad_serve_arguments_are_one_line():
    for args, expect in ((["nope.fap"], "no such .fap file"), (["tcp:99999"], "tcp:PORT"),
                         (["--host", "0.0.0.0"], "token option"), (["--record", "/nonexistent/x.fap"], "nonexistent")):
        r = subprocess.run([sys.executable, "-m", "fapstream", "serve", "--port", "0", *args], capture_output=True,
                           text=True, cwd=ROOT, timeout=120)
        lines = [ln for ln in r.stderr.strip().splitlines() if ln]
        assert r.returncode == 2, r.stderr
        assert len(lines) == 1, r.stderr
        assert expect in lines[0], r.stderr


# ------------------------------------------------------------------------------------ the frame feed


def test_frame_feed_takes_frames_with_or_without_a_header_and_survives_bad_lines():
    header, messages = _frames_text(SAMPLES / "smile.fap")
    feed = FrameFeed()
    out = [f for m in messages[:3] for ln in m.split("\n") if (f := feed.feed(ln)) is not None]
    assert [f.number for f in out] == [0, 1, 2]
    with pytest.raises(FapFormatError, match="mask flags"):
        feed.feed("0 1 1")
    mask, values = messages[3].split("\n")
    assert feed.feed(mask) is None
    with pytest.raises(FapFormatError, match="value line"):
        feed.feed("3 1 2")
    assert feed.feed(mask) is None
    assert feed.feed(values).number == 3  # the feed goes on with the next frame
    assert feed.feed("2.1 again 50 10") is None
    assert feed.header.fps == 50
    assert feed.headers == 1
    assert feed.feed(mask) is None
    assert feed.feed(values).number == 3  # numbering starts anew after a header
    with pytest.raises(FapFormatError, match="characters"):
        feed.feed("0 " * 40_000)
