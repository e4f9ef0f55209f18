"""Hypothesis fuzz of the inputs beyond the .fap reader, through ``fapplay``'s main(): option values, YAML
configs, batch files, encoder archives and bank files. Only the project's own errors may come out: exit 0 or
2 with one ``fapplay: error:`` line, never the last-resort handler's exit 70 or a traceback.

Not collected by pytest directly (its name does not start with ``test_``): tests/test_fuzz.py runs it in a
child process under a 2 GiB address-space limit, so a blow-up fails instead of swapping the machine.
"""

import asyncio
import contextlib
import json
import logging
import os
import string
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fapstream.cli import INTERNAL_ERROR
from fapstream.pipeline.options import OPTIONS

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")
EXAMPLES = int(os.environ.get("FAPSTREAM_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

NUMBERS = ["0", "-1", "1", "25", "inf", "-inf", "nan", ".nan", ".inf", "1e308", "-1e308", "1e-300", "1e999",
           "99999999999999999999999", "0x10", "1_000", "abc", "", " ", "true", "null", "[1, 2]", "{a: 1}",
           "640x480", "641x480", "0:4", "-5:-1", "yaw=30", "yaw=.nan", "generations=abc", "#102030"]
TEXT = st.text(alphabet=string.printable + "éß中\x00\x7f", max_size=40)


@pytest.fixture
def stubbed(monkeypatch, tmp_path):
    """No rendering: plays stop after prepare(), batches after their checks (what is fuzzed is the input)."""
    import fapstream.pipeline.batch as batch
    import fapstream.pipeline.play as play

    monkeypatch.setattr(play, "run_prepared", lambda prepared, output, progress=None, t0=None: _Result(prepared))
    def no_jobs(specs, parallel, on_result, func=None):
        for s in specs:
            on_result(batch.JobResult(s.job.index, s.job.name, "skipped", s.job.input, s.job.output))

    monkeypatch.setattr(batch, "run_local", no_jobs)
    monkeypatch.chdir(tmp_path)
    return tmp_path


class _Result:
    def __init__(self, prepared):
        self.output, self.frames, self.fps = None, prepared.n, prepared.fps
        self.seconds = {"total": 0.0}


def _run(fapplay, argv):
    """``fapplay ARGV`` (the conftest fixture): only the project's own outcomes; the stderr lines."""
    code, _, stderr = fapplay(*argv)
    err = stderr.strip().splitlines()
    assert code != INTERNAL_ERROR, err
    assert code in (0, 1, 2), (code, err)
    if code == 2:
        assert len(err) == 1, err
        assert err[0].startswith("fapplay: error: "), err
    return code, err


@FUZZ
@given(name=st.sampled_from(sorted(OPTIONS)), value=st.one_of(st.sampled_from(NUMBERS), TEXT))
def test_option_values(stubbed, fapplay, name, value):
    opt = OPTIONS[name]
    argv = [SMILE, "-o", "out.mp4", "-q"]
    argv += [opt.cli] if opt.action in ("true", "false") else [f"{opt.cli}={value}"]
    if name == "video":
        argv += ["--export-meshes", "m.npz"]
    _run(fapplay, argv)


VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                                st.floats(allow_nan=True, allow_infinity=True), TEXT),
                      lambda inner: st.one_of(st.lists(inner, max_size=4),
                                              st.dictionaries(TEXT, inner, max_size=4)), max_leaves=12)
KEYS = st.one_of(st.sampled_from(sorted(OPTIONS)), TEXT)


def _mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for pos, byte in edits:
        if b:
            b[pos % len(b)] = byte
    return bytes(b)


@FUZZ
@given(doc=st.dictionaries(KEYS, VALUES, max_size=6))
def test_yaml_configs(stubbed, fapplay, doc):
    path = stubbed / "c.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    _run(fapplay, [SMILE, "-o", "out.mp4", "--config", str(path), "-q"])


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8))
def test_mutated_config_and_batch_files(stubbed, fapplay, edits):
    for src, argv in (("configs/default.yaml", [SMILE, "-o", "out.mp4", "--config"]),
                      ("configs/batch_samples.yaml", ["batch"])):
        path = stubbed / Path(src).name
        path.write_bytes(_mutate((ROOT / src).read_bytes(), edits))
        # the batch file's relative paths must still point at the samples
        if "batch" in src:
            text = path.read_bytes().replace(b"../samples/", str(ROOT / "samples").encode() + b"/")
            path.write_bytes(text)
        _run(fapplay, argv + [str(path), "-q"] if argv[0] != "batch" else ["batch", str(path), "-q"])


