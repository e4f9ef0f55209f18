"""Greta's FAP messages and the STOMP plumbing without a broker: every form of Greta's text read, fapstream's frames
written as Greta reads them, frame numbers onto Greta's clock, the clock, the frame-size guard, URLs, the source and
sender choices, and the one-line errors of ``fapplay send`` and ``serve --clock`` (tests/test_greta_live.py has the
broker and the JMS tools)."""

import json
import socket
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from fapstream.errors import ConfigError, FapFormatError, FapstreamError, MissingDependency
from fapstream.live.greta import GretaClock, format_message, greta_numbers, parse_message
from fapstream.live.send import sender_for, sends_audio
from fapstream.live.sources import Source
from fapstream.mpeg4 import parse_fap, read_fap
from fapstream.mpeg4.fapfile import Expression, FapFrame, Viseme

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"


def mask(*faps: int, flags: int = 68) -> str:
    m = ["0"] * flags
    for f in faps:
        m[f - 1] = "1"
    return " ".join(m)


# -- reading Greta's text ----------------------------------------------------------------------------------------
def test_greta_writes_69_flags_and_one_number_for_faps_1_and_2():
    body = ("\n" + mask(1, 2, 3, 69, flags=69) + " \n90000 5 3 120 7 \n"  # FAP 69's value last, dropped
            + mask(3, 19) + "\n90001 130 -4\n")
    played = parse_message(body, "m")
    a, b = (p.frame for p in played)
    assert (a.number, b.number) == (90000, 90001)
    assert a.viseme == Viseme(5, 0, 63, 0) and a.expression == Expression(3, 63, 0, 0, 0, 0)
    assert a.values[2] == 120 and b.values[2] == 130 and b.values[18] == -4
    assert b.viseme is None and not b.mask[68 - 1]
    assert all(p.fps == 25 and not p.restart for p in played)


def test_the_standards_fields_for_faps_1_and_2_and_mixed_forms_are_read_too():
    std = parse_message(mask(1, 2, 3) + "\n7 4 9 20 0 2 40 5 10 0 0 300\n", "m")[0].frame
    assert std.viseme == Viseme(4, 9, 20, 0) and std.expression == Expression(2, 40, 5, 10, 0, 0)
    mixed = parse_message(mask(1, 2, 3) + "\n7 4 2 40 5 10 0 0 300\n", "m")[0].frame  # FAP 1 one number, FAP 2 six
    assert mixed.viseme == Viseme(4) and mixed.expression == Expression(2, 40, 5, 10, 0, 0)
    assert std.values[2] == mixed.values[2] == 300


def test_a_header_line_sets_the_rate_and_starts_a_stream():
    played = parse_message("# a comment\n" + mask(3) + "\n1 10\n2.1 other 50 2\n" + mask(3) + "\n1 11\n", "m", 25)
    assert [(p.frame.number, p.fps, p.restart) for p in played] == [(1, 25, False), (1, 50, True)]


@pytest.mark.parametrize("body, found", [
    ("hello from another program", "found 'hello from another program'"),
    ('{"type": "utterance"}', "found '{\"type\": \"utterance\"}'"),
    ("", "found no frames (an empty message)"),
    ("\n\n", "found no frames"),
    (mask(3) + "\n", "found a mask line with no value line after it"),
    (mask(3) + "\n1 10\n" + mask(3, 4) + "\n2 10\n", ":4: expected 3 tokens as its mask says"),
    (mask(3) + "\n1 nan\n", "a finite number"),
    (mask(3) + "\n5 10\n" + mask(3) + "\n4 10\n", "frame numbers that increase"),
    ("0 1 0\n1 2\n", "68 mask flags"),
])
def test_a_bad_message_is_one_error_naming_it_and_nothing_of_it_is_returned(body, found):
    with pytest.raises(FapFormatError) as e:
        parse_message(body, "stomp://h:1/topic/greta.FAP [message ID:x:1]")
    text = str(e.value)
    assert text.startswith("stomp://h:1/topic/greta.FAP [message ID:x:1]")
    assert found in text, text
    assert "\n" not in text


