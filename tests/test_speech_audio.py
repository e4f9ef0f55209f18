"""The audio ends of speech to FAP: espeak-ng synthesis with its phoneme timings, WAV reading and resampling, and
PocketSphinx alignment and phone recognition. Synthesis and recognition skip when their optional packages are
absent; WAV reading needs neither."""

from __future__ import annotations

import importlib.util
import struct
import sys
import wave

import numpy as np
import pytest

from fapstream.errors import ConfigError, FapstreamError
from fapstream.speech import recognise
from fapstream.speech.recognise import align, read_audio, recognise_phones

HAVE_ESPEAK = importlib.util.find_spec("espeakng_loader") is not None
HAVE_SPHINX = importlib.util.find_spec("pocketsphinx") is not None
needs_espeak = pytest.mark.skipif(not HAVE_ESPEAK, reason="espeakng-loader is not installed")
needs_sphinx = pytest.mark.skipif(not HAVE_SPHINX, reason="pocketsphinx is not installed")

SENTENCE = "The quick brown fox jumps over the lazy dog."
ARPABET = set("AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW "
              "V W Y Z ZH SIL".split())


def one_line(exc) -> str:
    """The message, checked to be a single line."""
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg
    return msg


def contiguous(phones, duration, tol=1e-6):
    """Phones tile [0, duration]: each starts where the last ended."""
    assert phones[0].start == pytest.approx(0.0, abs=tol)
    for a, b in zip(phones, phones[1:], strict=False):
        assert a.start <= a.end == pytest.approx(b.start, abs=tol)
    assert phones[-1].end == pytest.approx(duration, abs=0.011)


# -------------------------------------------------------------------------------------------------- synthesis

@pytest.fixture(scope="module")
def espeak():
    """The espeak module (skips without espeakng-loader)."""
    if not HAVE_ESPEAK:
        pytest.skip("espeakng-loader is not installed")
    from fapstream.speech import espeak as mod
    return mod


@pytest.fixture(scope="module")
def sentence(espeak):
    """The pangram, synthesised once."""
    return espeak.synthesize(SENTENCE)


@needs_espeak
def test_synthesize_papa(espeak):
    s = espeak.synthesize("papa")
    assert s.samples.dtype == np.int16
    assert s.samples.ndim == 1
    assert s.rate == 22050
    assert 0.2 < s.duration < 2.0
    assert np.abs(s.samples).max() > 3000
    contiguous(s.phones, s.duration)
    symbols = [p.symbol for p in s.phones]
    assert all(p.alphabet == "espeak" for p in s.phones)
    assert symbols.count("p") == 2
    assert {"A:", "a", "aa", "@", "V"} & set(symbols)  # a-like vowels
    assert not any(c in sym for sym in symbols for c in "',")  # stress marks are not part of the phoneme
    assert [w.text for w in s.words] == ["papa"]
    assert s.words[0].start == next(p.start for p in s.phones if p.symbol == "p")


@needs_espeak
def test_sentence_phones_words_and_pauses(espeak):
    s = espeak.synthesize("Hello, papa. How are you?")
    contiguous(s.phones, s.duration)
    assert [w.text for w in s.words] == ["Hello", "papa", "How", "are", "you"]
    assert all(a.end <= b.start + 1e-9 for a, b in zip(s.words, s.words[1:], strict=False))
    # the comma and the full stop are pauses, reported as one "_" each (espeak-ng's "_:" then "_")
    inner = [p for p in s.phones[1:-1] if p.symbol == "_"]
    assert len(inner) >= 2
    assert all(p.duration > 0.05 for p in inner)
    assert not any(a.symbol == b.symbol == "_" for a, b in zip(s.phones, s.phones[1:], strict=False))
    from fapstream.speech.phonemes import viseme
    assert all(0 <= viseme(p.symbol, "espeak") <= 14 for p in s.phones)


@needs_espeak
def test_synthesis_is_deterministic(espeak, sentence):
    # espeak-ng's wave generator keeps state between calls in one process; each call runs in a fresh one
    again = [espeak.synthesize(SENTENCE) for _ in range(2)]
    for s in again:
        assert np.array_equal(s.samples, sentence.samples)
        assert s.phones == sentence.phones
        assert s.words == sentence.words