@FUZZ
@given(jobs=st.lists(st.dictionaries(st.one_of(st.sampled_from(["input", "output", "name", "golden",
                                                                 "export_meshes", "bank", "size", "fps"]), KEYS),
                                     VALUES, max_size=5), max_size=4),
       defaults=st.dictionaries(KEYS, VALUES, max_size=3))
def test_generated_batch_files(stubbed, fapplay, jobs, defaults):
    for j in jobs:
        j.setdefault("input", SMILE)
    path = stubbed / "b.yaml"
    path.write_text(yaml.safe_dump({"defaults": defaults, "jobs": jobs}, allow_unicode=True), encoding="utf-8")
    _run(fapplay, ["batch", str(path), "-q"])


@pytest.fixture(scope="module")
def bank_V():
    from fapstream.bank.sources import load_bank

    return load_bank("default").V


ARRAYS = st.builds(
    lambda dtype, shape: np.zeros(shape, dtype=dtype),
    st.sampled_from(["<f4", "<f8", "<i4", "|u1", "?", "<U3", "<c8"]),
    st.lists(st.integers(0, 4), max_size=3).map(tuple))


@FUZZ
@given(extra=st.dictionaries(st.sampled_from(["positions", "fps", "faces", "x"]), ARRAYS, max_size=3),
       fps=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
       edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4))
def test_encoder_archives(stubbed, fapplay, bank_V, extra, fps, edits):
    path = stubbed / "m.npz"
    arrays = {"positions": np.zeros((1, bank_V, 3), np.float32), **extra}
    if fps is not None:
        arrays["fps"] = np.array(fps)
    np.savez(path, **arrays)
    path.write_bytes(_mutate(path.read_bytes(), edits))
    _run(fapplay, ["encode", str(path), "-o", "a.fap", "-q"])


@pytest.fixture(scope="module")
def small_bank(tmp_path_factory):
    from fapstream.bank.bank import build_bank
    from fapstream.bank.sources import load_rig

    path = tmp_path_factory.mktemp("bank") / "tiny.npz"
    build_bank(load_rig(f"dir:{ROOT / 'tests' / 'data' / 'tinyrig'}"), "rig").save(path)
    return path  # a path, not bytes: hypothesis prints the arguments of a failing case


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 255)), min_size=1, max_size=12),
       drop=st.sets(st.sampled_from(["json", "faces", "neutral", "disp", "fp_vertex", "fapu", "regions"]),
                    max_size=2))
def test_bank_files(stubbed, fapplay, small_bank, edits, drop):
    path = stubbed / "bank.npz"
    path.write_bytes(small_bank.read_bytes())
    if drop:
        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist() if n[:-4] not in drop}
        with zipfile.ZipFile(path, "w") as z:
            for n, data in members.items():
                z.writestr(n, data)
    path.write_bytes(_mutate(path.read_bytes(), edits))
    _run(fapplay, ["bank", "info", str(path), "--json"])
    _run(fapplay, ["check", SMILE, "--golden", "missing", "--bank", str(path), "-q"])


# -- speech and eval options (issue 22) ----------------------------------------------------------------------
SPEECH_NUMBERS = ["0", "-1", "25", "nan", "inf", "1e308", "abc", "", "2.5", "80", "450", "451"]
SPEECH_PATHS = ["a.fap", "b.fap", "a.wav", "in.wav", "a.mp4", "a.gltf", "a.bin", "x.txt", "sub/../a.fap", ""]


@pytest.fixture
def no_speech_engines(monkeypatch, stubbed):
    """Recognition stubbed (what is fuzzed is the options, not PocketSphinx); a short recording to name."""
    import fapstream.speech.recognise as rec
    from fapstream.speech.timing import Phone

    phones = (Phone("SIL", 0.0, 0.1, "arpabet"), Phone("AA", 0.1, 0.3, "arpabet"))
    monkeypatch.setattr(rec, "align_or_recognise", lambda audio, text, **k: phones)
    monkeypatch.setattr(rec, "recognise_phones", lambda audio, **k: phones)
    (stubbed / "in.wav").write_bytes(b"RIFF")
    return stubbed