# -- writing it ---------------------------------------------------------------------------------------------------
def test_frames_are_written_as_greta_writes_them_and_read_back():
    frames = [FapFrame.from_values(3, {3: 100.4, 5: -2.6}, viseme=Viseme(4, 7, 10),
                                   expression=Expression(2, 50, 3, 60)),
              FapFrame.from_values(4, {3: 101.5, 68: 7})]
    body = format_message(frames)
    assert body.startswith("\n")  # after the line break Greta's FAPSender writes
    lines = body.splitlines()[1:]
    assert len(lines[0].split()) == 68
    assert lines[1] == "3 7 3 100 -3"  # viseme 7 has the larger share (blend 10 of 63), expression 3 the intensity
    assert lines[3] == "4 102 7"  # whole numbers, as Greta reads them
    back = [p.frame for p in parse_message(body, "m")]
    assert back[0].viseme == Viseme(7) and back[0].expression == Expression(3, 63)
    assert back[1].values[2] == 102 and back[1].values[67] == 7


def test_a_files_frames_in_gretas_text_read_back_with_the_plain_fap_reader():
    stream = read_fap(SAMPLES / "smile.fap")
    again = parse_fap("2.1 again 25 75\n" + format_message(stream.frames)).frames
    assert [f.number for f in again] == [f.number for f in stream.frames]
    for a, b in zip(again, stream.frames, strict=True):
        assert np.array_equal(a.mask, b.mask) and np.array_equal(a.values, np.floor(b.values + 0.5))


def test_frame_numbers_move_onto_gretas_25_fps_clock():
    same = greta_numbers(90000, 25)
    assert [same(n) for n in range(90000, 90005)] == list(range(90000, 90005))
    fast = greta_numbers(0, 30)  # six of every 30 frames land on a number already sent
    assert [fast(n) for n in range(8)] == [0, 1, 2, 3, None, 4, 5, 6]
    slow = greta_numbers(10, 12.5)
    assert [slow(n) for n in range(10, 14)] == [10, 12, 14, 16]


def test_gretas_clock_keeps_the_offset_of_the_first_frame():
    clock = GretaClock()
    assert clock.due(90000, 25, now=100.0) == 100.0
    assert clock.due(90100, 25, now=100.5) == pytest.approx(104.0)  # 4 s later on Greta's clock
    assert clock.due(90101, 25, now=104.1) == pytest.approx(104.04)  # a little late: played at once by the caller
    assert clock.anchors == 1
    assert clock.due(10, 25, now=105.0) == 105.0  # Greta restarted: due hours ago, the clock is taken again
    assert clock.due(10 + 25 * 3600, 25, now=105.1) == 105.1  # an hour ahead: taken again
    assert clock.due(10 + 25 * 3600, 50, now=105.2) == 105.2  # another rate
    assert clock.anchors == 4


# -- the STOMP plumbing -------------------------------------------------------------------------------------------
def test_stomp_urls_are_checked_and_never_show_a_password():
    from fapstream.live.stomp import DEFAULT_PORT, StompUrl

    u = StompUrl.parse("stomp://greta:s%40cret@broker.local/topic/greta.FAP")
    assert (u.host, u.port, u.destination, u.login, u.passcode) == ("broker.local", DEFAULT_PORT, "/topic/greta.FAP",
                                                                    "greta", "s@cret")
    assert str(u) == "stomp://greta@broker.local:61613/topic/greta.FAP"
    assert StompUrl.parse("stomp://[::1]:1234/queue/q").destination == "/queue/q"
    for bad in ("http://h:1/topic/x", "stomp://h:1/", "stomp://h:1/greta.FAP", "stomp://h:1/topic/",
                "stomp://h:1/topic/x?y=1", "stomp://h:99999/topic/x", "stomp:///topic/x", "stomp://h:1/topic/a b"):
        with pytest.raises(ConfigError, match="expected stomp://HOST:PORT/topic/NAME") as e:
            StompUrl.parse(bad)
        assert "\n" not in str(e.value)