@needs_espeak
def test_stops_start_at_their_closure(espeak):
    raw = espeak.synthesize("a papa", closures=False)
    fixed = espeak.synthesize("a papa")
    p_raw = [p for p in raw.phones if p.symbol == "p"]
    p_fixed = [p for p in fixed.phones if p.symbol == "p"]
    assert len(p_raw) == len(p_fixed) == 2
    for a, b in zip(p_raw, p_fixed, strict=True):
        assert b.end == a.end
        assert a.start - 0.1 <= b.start < a.start - 0.01
        gap = fixed.samples[int(b.start * fixed.rate):int(a.start * fixed.rate)]
        assert np.abs(gap.astype(int)).max() <= 0.01 * 32768  # what was moved is the closure's silence
    contiguous(fixed.phones, fixed.duration)


@needs_espeak
def test_rate_changes_duration(espeak):
    slow, fast = espeak.synthesize("papa was here", rate_wpm=100), espeak.synthesize("papa was here", rate_wpm=300)
    assert slow.duration > 1.5 * fast.duration


@needs_espeak
@pytest.mark.parametrize("voice", ["xx-nowhere", "en-us+../../etc", ""])
def test_bad_voice(espeak, voice):
    with pytest.raises(ConfigError) as e:
        espeak.synthesize("hello", voice=voice)
    msg = one_line(e)
    assert "voice" in msg
    if voice == "xx-nowhere":
        assert "en-us" in msg
        assert "fr" in msg  # the available voices are listed


@needs_espeak
def test_voices_and_other_voice(espeak):
    assert {"en-us", "en", "fr", "de"} <= set(espeak.voices())
    s = espeak.synthesize("bonjour", voice="fr")
    assert s.duration > 0.2
    assert s.voice == "fr"


@pytest.mark.parametrize("text, expected", [("", "empty"), ("  \n\t ", "empty"), ("\x00\x01", "empty"),
                                            ("a" * 10_001, "at most 10,000"), (b"hi", "expected a string")])
def test_bad_text(text, expected):
    from fapstream.speech.espeak import synthesize  # checked before espeak-ng is looked for
    with pytest.raises(FapstreamError) as e:
        synthesize(text)
    assert expected in one_line(e)


@pytest.mark.parametrize("rate", [10, 1000, 175.5, True])
def test_bad_rate(rate):
    from fapstream.speech.espeak import synthesize
    with pytest.raises(ConfigError) as e:
        synthesize("hello", rate_wpm=rate)
    assert "80 to 450" in one_line(e)


def test_missing_espeak_names_the_extra(monkeypatch):
    from fapstream.speech import espeak as mod
    monkeypatch.setitem(sys.modules, "espeakng_loader", None)  # import fails as if not installed
    with pytest.raises(FapstreamError) as e:
        mod.synthesize("hello")
    assert "pip install 'fapstream[speech]'" in one_line(e)


def test_write_wav_round_trip(tmp_path):
    from fapstream.speech.espeak import write_wav
    x = (np.sin(np.arange(8000) * 0.05) * 20000).astype(np.int16)
    path = tmp_path / "out.wav"
    write_wav(path, x, 8000)
    with wave.open(str(path)) as w:
        assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (1, 2, 8000)
        assert np.array_equal(np.frombuffer(w.readframes(w.getnframes()), "<i2"), x)
    y, rate = read_audio(path, rate=None)
    assert rate == 8000
    assert np.allclose(y * 32768, x)
    assert [p.name for p in tmp_path.iterdir()] == ["out.wav"]  # no temporary left behind
    with pytest.raises(FapstreamError):
        write_wav(tmp_path / "bad.wav", x, 0)


# -------------------------------------------------------------------------------------------------- WAV reading

def wav_bytes(frames: np.ndarray, rate: int, *, tag=1, bits=16, extensible=False) -> bytes:
    """A WAV file of (frames, channels) samples already in the container's integer or float type."""
    frames = np.atleast_2d(frames.T).T
    channels = frames.shape[1]
    if bits == 24:
        v = frames.astype("<i4").reshape(-1)
        data = np.stack([v & 0xFF, (v >> 8) & 0xFF, (v >> 16) & 0xFF], axis=1).astype(np.uint8).tobytes()
    else:
        data = np.ascontiguousarray(frames).tobytes()
    block = channels * bits // 8
    if extensible:
        guid = struct.pack("<H", tag) + b"\x00\x00\x00\x00\x10\x00\x80\x00\x00\xaa\x00\x38\x9b\x71"
        fmt = struct.pack("<HHIIHHHHI", 0xFFFE, channels, rate, rate * block, block, bits, 22, bits, 3) + guid
    else:
        fmt = struct.pack("<HHIIHH", tag, channels, rate, rate * block, block, bits)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"LIST" + struct.pack("<I", 3) + b"abc\x00" \
        + b"data" + struct.pack("<I", len(data)) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