@pytest.mark.slow
@FUZZ
@given(text=TEXT, voice=st.one_of(st.sampled_from(["en-us", "fr", "cmn", "zh", "fo", "en-us+f3", "xx", ""]), TEXT),
       flags=st.lists(st.tuples(st.sampled_from(["--rate", "--fps", "--intensity"]),
                                st.sampled_from(SPEECH_NUMBERS)), max_size=3),
       outs=st.lists(st.tuples(st.sampled_from(["-o", "--fap", "--wav"]), st.sampled_from(SPEECH_PATHS)),
                     min_size=1, max_size=3))
def test_say_options(stubbed, fapplay, text, voice, flags, outs):
    pytest.importorskip("espeakng_loader")
    argv = ["say", text, "--voice", voice, "-q"] + [x for pair in flags + outs for x in pair]
    _run(fapplay, argv)


@FUZZ
@given(text=st.one_of(st.none(), TEXT), flags=st.lists(st.tuples(st.sampled_from(["--fps", "--intensity"]),
                                                                 st.sampled_from(SPEECH_NUMBERS)), max_size=2),
       outs=st.lists(st.tuples(st.sampled_from(["-o", "--fap"]), st.sampled_from(SPEECH_PATHS)), min_size=1,
                     max_size=2))
def test_lipsync_options(no_speech_engines, fapplay, text, flags, outs):
    argv = ["lipsync", "in.wav", "-q"] + (["--text", text] if text is not None else [])
    argv += [x for pair in flags + outs for x in pair]
    _run(fapplay, argv)
    assert (no_speech_engines / "in.wav").read_bytes() == b"RIFF"  # the recording is never overwritten


@pytest.fixture
def no_evaluation(monkeypatch, stubbed):
    """Evaluations stop after their checks (a rig is never built, nothing is solved)."""
    import fapstream.solvers.evaluate as ev
    from fapstream.errors import FapstreamError

    def stop(*a, **k):
        raise FapstreamError("stub: stopped after the checks")

    monkeypatch.setattr(ev, "rig_banks", stop)
    monkeypatch.setattr(ev, "sequence_eval", stop)
    return stubbed


@FUZZ
@given(flags=st.lists(st.tuples(st.sampled_from(["--frames", "--seed", "--seed-check", "--plot", "--json", "--truth"]),
                                st.one_of(st.sampled_from(NUMBERS + ["0,1,2", ",".join(["1"] * 500), "x.png",
                                                                     "x.txt", "t.npz"]), TEXT)), max_size=4))
def test_eval_options(no_evaluation, fapplay, flags):
    (no_evaluation / "t.npz").write_bytes(b"PK\x03\x04 not really")
    _run(fapplay, ["eval", "-q"] + [x for pair in flags for x in pair])


# -- the live server's messages (issue 22) -------------------------------------------------------------------
# One in-process server per fuzz function (the default bank, loopback, port 0), small message limits so the
# messages near them stay cheap. Every example sends generated messages, then checks that the server still
# serves (/stats 200, a valid frame plays through to a viewer), that every bad message got exactly one
# one-line error reply (counted by a FrameFeed fed the same text: the server's own parser as the oracle), and
# that nothing was logged with a traceback or at error level.
LIVE_TEXT = 5000  # the max_message setting (bytes of one ingest text message)
LIVE_AUDIO = 8192  # the max_audio setting; aiohttp refuses (1009) a message of max(both) bytes or more
LIVE_WIRE = max(LIVE_TEXT, LIVE_AUDIO)
CHECK_FRAME = 424242  # the frame number of the check frame (the fuzz never sends it)
SENTINEL = "x\nzz-sentinel"  # two bad lines: the second is always a header error naming 'zz-sentinel'
FAP_NUMBERS = ["0", "1", "-1", "2", "25", "1.5", "1e6", "1000001", "1e308", "-1e308", "1e999", "inf", "nan", "-0",
               "99999999999999999999999", "9" * 4400, "0x1", "١", "", "abc"]
CHARS = st.characters(blacklist_categories=("Cs",))  # any character a WebSocket text message can carry
BREAKS = st.sampled_from(["\n", "\r\n", "\r", "\x0b", "\x1c", "\x85", "\u2028"])
MASKS = st.lists(st.sampled_from(["0", "1"]), min_size=64, max_size=70).map(" ".join) | st.lists(
    st.sampled_from(["0", "1", "2", "-0", "1.0", "", "\x00"]), max_size=70).map(" ".join)