def _frame(command: str, headers: dict, body: bytes) -> bytes:
    head = command + "\n" + "".join(f"{k}:{v}\n" for k, v in headers.items()) + "\n"
    return head.encode() + body + b"\x00"


@pytest.mark.parametrize("chunk", [1, 3, 7, 16384])
def test_the_frame_guard_follows_frames_over_any_reads_and_cuts_the_one_too_big(chunk):
    pytest.importorskip("stomp")
    from fapstream.live.stomp import FrameGuard

    small = _frame("MESSAGE", {"destination": "/topic/t", "message-id": "1"}, b"0 1\n2 3\n")
    binary = _frame("MESSAGE", {"content-length": 9}, b"a\x00b\x00c\x00def")  # NULs in a content-length body
    big = _frame("MESSAGE", {"message-id": "3"}, b"x" * 600)
    stream = small + b"\n\n" + binary + b"\r\n" + small + big + small  # heart-beats between frames
    limit = len(big) - 1
    reads = [stream[i:i + chunk] for i in range(0, len(stream), chunk)]
    cut = []
    guard = FrameGuard(lambda: reads.pop(0) if reads else b"", limit, cut.append)
    passed = b""
    while True:
        data = guard()
        if not data:
            break
        passed += data
    assert cut and cut[0] == limit + 1 and guard.tripped
    start = len(small + b"\n\n" + binary + b"\r\n" + small)
    assert passed.startswith(stream[:start])  # every frame before the big one went through
    assert len(passed) <= start + limit + chunk
    assert guard() == b""  # and nothing after it

    reads = [stream[i:i + chunk] for i in range(0, len(stream), chunk)]
    roomy = FrameGuard(lambda: reads.pop(0) if reads else b"", len(big), cut.append)
    assert b"".join(iter(roomy, b"")) == stream and not roomy.tripped  # a frame of exactly the limit passes


class _SilentServer:
    """A TCP port that accepts and then says nothing (``close``: closes each connection at once), like a
    broker's OpenWire port answering STOMP's CONNECT."""

    def __init__(self, close: bool = False):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.port = self.sock.getsockname()[1]
        self.close, self.conns = close, []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            if self.close:
                c.close()
            else:
                self.conns.append(c)

    def stop(self):
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("close, why", [(False, "no answer to STOMP CONNECT within 0.5 s; expected the broker's "
                                                "STOMP connector"),
                                        (True, "the connection closed before the broker answered")])
def test_a_port_that_is_not_a_stomp_connector_is_one_line(monkeypatch, close, why):
    pytest.importorskip("stomp")
    from fapstream.live import stomp
    from fapstream.live.stomp import BrokerUnavailable, Connection, StompUrl

    monkeypatch.setattr(stomp, "CONNECT_TIMEOUT", 0.5)
    server = _SilentServer(close)
    try:
        with pytest.raises(BrokerUnavailable, match=why):
            Connection(StompUrl.parse(f"stomp://127.0.0.1:{server.port}/topic/t")).open()
    finally:
        server.stop()


# -- sources, senders, commands -----------------------------------------------------------------------------------
def test_the_source_and_its_clock_are_checked_before_anything_serves():
    pytest.importorskip("stomp")
    src = Source.parse("stomp://127.0.0.1:61613/topic/greta.FAP", "greta")
    assert (src.kind, src.clock) == ("stomp", "greta")
    with pytest.raises(ConfigError, match="only a stomp:// source"):
        Source.parse(str(SAMPLES / "smile.fap"), "greta")
    with pytest.raises(ConfigError, match="clock 'wall': expected one of received, greta"):
        Source.parse("stomp://127.0.0.1:61613/topic/greta.FAP", "wall")
    with pytest.raises(ConfigError, match="destination"):
        Source.parse("stomp://127.0.0.1:61613/greta.FAP")


