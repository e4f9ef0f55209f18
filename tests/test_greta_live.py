"""Greta's bus for real: a throwaway ActiveMQ broker (tests/activemq.py), Greta's side played by ActiveMQ's own JMS
console producer and consumer over OpenWire, fapstream on the STOMP side: ``fapplay serve stomp://...`` to a
WebSocket viewer and a recording, ``fapplay send --to stomp://...`` to a JMS consumer, the broker down at the start
and restarted mid-stream, foreign, binary, huge and malformed messages, and Greta's clock."""

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("aiohttp")
pytest.importorskip("stomp")

from activemq import TOPIC, broker_fixture, now_seconds  # noqa: E402, F401 - broker_fixture: the module's broker
from live_server import Viewer, running_server, ws_url  # noqa: E402

from fapstream.mpeg4 import parse_fap, read_fap  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"


def greta_body(first: int, count: int, jaw: int = 100, viseme_every: int = 5, bad_at: int | None = None) -> str:
    """A message body as Greta writes one (AnimationParametersFrame2String after FAPSender's line break): per frame
    69 mask flags with a space after each, then the frame number and one whole number per flagged FAP, FAP 1 (a
    viseme) as one number. FAP 3 (open_jaw) is ``jaw`` plus the frame's index; ``bad_at``: that frame drops a
    value."""
    out = ["\n"]
    for i in range(count):
        flags = ["0"] * 69
        values = [str(first + i)]
        if i % viseme_every == 0:
            flags[0] = "1"
            values.append(str(i % 14))
        flags[2] = flags[18] = "1"  # open_jaw, close_t_l_eyelid
        values += [str(jaw + i), str(-i)]
        if bad_at == i:
            values.pop()
        out.append(" ".join(flags) + " \n" + " ".join(values) + " \n")
    return "".join(out)


def produce_and_time(broker, body: str, viewer: Viewer, n: int, timeout: float = 60.0) -> tuple[float, list[float]]:
    """Publish ``body`` with the console producer (on a thread) while timing the viewer's next ``n`` frame messages
    (polled every 2 ms): (when the producer sent, when each frame arrived), seconds since midnight."""
    seen, times = len(viewer.frames), []
    with ThreadPoolExecutor(1) as pool:
        sent = pool.submit(broker.produce, body)
        end = time.monotonic() + timeout
        while len(times) < n:
            assert time.monotonic() < end and viewer.is_alive(), f"{len(times)} of {n} frames (error: {viewer.error})"
            now, have = now_seconds(), len(viewer.frames)
            times += [now] * (have - seen - len(times))
            time.sleep(0.002)
        return sent.result(), times


def test_done_when_a_jms_producers_25_frames_reach_a_viewer_in_order_and_the_recording(broker, tmp_path):
    """Issue 28's first Done-when: one TextMessage with 25 frames numbered from 90000, from ActiveMQ's Java console
    producer over OpenWire, reaches a WebSocket viewer of ``serve stomp://...`` in order, all 25, at 25 fps; the
    session's recording holds them; the latency from the producer's send to the viewer is measured."""
    record = tmp_path / "greta.fap"
    with running_server(broker.stomp_url(), record=str(record)) as srv:
        viewer = Viewer(ws_url(srv.url))
        viewer.start()
        assert viewer.connected.wait(60) and viewer.error is None
        broker.wait_consumers(1)
        sent, times = produce_and_time(broker, greta_body(90000, 25), viewer, 25)
        viewer.stop()
    got = [m["source_frame"] for m in viewer.frames]
    assert got == list(range(90000, 90025))
    latency = times[0] - sent
    span = times[-1] - times[0]
    print(f"\nproducer send -> viewer, first frame: {latency * 1e3:.0f} ms; 25 frames over {span:.2f} s; "
          f"server latency median {srv.result['latency_ms']['median']} ms")
    assert span > 24 / 25 * 0.8  # played at the stream's rate, not as one burst (speed itself: the README's figure)
    assert srv.result["frames"] == 25 and srv.result["errors"] == 0
    rec = read_fap(record)
    assert len(rec.frames) == 25
    assert [f.values[2] for f in rec.frames] == [100.0 + i for i in range(25)]
    assert [f.values[18] for f in rec.frames] == [-float(i) for i in range(25)]
    assert rec.frames[0].viseme is not None and rec.frames[0].viseme.select1 == 0
    assert rec.frames[5].viseme.select1 == 5 and rec.frames[1].viseme is None