VALUE_LINES = st.lists(st.sampled_from(FAP_NUMBERS) | st.integers(-10**30, 10**30).map(str), max_size=70).map(" ".join)
HEADERS = st.builds(lambda v, name, fps, n: f"{v} {name} {fps} {n}", st.sampled_from(["2.1", "3.0", "x", ""]),
                    st.text(CHARS, max_size=8), st.sampled_from(FAP_NUMBERS + ["0.001", "1000", "1000.1"]),
                    st.sampled_from(FAP_NUMBERS))
LINES = st.one_of(MASKS, VALUE_LINES, HEADERS, st.text(CHARS, max_size=60), st.sampled_from(["", " ", "# note"]))
TEXT_MESSAGES = st.builds(lambda lines, sep: sep.join(lines), st.lists(LINES, max_size=6), BREAKS)
FRAME_MESSAGES = st.builds(lambda m, v: f"{m}\n{v}", MASKS, VALUE_LINES)  # a mask line and a value line


def _shaped_frame(number: str, values: dict) -> str:
    """A mask line and a value line that agree in length (low-level FAPs only): frames that reach the solver."""
    mask = ["0", "0"] + ["1" if i in values else "0" for i in range(2, 68)]
    return " ".join(mask) + "\n" + " ".join([number] + [values[i] for i in sorted(values)])


SHAPED_FRAMES = st.builds(_shaped_frame, st.sampled_from(["0", "1", "2", "3", "50", "1.0", "9" * 30]),
                          st.dictionaries(st.integers(2, 67), st.sampled_from(
                              FAP_NUMBERS + ["1e6", "-1e6", "999999.9", "-999999", "1e-300", "5e-324"]), max_size=8))
CONTROL = st.one_of(
    st.builds(lambda f: json.dumps({"type": "audio", "frame": f}),
              st.one_of(st.integers(-5, 10**30), st.floats(), st.booleans(), st.none(), TEXT)),
    st.builds(lambda n: '{"type": "audio", "frame": ' + "9" * n + "}", st.integers(4000, 4900)),
    st.builds(lambda n: '{"a": ' + "[" * n + "]" * n + "}", st.integers(1, 2400)),
    st.dictionaries(TEXT, VALUES, max_size=4).map(json.dumps),
    st.text(CHARS, max_size=40).map(lambda t: "{" + t), st.just(" {}"))
BINARY = st.one_of(
    st.binary(max_size=64),
    st.builds(lambda size, tag, rest: b"RIFF" + size.to_bytes(4, "little") + tag + rest,
              st.integers(0, 2**32 - 1), st.sampled_from([b"WAVE", b"WAVX", b""]), st.binary(max_size=64)),
    st.builds(lambda n: b"RIFF\x00\x00\x00\x00WAVE" + b"\x00" * (n - 12),
              st.sampled_from([LIVE_AUDIO - 1, LIVE_AUDIO, LIVE_AUDIO + 1, LIVE_WIRE - 1, LIVE_WIRE])))
OVERSIZED = st.builds(lambda n, fill: (fill * n)[:n] if len(fill) == 1 else fill * (n // len(fill.encode())),
                      st.sampled_from([LIVE_TEXT - 1, LIVE_TEXT, LIVE_TEXT + 1, LIVE_WIRE - 1, LIVE_WIRE]),
                      st.sampled_from(["0", "0 ", " ", "# ", "é", "中", "\u3000", "\u2003 ", "\x00"]))
MESSAGES = st.lists(st.one_of(TEXT_MESSAGES, FRAME_MESSAGES, SHAPED_FRAMES, CONTROL, BINARY, OVERSIZED, OVERSIZED),
                    min_size=1, max_size=6)  # messages near the limits twice as often: each is one of many sizes


class _Records(logging.Handler):
    """What the server logged at warning level or above (its own logger, aiohttp's and asyncio's)."""

    NAMES = ("fapstream", "aiohttp", "asyncio")

    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)

    def check(self):
        """No traceback, nothing at error level, every warning one line; then forget what was seen."""
        records, self.records = self.records, []
        for r in records:
            text = r.getMessage()
            assert r.exc_info is None and r.levelno < logging.ERROR, (r.name, text, r.exc_text)
            assert "\n" not in text and "Traceback" not in text, (r.name, text)