def test_without_stomp_py_a_stomp_url_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "stomp", None)  # as if stomp.py were not installed
    message = (r"^STOMP \(Greta's ActiveMQ topics\) needs stomp.py, which is not installed: "
               r"pip install 'fapstream\[greta\]'$")
    with pytest.raises(MissingDependency, match=message):
        Source.parse("stomp://127.0.0.1:61613/topic/greta.FAP")
    with pytest.raises(MissingDependency, match=message):
        sender_for("stomp://127.0.0.1:61613/topic/greta.FAP", "x")


def test_the_url_picks_the_sender_and_refuses_what_it_cannot_use():
    assert sends_audio("ws://127.0.0.1:1/ingest") and not sends_audio("stomp://127.0.0.1:1/topic/t")
    with pytest.raises(ConfigError, match="expected ws://HOST:PORT/ingest .* or stomp://HOST:PORT/topic/NAME"):
        sender_for("http://127.0.0.1:8765/ingest", "x")
    with pytest.raises(ConfigError, match="takes frames one by one"):
        sender_for("ws://127.0.0.1:1/ingest", "x", frames_per_message=5)
    with pytest.raises(ConfigError, match="takes a login in the URL"):
        sender_for("stomp://127.0.0.1:1/topic/t", "x", token="s3cret")


def test_send_to_a_broker_that_is_not_there_is_one_line(fapplay):
    pytest.importorskip("stomp")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = fapplay("send", SAMPLES / "smile.fap", "--to", f"stomp://127.0.0.1:{port}/topic/greta.FAP")
    assert r.code == 2
    assert r.err == (f"fapplay: error: stomp://127.0.0.1:{port}/topic/greta.FAP: cannot connect (127.0.0.1:{port}: "
                     "Connection refused); is the broker running, with its STOMP connector enabled?\n")


@pytest.mark.parametrize("args, message", [
    (["send", "nothing.fap", "--to", "stomp://127.0.0.1:1/topic/t"], "nothing.fap: no such .fap file"),
    (["send", str(SAMPLES / "smile.fap"), "--to", "stomp://127.0.0.1:1/topic/t", "--frames-per-message", "0"],
     "--frames-per-message 0: expected a whole number from 1"),
    (["send", str(SAMPLES / "smile.fap"), "--to", "ftp://127.0.0.1/x"], "ftp://127.0.0.1/x: expected ws://"),
    (["send", str(SAMPLES / "smile.fap")], "the following arguments are required: --to"),
    (["serve", str(SAMPLES / "smile.fap"), "--clock", "greta"], "only a stomp:// source"),
])
def test_bad_send_and_serve_arguments_are_one_line(fapplay, args, message):
    r = fapplay(*args)
    assert r.code == 2, r.err
    assert r.err.startswith("fapplay: error: ") and message in r.err, r.err
    assert len(r.err.strip().splitlines()) == 1


def test_a_sender_that_cannot_connect_says_so_on_close():
    pytest.importorskip("stomp")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sender = sender_for(f"stomp://127.0.0.1:{port}/topic/t", "x")
    with pytest.raises(FapstreamError, match="cannot connect"):
        sender.close()


def test_send_bursts_a_file_to_a_running_serve_too(fapplay):
    """``send --to ws://`` goes through the same choice of sender: a burst to /ingest, which the server plays at
    the stream's rate."""
    pytest.importorskip("aiohttp")
    from live_server import running_server, ws_url

    with running_server() as srv:
        t0 = time.perf_counter()
        r = fapplay("send", SAMPLES / "smile.fap", "--to", ws_url(srv.url, "ingest"), "--burst")
        sent = time.perf_counter() - t0
        while srv.result is None and time.perf_counter() - t0 < 20:  # the server plays the burst out at 25 fps
            if json.loads(urllib.request.urlopen(srv.url + "stats").read())["frames"] == 75:
                break
            time.sleep(0.05)
    assert r.code == 0, r.err
    assert "sent 75 frames" in r.err
    assert sent < 74 / 25  # not at the stream's rate
    assert srv.result["frames"] == 75