def test_done_when_send_reaches_a_jms_consumer_as_text_messages_at_the_streams_rate(broker, fapplay):
    """Issue 28's second Done-when: ``fapplay send samples/smile.fap --to stomp://...`` reaches ActiveMQ's Java
    console consumer over OpenWire as TextMessages (the consumer prints a TextMessage's text, any other message's
    id) whose text reads back, with the plain .fap reader, as the file's frames, one message every 1/25 s; then
    ``--burst --frames-per-message 30`` as three messages of 30, 30 and 15 frames."""
    smile = read_fap(SAMPLES / "smile.fap")
    consumer = broker.consumer(75)
    try:
        r = fapplay("send", SAMPLES / "smile.fap", "--to", broker.stomp_url())
        assert r.code == 0, r.err
        assert "sent 75 frames" in r.err
        got = consumer.messages()
    finally:
        consumer.kill()
    assert len(got) == 75
    for (_, text), want in zip(got, smile.frames, strict=True):
        assert text.startswith("\n0 0 ") or text.startswith("\n1 "), text[:40]  # a TextMessage's text, not an ID
        frames = parse_fap("2.1 greta 25 1\n" + text).frames
        assert len(frames) == 1
        assert frames[0].number == want.number
        assert np.array_equal(frames[0].mask, want.mask)
        assert np.array_equal(frames[0].values, np.floor(want.values + 0.5))
    span = got[-1][0] - got[0][0]
    assert span > 74 / 25 * 0.85, span  # paced at the stream's rate, not sent at once

    consumer = broker.consumer(3)
    try:
        r = fapplay("send", SAMPLES / "smile.fap", "--to", broker.stomp_url(), "--burst", "--frames-per-message", "30")
        assert r.code == 0, r.err
        got = consumer.messages()
    finally:
        consumer.kill()
    counts = [len(parse_fap("2.1 greta 25 1\n" + text).frames) for _, text in got]
    assert counts == [30, 30, 15]
    assert got[-1][0] - got[0][0] < 74 / 25 * 0.5  # a burst, not paced


def test_say_drives_a_jms_consumer_through_the_same_sender(broker, fapplay, tmp_path):
    """``fapplay say TEXT --to stomp://...`` (a front end other than send) reaches the Java console consumer as
    TextMessages holding the very frames ``say`` writes to a .fap."""
    pytest.importorskip("espeakng_loader")
    r = fapplay("say", "hello there", "-o", tmp_path / "said.fap")
    assert r.code == 0, r.err
    said = read_fap(tmp_path / "said.fap").frames
    consumer = broker.consumer(len(said))
    try:
        r = fapplay("say", "hello there", "--to", broker.stomp_url())
        assert r.code == 0, r.err
        got = consumer.messages()
    finally:
        consumer.kill()
    frames = [f for _, text in got for f in parse_fap("2.1 greta 25 1\n" + text).frames]
    assert len(frames) == len(said)
    for got_f, want in zip(frames, said, strict=True):
        assert np.array_equal(got_f.mask, want.mask)
        assert np.array_equal(got_f.values, np.floor(want.values + 0.5))


def test_foreign_binary_huge_and_malformed_messages_are_one_line_each_and_the_stream_goes_on(broker, tmp_path,
                                                                                                caplog):
    """On the topic: another program's text, a BytesMessage, a 2 MB TextMessage (over the 1 MiB bound: the
    connection is cut before it is held whole, and made again), a message with one frame short of a value among
    good ones; each is one warning naming the message, nothing of them is played or recorded, and a good message
    after them plays."""
    record = tmp_path / "after.fap"
    with caplog.at_level("WARNING", logger="fapstream"), \
            running_server(broker.stomp_url(), record=str(record)) as srv:
        viewer = Viewer(ws_url(srv.url))
        viewer.start()
        assert viewer.connected.wait(60)
        broker.wait_consumers(1)
        broker.produce("hello from another program on the same topic")
        broker.produce(bytes_size=200)
        broker.produce("0 1 " * 500_000)  # 2,000,000 characters of text
        deadline = time.monotonic() + 30
        while "subscribed again" not in caplog.text:  # the connection cut and made again
            assert time.monotonic() < deadline, caplog.text
            time.sleep(0.05)
        broker.wait_consumers(1)
        broker.produce(greta_body(5000, 4, bad_at=2))
        broker.produce(greta_body(7000, 3, jaw=300))
        viewer.wait(3)
        time.sleep(0.3)
        viewer.stop()
    lines = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert [m["source_frame"] for m in viewer.frames] == [7000, 7001, 7002]
    assert srv.result["errors"] == 4
    foreign = [m for m in lines if "hello from another program" in m]
    binary = [m for m in lines if "BytesMessage" in m]
    huge = [m for m in lines if "over 1048576 bytes" in m]
    short = [m for m in lines if "tokens on the value line" in m]
    assert len(foreign) == len(binary) == len(huge) == len(short) == 1, lines
    assert f"/topic/{TOPIC} [message ID:" in foreign[0] and "found 'hello from" in foreign[0]
    assert "[message ID:" in binary[0] and "expected a TextMessage" in binary[0]
    assert ":7: expected 3 tokens as its mask says" in short[0], short[0]  # frame 3's value line, after the break
    assert "reconnecting" in huge[0]
    assert all("\n" not in m for m in lines)
    rec = read_fap(record)
    assert [f.values[2] for f in rec.frames] == [300.0, 301.0, 302.0]