@contextlib.contextmanager
def _live_server(capfd, source=None):
    pytest.importorskip("aiohttp")
    from live_server import running_server

    from fapstream.live.server import ServeConfig

    records = _Records()
    for name in records.NAMES:
        logging.getLogger(name).addHandler(records)
    cfg = ServeConfig(port=0, max_message=LIVE_TEXT, max_audio=LIVE_AUDIO, max_senders=64, max_viewers=64)
    try:
        with running_server(source, config=cfg) as srv:
            yield srv, records
        records.check()
    finally:
        for name in records.NAMES:
            logging.getLogger(name).removeHandler(records)
    assert "Traceback" not in capfd.readouterr().err


@pytest.fixture
def live(capfd):
    """One server for the whole fuzz function (hypothesis runs its examples inside one fixture's life)."""
    with _live_server(capfd) as srv:
        yield srv


@pytest.fixture
def live_tcp(capfd):
    """One server with a ``tcp:PORT`` source; yields it and the port."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with _live_server(capfd, f"tcp:{port}") as (srv, records):
        yield srv, records, port


class _Mirror:
    """The replies a sender should get: the server's parser fed the same text, and the audio announcement."""

    CLOSE = "close"  # aiohttp closes the socket (1009): a message of LIVE_WIRE bytes or more

    def __init__(self):
        from fapstream.mpeg4 import FrameFeed

        self.feed = FrameFeed(fps=25.0)
        self.audio_at = None

    def lines(self, text: str) -> int:
        """Bad lines in ``text`` (each gets one reply)."""
        from fapstream.errors import FapFormatError

        bad = 0
        for line in text.splitlines():
            try:
                self.feed.feed(line)
            except FapFormatError:
                bad += 1
        return bad

    def expect(self, msg: str | bytes):
        """Replies ``msg`` should get on /ingest (0 or 1 but for text, where each bad line gets one), or CLOSE."""
        size = len(msg.encode() if isinstance(msg, str) else msg)
        if size >= LIVE_WIRE:
            return self.CLOSE
        if isinstance(msg, bytes):
            ok = self.audio_at is not None and msg[:4] == b"RIFF" and msg[8:12] == b"WAVE" and size <= LIVE_AUDIO
            self.audio_at = None
            return 0 if ok else 1
        if size > LIVE_TEXT:
            return 1
        if msg.lstrip().startswith("{"):
            try:
                obj = json.loads(msg)
            except (ValueError, RecursionError):
                obj = None
            frame = obj.get("frame") if isinstance(obj, dict) else None
            ok = isinstance(obj, dict) and obj.get("type") == "audio" and isinstance(frame, int) and frame >= 0
            self.audio_at = frame if ok else None
            return 0 if ok else 1
        return self.lines(msg)


def _check_reply(reply: dict) -> None:
    assert reply["type"] == "error" and set(reply) == {"type", "line", "message"}, reply
    assert reply["line"] is None or isinstance(reply["line"], int), reply
    message = reply["message"]
    assert isinstance(message, str) and message and "\n" not in message and "\r" not in message, reply
    assert len(message) <= 1000, len(message)  # the one-line bound of the README


async def _replies(ws, until_sentinel: bool) -> list[dict]:
    """Error replies on ``ws`` up to the sentinel's (``until_sentinel``) or the socket's close."""
    import aiohttp

    out = []
    while True:
        msg = await ws.receive(timeout=20)
        if msg.type == aiohttp.WSMsgType.TEXT:
            out.append(json.loads(msg.data))
            if until_sentinel and "'zz-sentinel'" in out[-1]["message"]:
                return out
        else:
            assert not until_sentinel and msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                                       aiohttp.WSMsgType.CLOSING), (msg.type, msg.data)
            assert ws.close_code == 1009, ws.close_code
            return out


async def _send(ws, msg: str | bytes) -> None:
    await (ws.send_str(msg) if isinstance(msg, str) else ws.send_bytes(msg))


async def _plays_through(s, base: str, viewers=()) -> None:
    """/stats answers; a new sender's valid frame reaches a new viewer and every one of ``viewers``."""
    import aiohttp

    async with s.get(base + "stats") as r:
        assert r.status == 200
        stats = await r.json()
        assert stats["senders"] >= 0 and isinstance(stats["errors"], int), stats
    fresh = await s.ws_connect(base + "ws", compress=0)
    assert json.loads((await fresh.receive(timeout=20)).data)["type"] == "hello"
    async with s.ws_connect(base + "ingest") as sender:
        await sender.send_str("2.1 check 25 0\n" + " ".join(["0"] * 68) + f"\n{CHECK_FRAME}")
        for v in (fresh, *viewers):
            while True:
                msg = await v.receive(timeout=20)
                assert msg.type in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY), (msg.type, msg.data)
                if msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data).get("source_frame") == CHECK_FRAME:
                    break
    await fresh.close()