def sine(freq, rate, seconds=1.0, amp=0.5):
    """A float sine."""
    t = np.arange(int(rate * seconds)) / rate
    return amp * np.sin(2 * np.pi * freq * t)


def peak_hz(x, rate):
    """The frequency of the largest spectral peak."""
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    return np.argmax(spec) * rate / len(x)


def test_read_44k_stereo_24bit(tmp_path):
    left = sine(440, 44100, amp=0.5)
    frames = np.stack([left, left], axis=1) * (1 << 23)
    path = tmp_path / "stereo24.wav"
    path.write_bytes(wav_bytes(np.round(frames).astype(np.int32), 44100, bits=24))
    x, rate = read_audio(path)
    assert rate == 16000
    assert x.dtype == np.float32
    assert x.ndim == 1
    assert len(x) == pytest.approx(16000, abs=2)
    assert peak_hz(x, rate) == pytest.approx(440, abs=2)
    assert np.sqrt(np.mean(x[1000:-1000] ** 2)) == pytest.approx(0.5 / np.sqrt(2), rel=0.01)


def test_read_8k_mono_16bit(tmp_path):
    path = tmp_path / "mono8k.wav"
    path.write_bytes(wav_bytes(np.round(sine(1000, 8000) * 32767).astype("<i2"), 8000))
    x, rate = read_audio(path)
    assert rate == 16000
    assert len(x) == 16000
    assert peak_hz(x, rate) == pytest.approx(1000, abs=2)
    # the resampler adds nothing above the old Nyquist frequency
    spec = np.abs(np.fft.rfft(x))
    assert spec[4100:].max() < 1e-3 * spec.max()


@pytest.mark.parametrize("kind", ["u8", "i16-ext", "i32", "f32", "f64-ext"])
def test_read_other_encodings(tmp_path, kind):
    s = sine(300, 22050, 0.5)
    tag, bits, ext = {"u8": (1, 8, False), "i16-ext": (1, 16, True), "i32": (1, 32, False),
                      "f32": (3, 32, False), "f64-ext": (3, 64, True)}[kind]
    if kind == "u8":
        frames = np.round(s * 127 + 128).astype(np.uint8)
    elif bits == 16:
        frames = np.round(s * 32767).astype("<i2")
    elif kind == "i32":
        frames = np.round(s * 2147483647).astype("<i4")
    else:
        frames = s.astype("<f4" if bits == 32 else "<f8")
    path = tmp_path / f"{kind}.wav"
    path.write_bytes(wav_bytes(frames, 22050, tag=tag, bits=bits, extensible=ext))
    x, rate = read_audio(path, rate=None)
    assert rate == 22050
    assert np.max(np.abs(x - s)) < 0.01


def test_read_truncated_data_chunk(tmp_path):
    # a writer killed mid-file leaves the data size larger than the file: read what is there
    raw = bytearray(wav_bytes(np.round(sine(440, 16000) * 20000).astype("<i2"), 16000))
    raw[-32000 - 4:-32000] = struct.pack("<I", 0x7FFFFFF0)
    path = tmp_path / "cut.wav"
    path.write_bytes(bytes(raw[:-1001]))  # and an odd cut, mid-sample
    x, rate = read_audio(path, rate=None)
    assert len(x) == (32000 - 1001) // 2


def riff(*chunks: tuple[bytes, bytes], form: bytes = b"RIFF", sizes: int | None = None) -> bytes:
    """A RIFF file of (id, body) chunks; ``sizes`` replaces the RIFF and data sizes (0: streaming, 0xFFFFFFFF: pipe)."""
    body = b"WAVE" + b"".join(cid + struct.pack("<I", len(b) if sizes is None or cid != b"data" else sizes) + b
                              + b"\x00" * (len(b) & 1) for cid, b in chunks)
    return form + struct.pack("<I", len(body) if sizes is None else sizes) + body