def test_broker_down_at_start_then_restarted_mid_stream(broker, caplog):
    """The broker down when the server starts: one line, the server serves its viewers and keeps trying; the broker
    up: subscribed, frames play; the broker stopped mid-stream and started again: one line each way, and frames
    play again."""
    broker.stop()
    with caplog.at_level("WARNING", logger="fapstream"), running_server(broker.stomp_url()) as srv:
        viewer = Viewer(ws_url(srv.url))
        viewer.start()
        assert viewer.connected.wait(60) and viewer.hello is not None  # serving without the broker
        time.sleep(1.5)
        down = [r.getMessage() for r in caplog.records]
        assert len(down) == 1 and "cannot connect" in down[0] and "refused" in down[0].lower(), down
        print(f"\nbroker started in {broker.start():.2f} s")
        broker.wait_consumers(1)
        broker.produce(greta_body(100, 5))
        viewer.wait(5)
        broker.stop()
        time.sleep(0.5)
        print(f"broker started again in {broker.start():.2f} s")
        broker.wait_consumers(1)
        broker.produce(greta_body(200, 5))
        viewer.wait(10)
        viewer.stop()
    lines = [r.getMessage() for r in caplog.records]
    assert [m["source_frame"] for m in viewer.frames] == [100, 101, 102, 103, 104, 200, 201, 202, 203, 204]
    assert sum("cannot connect" in m for m in lines) == 1
    assert sum("subscribed after" in m for m in lines) == 1
    assert sum("connection lost" in m for m in lines) == 1
    assert sum("subscribed again" in m for m in lines) == 1
    assert len(lines) == 4, lines


@pytest.mark.parametrize("clock", ["received", "greta"])
def test_greta_clock_keeps_the_pause_between_messages(broker, clock):
    """Two messages, frames 90000-90004 and 90100-90104 (4 s later on Greta's clock), published about a second
    apart: by default the second plays as it arrives; with clock greta, 4 s after the first."""
    with running_server(broker.stomp_url(), clock=clock) as srv:
        viewer = Viewer(ws_url(srv.url))
        viewer.start()
        assert viewer.connected.wait(60)
        broker.wait_consumers(1)
        _, first = produce_and_time(broker, greta_body(90000, 5), viewer, 5)
        _, second = produce_and_time(broker, greta_body(90100, 5), viewer, 5)
        viewer.stop()
    assert [m["source_frame"] for m in viewer.frames] == [*range(90000, 90005), *range(90100, 90105)]
    gap = second[0] - first[0]
    if clock == "greta":
        assert 3.7 < gap < 4.6, gap
    else:
        assert gap < 3.0, gap
    assert srv.result["errors"] == 0


def test_sent_messages_carry_gretas_properties_and_no_content_length(broker):
    """What the broker hands a subscriber of a message ``send`` published: Greta's string properties, kept through
    the broker's JMS message, and no content-length (a TextMessage)."""
    from fapstream.live.send import send_stream
    from fapstream.live.stomp import Connection, StompUrl

    got = []
    conn = Connection(StompUrl.parse(broker.stomp_url()), on_message=lambda h, body: got.append((h, body))).open()
    try:
        conn.subscribe()
        assert send_stream(broker.stomp_url(), str(SAMPLES / "smile.fap"), realtime=False, frames_per_message=75) == 75
        deadline = time.monotonic() + 10
        while not got:
            assert time.monotonic() < deadline
            time.sleep(0.02)
    finally:
        conn.close()
    headers, body = got[0]
    assert {k: headers.get(k) for k in ("datatype", "source", "content-type", "event")} == \
        {"datatype": "FAP", "source": "fapstream", "content-type": "utterance", "event": "single"}
    assert headers["content-id"].startswith("smile.fap-") and "content-length" not in headers
    assert len(parse_fap("2.1 x 25 75\n" + body.decode()).frames) == 75
