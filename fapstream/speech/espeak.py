"""Speech synthesis with espeak-ng's library, returning the samples and the synthesiser's own phoneme timings.

The binding is ctypes against ``libespeak-ng`` as the optional extra ``speech`` installs it (the PyPI wheel
``espeakng-loader`` bundles the library and its voice data). espeak-ng is licensed GPL-3: it is loaded only
when :func:`synthesize` is called, in a separate process, and fapstream does not link it.

Each call runs the library in a fresh child process (``python -I -S``, standard library only):

- determinism: the waveform generator keeps function-static state that no API call resets (the flutter
  index that jitters the pitch, the harmonic-spectrum double buffer, the phase), so in one process the same
  text gives different samples and phone timings each call, 10 ms apart; in a fresh process it gives the
  same ones every time;
- isolation: text is untrusted input to a C library with a history of memory-safety bugs; a crash ends the
  child, and the caller gets a one-line error.

The child initialises espeak-ng with ``AUDIO_OUTPUT_SYNCHRONOUS`` and ``espeakINITIALIZE_PHONEME_EVENTS``, and
its synth callback collects the 16-bit samples and the events; ``espeakEVENT_PHONEME`` (7) events carry the
mnemonic in ``id.string`` and their time as ``audio_position`` (ms) and ``sample`` (the sample index, which is
what is used when the two agree: it is exact where ``audio_position`` is truncated to the millisecond).
"""

from __future__ import annotations

import functools
import json
import os
import re
import subprocess
import sys
import threading
import wave
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, FapstreamError
from ..util.atomic import atomic_path
from ..util.optional import install_hint, require
from ..util.text import one_line
from . import phonemes
from .timing import Phone

MAX_TEXT = 10_000  # characters; about ten minutes of speech at the default rate
RATE_WPM = (80, 450)  # espeakRATE_MINIMUM, espeakRATE_MAXIMUM in speak_lib.h
SILENCE = "_"  # espeak-ng's own pause symbol; every pause ("_", "_:", "_!", ...) is reported as this
_STRESS = "',%="  # stress marks espeak-ng prefixes to a phoneme's mnemonic; they are not part of the phoneme
_VOICE_NAME = re.compile(r"[A-Za-z0-9_()/ .-]{1,80}(\+[A-Za-z0-9_-]{1,40})?")
_INSTALL = install_hint("speech")

# event types (espeak_EVENT_TYPE in speak_lib.h)
_WORD, _PHONEME = 1, 7


@dataclass(frozen=True)
class Word:
    """One word of the text as spoken: the text's characters and when its phonemes sound (seconds)."""

    text: str
    start: float
    end: float


@dataclass(frozen=True, eq=False)  # eq on numpy arrays is elementwise; identity is what makes sense here
class Speech:
    """Synthesised speech: mono int16 ``samples`` at ``rate`` Hz and the synthesiser's own timings."""

    samples: np.ndarray
    rate: int
    phones: tuple[Phone, ...]
    words: tuple[Word, ...]
    text: str
    voice: str

    @property
    def duration(self) -> float:
        """Seconds of audio."""
        return len(self.samples) / self.rate