async def _ingest_example(base: str, messages) -> None:
    import aiohttp

    async with aiohttp.ClientSession() as s:
        ws, mirror, expected = await s.ws_connect(base + "ingest", compress=0), _Mirror(), 0
        for msg in messages:
            want = mirror.expect(msg)
            await _send(ws, msg)
            if want == _Mirror.CLOSE:  # the replies so far, then the close; the next messages on a new socket
                got = await _replies(ws, until_sentinel=False)
                assert len(got) == expected, (expected, got)
                for r in got:
                    _check_reply(r)
                ws, mirror, expected = await s.ws_connect(base + "ingest", compress=0), _Mirror(), 0
            else:
                expected += want
        expected += mirror.expect(SENTINEL)
        await ws.send_str(SENTINEL)
        got = await _replies(ws, until_sentinel=True)
        assert len(got) == expected, (expected, got)
        for r in got:
            _check_reply(r)
        await ws.close()
        await _plays_through(s, base)


@FUZZ
@given(messages=MESSAGES)
def test_live_ingest_messages(live, messages):
    srv, records = live
    asyncio.run(_ingest_example(srv.url, messages))
    records.check()


async def _viewer_example(base: str, messages) -> None:
    """A viewer that talks: /ws ignores what viewers send; a message of VIEWER_MESSAGE bytes or more closes it."""
    import aiohttp

    from fapstream.live.server import VIEWER_MESSAGE

    async with aiohttp.ClientSession() as s:
        viewer = await s.ws_connect(base + "ws", compress=0)
        assert json.loads((await viewer.receive(timeout=20)).data)["type"] == "hello"
        for msg in messages:
            await _send(viewer, msg)
            if len(msg.encode() if isinstance(msg, str) else msg) >= VIEWER_MESSAGE:
                while (m := await viewer.receive(timeout=20)).type in (aiohttp.WSMsgType.TEXT,
                                                                        aiohttp.WSMsgType.BINARY):
                    pass  # frames and audio sent before the close
                assert viewer.close_code == 1009, (m.type, viewer.close_code)
                viewer = await s.ws_connect(base + "ws", compress=0)
                assert json.loads((await viewer.receive(timeout=20)).data)["type"] == "hello"
        await _plays_through(s, base, viewers=(viewer,))
        await viewer.close()


@FUZZ
@given(messages=MESSAGES)
def test_live_viewer_messages(live, messages):
    srv, records = live
    asyncio.run(_viewer_example(srv.url, messages))
    records.check()


TCP_LINES = st.one_of(TEXT_MESSAGES.map(lambda t: t.encode("utf-8", "surrogatepass")), BINARY,
                      st.sampled_from([b"0 " * 32768, b"0" * 70_000]))


async def _tcp_example(base: str, port: int, chunks) -> None:
    import aiohttp

    from fapstream.mpeg4.fapfile import MAX_LINE_CHARS

    reader, writer = await asyncio.open_connection("127.0.0.1", port, limit=1 << 20)
    mirror, expected, cut, sent = _Mirror(), 0, False, []
    for line in (b"\n".join(chunks) + b"\n" + SENTINEL.encode() + b"\n").splitlines(keepends=True):
        sent.append(line)
        if len(line) > MAX_LINE_CHARS + 1:  # the server says so and ends the connection (nothing sent after it)
            expected, cut = expected + 1, True
            break
        expected += mirror.lines(line.decode("latin-1"))
    writer.write(b"".join(sent))
    got = []
    while True:
        try:
            line = await asyncio.wait_for(reader.readline(), 20)
        except ConnectionError:
            line = b""
        if not line:
            assert cut, got
            break
        got.append(json.loads(line))
        if "'zz-sentinel'" in got[-1]["message"]:
            break
    assert len(got) == expected, (expected, got)
    for r in got:
        _check_reply(r)
    writer.close()
    async with aiohttp.ClientSession() as s:
        await _plays_through(s, base)


@FUZZ
@given(chunks=st.lists(TCP_LINES, min_size=1, max_size=6))
def test_live_tcp_source_lines(live_tcp, chunks):
    srv, records, port = live_tcp
    asyncio.run(_tcp_example(srv.url, port, chunks))
    records.check()