def damaged_wav(samples: np.ndarray, rate: int, damage: str) -> bytes:
    """16-bit mono ``samples`` in a WAV that scipy.io.wavfile refuses or misreads."""
    fmt = struct.pack("<HHIIHH", 1, 1, rate, 2 * rate, 2, 16)
    data = samples.astype("<i2").tobytes()
    if damage in ("streaming", "pipe"):  # a writer that could not seek back to fill in the sizes
        return riff((b"fmt ", fmt), (b"data", data), sizes=0 if damage == "streaming" else 0xFFFFFFFF)
    if damage == "rf64":  # the 64-bit sizes in a ds64 chunk, 0xFFFFFFFF in the 32-bit ones
        ds64 = struct.pack("<QQQI", 0, len(data), len(samples), 0)
        return riff((b"ds64", ds64), (b"fmt ", fmt), (b"data", data), form=b"RF64", sizes=0xFFFFFFFF)
    if damage == "padded":  # each 2-byte sample in a 4-byte frame (block align 4)
        frames = np.stack([samples.astype("<i2"), np.full(len(samples), 0x5555, "<i2")], axis=1)
        return riff((b"fmt ", struct.pack("<HHIIHH", 1, 1, rate, 4 * rate, 4, 16)), (b"data", frames.tobytes()))
    assert damage == "data first"
    return riff((b"data", data), (b"fmt ", fmt))


@pytest.mark.parametrize("damage", ["streaming", "pipe", "rf64", "padded", "data first"])
def test_wavs_scipy_cannot_read_as_they_are_are_read_through_a_repaired_copy(tmp_path, monkeypatch, damage):
    s = np.round(sine(440, 16000, 0.25) * 20000).astype("<i2")
    path = tmp_path / "damaged.wav"
    path.write_bytes(damaged_wav(s, 16000, damage))
    repaired = []
    real = recognise._repaired
    monkeypatch.setattr(recognise, "_repaired", lambda *a: repaired.append(a) or real(*a))
    x, rate = read_audio(path, rate=None, check_level=False)
    assert len(repaired) == 1
    assert rate == 16000
    np.testing.assert_array_equal(x, s.astype(np.float32) / 32768)


def test_plain_wavs_are_read_by_scipy_as_they_are(tmp_path, monkeypatch):
    monkeypatch.setattr(recognise, "_repaired", lambda *a: pytest.fail("a plain WAV went through the repaired copy"))
    s = sine(300, 22050, 0.5)
    for name, frames, kw in [("i16", np.round(s * 32767).astype("<i2"), {}),
                             ("stereo24", np.round(np.stack([s, s], 1) * (1 << 23)).astype(np.int32), {"bits": 24}),
                             ("f64-ext", s.astype("<f8"), {"tag": 3, "bits": 64, "extensible": True})]:
        path = tmp_path / f"{name}.wav"
        path.write_bytes(wav_bytes(frames, 22050, **kw))
        x, rate = read_audio(path, rate=None)
        assert rate == 22050
        assert np.max(np.abs(x - s)) < 0.01, name


def test_unreadable_audio(tmp_path):
    text = tmp_path / "notes.wav"
    text.write_text("these are not samples\n")
    with pytest.raises(FapstreamError) as e:
        read_audio(text)
    assert "not a WAV file" in one_line(e)
    assert "notes.wav" in str(e.value)
    with pytest.raises(FapstreamError) as e:
        read_audio(tmp_path / "missing.wav")
    assert "cannot read" in one_line(e)
    with pytest.raises(FapstreamError) as e:
        read_audio(tmp_path)
    assert "cannot read" in one_line(e)
    mulaw = tmp_path / "mulaw.wav"
    mulaw.write_bytes(wav_bytes(np.zeros(800, np.uint8), 8000, tag=7, bits=8))
    with pytest.raises(FapstreamError) as e:
        read_audio(mulaw)
    assert "mu-law" in one_line(e)
    assert "PCM" in str(e.value)


def test_empty_silent_and_long_audio(tmp_path):
    empty = tmp_path / "empty.wav"
    empty.write_bytes(wav_bytes(np.zeros(0, "<i2"), 16000))
    with pytest.raises(FapstreamError) as e:
        read_audio(empty)
    assert "empty" in one_line(e)
    silent = tmp_path / "silent.wav"
    silent.write_bytes(wav_bytes(np.zeros(16000, "<i2"), 16000))
    with pytest.raises(FapstreamError) as e:
        read_audio(silent)
    assert "near-silent" in one_line(e)
    hiss = tmp_path / "hiss.wav"
    hiss.write_bytes(wav_bytes(np.random.default_rng(0).integers(-3, 4, 16000).astype("<i2"), 16000))
    with pytest.raises(FapstreamError) as e:
        read_audio(hiss)
    assert "near-silent" in one_line(e)
    assert "dBFS" in str(e.value)
    assert len(read_audio(silent, check_level=False)[0]) == 16000
    long = tmp_path / "long.wav"  # 601 s at 1 kHz, 8-bit: small on disk, refused from its header
    long.write_bytes(wav_bytes(np.full(601_000, 128, np.uint8), 1000, bits=8))
    with pytest.raises(FapstreamError) as e:
        read_audio(long)
    assert "at most 10 min" in one_line(e)