# The child: standard library only (it runs with -I -S, so neither site-packages nor fapstream is importable),
# the library and data paths on its command line, the request as JSON on stdin; it answers with one JSON line
# and, for a synthesis, the native-endian int16 samples after it.
_CHILD = r'''
import ctypes, json, sys

lib_path, data_path = sys.argv[1], sys.argv[2]
req = json.loads(sys.stdin.buffer.read().decode("utf-8"))
out = sys.stdout.buffer

def reply(header, payload=b""):
    out.write(json.dumps(header).encode("utf-8") + b"\n")
    out.write(payload)
    out.flush()
    sys.exit(0)

class EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]

class Event(ctypes.Structure):  # espeak_EVENT, speak_lib.h (API revision 12, espeak-ng 1.5x)
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", EventId)]

class Voice(ctypes.Structure):  # espeak_VOICE; languages is (priority byte, NUL-terminated name)*, then 0
    _fields_ = [("name", ctypes.c_char_p), ("languages", ctypes.c_void_p), ("identifier", ctypes.c_char_p),
                ("gender", ctypes.c_ubyte), ("age", ctypes.c_ubyte), ("variant", ctypes.c_ubyte),
                ("xx1", ctypes.c_ubyte), ("score", ctypes.c_int), ("spare", ctypes.c_void_p)]

CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(Event))
lib = ctypes.CDLL(lib_path)
lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
lib.espeak_Initialize.restype = ctypes.c_int
lib.espeak_SetSynthCallback.argtypes = [CALLBACK]
lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
lib.espeak_SetVoiceByName.restype = ctypes.c_int
lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
lib.espeak_SetParameter.restype = ctypes.c_int
lib.espeak_ListVoices.argtypes = [ctypes.c_void_p]
lib.espeak_ListVoices.restype = ctypes.POINTER(ctypes.POINTER(Voice))
lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                             ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
lib.espeak_Synth.restype = ctypes.c_int

AUDIO_OUTPUT_SYNCHRONOUS, PHONEME_EVENTS, POS_CHARACTER, CHARS_UTF8, RATE = 2, 0x0001, 1, 1, 1
rate = lib.espeak_Initialize(AUDIO_OUTPUT_SYNCHRONOUS, 0, data_path.encode(), PHONEME_EVENTS)
if rate <= 0:
    reply({"error": "init"})

def voices():
    found, table, i = [], lib.espeak_ListVoices(None), 0
    while table[i]:
        v, langs = table[i].contents, []
        p = v.languages
        while p and ctypes.string_at(p, 1)[0] != 0:
            name = ctypes.string_at(p + 1)
            langs.append(name.decode("utf-8", "replace"))
            p += 2 + len(name)
        found.append({"name": (v.name or b"").decode("utf-8", "replace"),
                      "identifier": (v.identifier or b"").decode("utf-8", "replace"), "languages": langs})
        i += 1
    return found

if req.get("list"):
    reply({"voices": voices()})
def set_voice(name):
    # a voice file's name (en-us, fr) first; else a language code the list names (en-gb, zh, no) by the first
    # voice that speaks it, keeping a '+variant'
    if lib.espeak_SetVoiceByName(name.encode("utf-8")) == 0:
        return True
    lang, plus, variant = name.partition("+")
    for v in voices():
        if lang.lower() in (x.lower() for x in v["languages"]) and v["identifier"]:
            return lib.espeak_SetVoiceByName((v["identifier"] + plus + variant).encode("utf-8")) == 0
    return False

if not set_voice(req["voice"]):
    reply({"error": "voice", "voices": voices()})
lib.espeak_SetParameter(RATE, int(req["rate"]), 0)

chunks, events = [], []

def collect(wav, n, ev):
    # an exception here would be printed and swallowed by ctypes, and synthesis would go on: catch and abort
    try:
        if wav and n > 0:
            chunks.append(ctypes.string_at(wav, 2 * n))
        i = 0
        while ev[i].type != 0:  # espeakEVENT_LIST_TERMINATED
            e = ev[i]
            ident = e.id.string.decode("utf-8", "replace") if e.type == 7 else e.id.number
            events.append([e.type, e.text_position, e.length, e.audio_position, e.sample, ident])
            i += 1
        return 0
    except BaseException as exc:
        events.append(["error", repr(exc)])
        return 1

callback = CALLBACK(collect)
lib.espeak_SetSynthCallback(callback)
text = req["text"].encode("utf-8")
status = lib.espeak_Synth(text, len(text) + 1, 0, POS_CHARACTER, 0, CHARS_UTF8, None, None)
audio = b"".join(chunks)
reply({"status": status, "rate": rate, "events": events, "bytes": len(audio)}, audio)
'''


def _paths() -> tuple[str, str]:
    """The library and data paths from espeakng_loader, or a one-line error with the install command."""
    espeakng_loader = require("espeakng_loader", "speech", "speech synthesis", "espeak-ng (espeakng-loader)")
    try:
        lib, data = espeakng_loader.get_library_path(), espeakng_loader.get_data_path()
    except Exception as e:  # the loader raises a bare RuntimeError when its data folder is missing
        raise FapstreamError(f"espeak-ng's voice data is missing ({e}); reinstall it: {_INSTALL}") from None
    if not os.path.isfile(lib):
        raise FapstreamError(f"espeak-ng's library {lib} is missing; reinstall it: {_INSTALL}")
    return lib, data


def _run_child(request: dict, timeout: float) -> tuple[dict, bytes]:
    """Run one request in a fresh child process; its header and payload."""
    lib, data = _paths()
    try:
        proc = subprocess.run([sys.executable, "-I", "-S", "-c", _CHILD, lib, data],
                              input=json.dumps(request).encode("utf-8"), capture_output=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise FapstreamError(f"espeak-ng took more than {timeout:.0f} s; the text may be too long") from None
    except OSError as e:
        raise FapstreamError(f"cannot start the espeak-ng process ({e.strerror})") from None
    head, sep, payload = proc.stdout.partition(b"\n")
    if proc.returncode != 0 or not sep:
        if proc.returncode < 0:  # a crash inside the library (it has some on unusual text or voices)
            raise FapstreamError(f"espeak-ng crashed (signal {-proc.returncode}) on this request "
                                 f"(voice {request.get('voice', '-')!r}); expected other text or another voice")
        last = proc.stderr.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no message"]
        raise FapstreamError(f"espeak-ng failed (exit status {proc.returncode}: {one_line(last[0])[:200]})")
    header = json.loads(head)
    if header.get("error") == "init":
        raise FapstreamError(f"espeak-ng could not initialise with the data in {data}; reinstall it: {_INSTALL}")
    return header, payload


_voice_lock = threading.Lock()


@functools.lru_cache(maxsize=1)
def _voice_table() -> tuple[dict, ...]:
    """espeak-ng's voices (name, identifier, languages), listed once per process."""
    with _voice_lock:
        header, _ = _run_child({"list": True}, timeout=60)
    return tuple(header["voices"])


def _voice_names(table) -> list[str]:
    """The language codes voices can be chosen by, sorted."""
    return sorted({lang for v in table for lang in v["languages"] if lang != "variant"})


def voices() -> tuple[str, ...]:
    """The language codes espeak-ng's voices can be chosen by (``en-us``, ``fr``, ...); a variant may follow '+'."""
    return tuple(_voice_names(_voice_table()))


def _dictionary_of(identifier: str, data: str) -> str | None:
    """The pronunciation dictionary file a voice needs (``fo_dict``), from its voice file: its ``dictionary``
    line, else its first language up to the hyphen (as espeak-ng picks it); None when the file is unreadable."""
    try:
        with open(os.path.join(data, "lang", *identifier.split("/")), encoding="utf-8", errors="replace") as f:
            lines = [line.split() for line in f.read().splitlines()]
    except (OSError, ValueError):
        return None
    for key in ("dictionary", "language"):
        for words in lines:
            if len(words) >= 2 and words[0] == key:
                return words[1].split("-")[0] + "_dict"
    return None


def check_voice(voice: str) -> None:
    """ConfigError, before any synthesis, for a voice espeak-ng lists but cannot speak with: one whose
    pronunciation dictionary its data does not ship (it would say nothing, whatever the text)."""
    lang = voice.partition("+")[0].lower()
    _, data = _paths()
    for v in _voice_table():
        ident = v["identifier"]
        if lang != ident.rpartition("/")[2].lower() and lang not in (x.lower() for x in v["languages"]):
            continue
        dictionary = _dictionary_of(ident, data)
        if dictionary and not os.path.isfile(os.path.join(data, dictionary)):
            raise ConfigError(f"voice {voice!r}: espeak-ng's data has no pronunciation dictionary for it "
                              f"({dictionary}), so it cannot speak; expected another voice")
        return


def _bad_voice(voice: str, table) -> ConfigError:
    """The one-line error for an unknown voice, listing the available ones."""
    return ConfigError(f"voice {voice!r}: expected an espeak-ng voice, one of {', '.join(_voice_names(table))} "
                       f"(a variant may follow '+', e.g. en-us+f3)")


def _clean_text(text: str) -> str:
    """The text with control characters as spaces, checked for length and content."""
    if not isinstance(text, str):
        raise FapstreamError(f"text to speak: expected a string, got {type(text).__name__}")
    # a NUL would end the C string early; other control characters only confuse the tokenizer
    cleaned = "".join(c if c.isprintable() or c in "\n\t" else " " for c in text)
    if not cleaned.strip():
        raise FapstreamError("text to speak is empty: expected at least one word")
    if len(cleaned) > MAX_TEXT:
        raise FapstreamError(f"text to speak has {len(cleaned):,} characters: expected at most {MAX_TEXT:,} "
                             f"(split it into parts)")
    return cleaned


def synthesize(text: str, voice: str = "en-us", rate_wpm: int = 175, *, closures: bool = True) -> Speech:
    """Speak ``text`` with espeak-ng: the samples, and the phone and word timings espeak-ng reports for them."""
    # closures: espeak-ng times a stop at its release, counting the silent closure before it in the previous
    # phone; the lips (p), tongue tip (t) or back (k) close at the closure's start, so that is where the stop's
    # phone starts when this is on (see _closures). False gives the events' times unchanged.
    text = _clean_text(text)
    if not isinstance(voice, str) or not _VOICE_NAME.fullmatch(voice) or ".." in voice:
        raise ConfigError(f"voice {voice!r}: expected an espeak-ng voice name such as en-us or en-us+f3")
    if isinstance(rate_wpm, bool) or not isinstance(rate_wpm, (int, np.integer)) \
            or not RATE_WPM[0] <= rate_wpm <= RATE_WPM[1]:
        raise ConfigError(f"speaking rate {rate_wpm!r}: expected whole words per minute, "
                          f"{RATE_WPM[0]} to {RATE_WPM[1]}")
    check_voice(voice)
    # espeak-ng renders about 50 s of speech per second of CPU; allow a slow machine ten times that
    timeout = 30 + len(text) / 20
    header, payload = _run_child({"text": text, "voice": voice, "rate": int(rate_wpm)}, timeout)
    if header.get("error") == "voice":
        raise _bad_voice(voice, header["voices"])
    errors = [e[1] for e in header["events"] if e[0] == "error"]
    if errors or header["status"] != 0 or header["bytes"] != len(payload):
        why = errors[0] if errors else f"status {header['status']}, {len(payload)} of {header['bytes']} bytes"
        raise FapstreamError(f"espeak-ng synthesis failed ({why})")
    rate = int(header["rate"])
    samples = np.frombuffer(payload, dtype=np.int16).copy()
    samples.flags.writeable = False  # the dataclass is frozen; so is its audio
    phones, words = _timings(header["events"], text, rate, samples, closures)
    if not any(p.symbol != SILENCE for p in phones):
        raise FapstreamError(f"text to speak {text[:40]!r}: espeak-ng produced no phonemes for it")
    return Speech(samples, rate, phones, words, text, voice)


def _event_times(events, rate: int) -> list[float]:
    """Seconds of each event: the sample index where every event's agrees with its millisecond position."""
    by_sample = all(abs(e[4] * 1000 / rate - e[3]) <= 2 for e in events)
    return [e[4] / rate if by_sample else e[3] / 1000 for e in events]


def _timings(events, text: str, rate: int, samples: np.ndarray, closures: bool
             ) -> tuple[tuple[Phone, ...], tuple[Word, ...]]:
    """Phones (pauses and gaps as silence) and words from espeak-ng's event list."""
    end = len(samples) / rate
    marks = [e for e in events if e[0] in (_WORD, _PHONEME)]
    times = [min(max(t, 0.0), end) for t in _event_times(marks, rate)]
    # phoneme events in order, each with the index of the word event before it
    seq, word_events = [], []
    for e, t in zip(marks, times, strict=True):
        if e[0] == _WORD:
            word_events.append(e)
        else:
            symbol = e[5].lstrip(_STRESS) or e[5]
            if phonemes.is_control(symbol):
                continue  # a language switch "(en)", a tone or a virtual phoneme: not a phone
            seq.append((SILENCE if phonemes.is_silence(symbol) else symbol, t, len(word_events) - 1))
    for i in range(1, len(seq)):  # events are in audio order; guard against a rounding step backwards
        if seq[i][1] < seq[i - 1][1]:
            seq[i] = (seq[i][0], seq[i - 1][1], seq[i][2])
    raw = []
    if seq and seq[0][1] > 0:
        raw.append([SILENCE, 0.0, seq[0][1], -1])
    for i, (symbol, t, w) in enumerate(seq):
        raw.append([symbol, t, seq[i + 1][1] if i + 1 < len(seq) else end, w])
    if closures:
        _closures(raw, samples, rate)
    phones: list[Phone] = []
    spans: dict[int, list[float]] = {}
    for symbol, start, stop, w in raw:
        if symbol == SILENCE:
            if stop <= start:
                continue  # espeak-ng ends with a zero-length pause at the end of the audio
            if phones and phones[-1].symbol == SILENCE:  # "_:" then "_": one pause
                phones[-1] = Phone(SILENCE, phones[-1].start, stop)
                continue
        elif w >= 0:
            span = spans.setdefault(w, [start, stop])
            span[1] = stop
        phones.append(Phone(symbol, start, stop))
    if phones and phones[-1].end < end and phones[-1].symbol == SILENCE:
        phones[-1] = Phone(SILENCE, phones[-1].start, end)
    elif phones and phones[-1].end < end:
        phones.append(Phone(SILENCE, phones[-1].end, end))
    words = []
    for w, (start, stop) in sorted(spans.items()):
        pos, length = word_events[w][1], word_events[w][2]  # 1-based character position, characters
        words.append(Word(text[max(pos - 1, 0):max(pos - 1, 0) + max(length, 0)], start, stop))
    return tuple(phones), tuple(words)


# stops and affricates whose closure espeak-ng leaves to the phone before (its event marks the release)
STOPS = frozenset("p b t d k g tS dZ t# d# t2 d2 t[ d[ c J q ?".split())
MAX_CLOSURE = 0.1  # s: a stop's closure is 50-100 ms; a longer silence before it is a pause, not the closure
_QUIET = 0.01 * 32768  # |sample| below this is closure silence (espeak-ng's closures are exact zeros)


def _closures(raw: list, samples: np.ndarray, rate: int) -> None:
    """Start each stop at the closure silence just before its release (in place); the previous phone keeps
    at least 20 ms."""
    block = max(int(rate * 0.0025), 1)
    for i in range(1, len(raw)):
        symbol, start = raw[i][0], raw[i][1]
        if symbol not in STOPS:
            continue
        floor = max(start - MAX_CLOSURE, raw[i - 1][1] + 0.02)
        t = start
        while t - block / rate >= floor:
            a, b = int(round((t - block / rate) * rate)), int(round(t * rate))
            if b <= a or np.max(np.abs(samples[a:b].astype(np.int32))) > _QUIET:
                break
            t -= block / rate
        if t < start:
            raw[i][1] = raw[i - 1][2] = t


def write_wav(path: str | os.PathLike, samples: np.ndarray, rate: int) -> None:
    """Write int16 (or float in [-1, 1]) samples, mono or (frames, channels), as 16-bit PCM WAV, atomically."""
    a = np.asarray(samples)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] < 1 or a.shape[1] > 16:
        raise FapstreamError(f"{os.fspath(path)}: expected mono samples or (frames, channels), got shape "
                             f"{np.shape(samples)}")
    if isinstance(rate, bool) or not isinstance(rate, (int, np.integer)) or not 1000 <= rate <= 768_000:
        raise FapstreamError(f"{os.fspath(path)}: sample rate {rate!r}: expected whole Hz, 1000 to 768000")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise FapstreamError(f"{os.fspath(path)}: samples contain NaN or infinity")
        a = np.clip(np.round(a * 32767.0), -32768, 32767)
    elif a.dtype.kind in "iu":
        a = np.clip(a, -32768, 32767)  # wider integers would wrap around
    else:
        raise FapstreamError(f"{os.fspath(path)}: expected integer or float samples, got {a.dtype}")
    pcm = np.ascontiguousarray(a, dtype="<i2")
    with atomic_path(path) as tmp:
        with wave.open(tmp, "wb") as w:
            w.setnchannels(pcm.shape[1])
            w.setsampwidth(2)
            w.setframerate(int(rate))
            w.writeframes(pcm.tobytes())