def test_missing_pocketsphinx_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pocketsphinx", None)
    monkeypatch.setattr(recognise, "_decoders", {})
    x = (sine(200, 16000) * 32767).astype(np.int16)
    for call in (lambda: recognise_phones(x), lambda: align(x, "hello")):
        with pytest.raises(FapstreamError) as e:
            call()
        assert "pip install 'fapstream[speech]'" in one_line(e)


# ------------------------------------------------------------------------------------------------ PocketSphinx

def onset_errors(truth, rec):
    """For each truth phone (not silence, not zero-length), the distance to the nearest recognised onset of the
    same viseme within 150 ms (inf when there is none)."""
    from fapstream.speech.phonemes import is_silence, viseme
    out = []
    for p in truth:
        if is_silence(p.symbol, p.alphabet) or p.duration == 0:
            continue
        v = viseme(p.symbol, p.alphabet)
        d = [abs(q.start - p.start) for q in rec if viseme(q.symbol, q.alphabet) == v]
        out.append(min(d) if d and min(d) <= 0.15 else np.inf)
    return np.array(out)


@pytest.fixture(scope="module")
def sentence_wav(sentence, tmp_path_factory):
    """The pangram as a WAV file (the path a recording takes)."""
    from fapstream.speech.espeak import write_wav
    path = tmp_path_factory.mktemp("speech") / "pangram.wav"
    write_wav(path, sentence.samples, sentence.rate)
    return path


@needs_espeak
@needs_sphinx
def test_align_matches_espeak_timings(sentence, sentence_wav):
    phones = align(sentence_wav, SENTENCE)
    assert all(p.alphabet == "arpabet" and p.symbol in ARPABET for p in phones)
    contiguous(phones, sentence.duration)
    words = [p.symbol for p in phones if p.symbol != "SIL"]
    assert words[:6] == ["DH", "AH", "K", "W", "IH", "K"]
    assert words[-3:] == ["D", "AO", "G"]
    errors = onset_errors(sentence.phones, phones)
    assert np.mean(np.isfinite(errors)) >= 0.8
    assert np.median(errors) < 0.050
    # samples in memory give the same answer as the file
    assert align(sentence, SENTENCE) == phones
    assert align((sentence.samples, sentence.rate), SENTENCE) == phones


@needs_sphinx
def test_align_errors(tmp_path):
    x = (sine(200, 16000) * 32767).astype(np.int16)
    with pytest.raises(FapstreamError) as e:
        align(x, "hello qwzxv 42")
    msg = one_line(e)
    assert "qwzxv" in msg
    assert "42" in msg
    assert "dictionary" in msg
    with pytest.raises(FapstreamError) as e:
        align(x, " ,. ")
    assert "transcript is empty" in one_line(e)
    with pytest.raises(FapstreamError) as e:
        align(np.zeros(16000, np.int16), "hello")
    assert "near-silent" in one_line(e)
    with pytest.raises(FapstreamError) as e:
        align(np.zeros(0, np.int16), "hello")
    assert "empty" in one_line(e)
    with pytest.raises(FapstreamError) as e:
        align(np.ones(1000 * 601, np.int16) * 1000, "hello", rate=1000)
    assert "at most 10 min" in one_line(e)


@needs_espeak
@needs_sphinx
def test_recognise_phones_is_plausible(sentence, sentence_wav):
    phones = recognise_phones(sentence_wav)
    assert all(p.alphabet == "arpabet" and p.symbol in ARPABET for p in phones)
    contiguous(phones, sentence.duration)
    assert phones[0].symbol == "SIL" or phones[0].duration < 0.1
    spoken = [p for p in phones if p.symbol != "SIL"]
    truth = [p for p in sentence.phones if p.symbol != "_"]
    assert 0.4 * len(truth) <= len(spoken) <= 1.5 * len(truth)
    assert {"AA", "AH", "IY", "OW", "UW", "EH", "IH", "AO", "AE", "EY"} & {p.symbol for p in spoken}
    errors = onset_errors(sentence.phones, phones)
    assert np.mean(np.isfinite(errors)) >= 0.4  # free recognition drops and confuses phones; alignment does not
    assert recognise_phones(sentence_wav) == phones  # deterministic


@needs_sphinx
def test_recognise_nothing_in_noise():
    with pytest.raises(FapstreamError) as e:
        recognise_phones(np.zeros(8000, np.float32), rate=16000)
    assert "near-silent" in one_line(e)
