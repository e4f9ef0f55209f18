"""Phone timings from a recording with PocketSphinx: alignment to a transcript, or free phone recognition.

PocketSphinx (PyPI ``pocketsphinx`` 5.x, the optional extra ``speech``) ships the en-us acoustic model, the CMU
dictionary and a phone language model; nothing is downloaded. Audio is read from WAV (8/16/24/32-bit PCM and
32/64-bit float, any rate, any channel count, WAVE_FORMAT_EXTENSIBLE and RF64 included) by scipy.io.wavfile, through
a repaired copy for the files it misreads (sizes left unset by a streaming or killed writer, RF64, padded frames),
mixed to mono and resampled to the model's 16 kHz with a polyphase filter.

- :func:`align`: forced alignment. PocketSphinx first aligns the words (an FSG built from the transcript, with
  optional silence between words), then a second pass over the same audio gives phone segments. Phones are
  ARPAbet without stress digits; silence, noise and fillers are ``SIL``.
- :func:`recognise_phones`: the audio alone, decoded with the phone N-gram (allphone search). Much less
  accurate than alignment (phones are dropped and confused), but needs no transcript.

PocketSphinx quirks worth knowing (each one cost a failed or drifting evaluation):

- digital silence (runs of exact zeros, as synthesised speech has between phrases) makes its log-energy
  features degenerate, and alignment then fails with "Final result does not match the grammar". The audio
  handed to it carries a fixed-seed Gaussian dither of one LSB (half an LSB, rounded away, is not enough),
  which cures that and keeps results deterministic (its own ``dither`` option reseeds per decoder);
- with the default bestpath pass, ``set_alignment`` fails ("Failed to set up sub-word alignment") for about
  a third of sentences; the aligning decoder runs without it;
- feature extraction (the cepstral mean) carries over between utterances of one decoder, so the same audio
  gave different phones on a second call; it is reset before each utterance;
- reported frame indices are where a frame's window *starts*; boundaries are moved to between frame centres
  (+7.8 ms), which removes a systematic early bias.
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
import struct
import threading
import warnings
from fractions import Fraction

import numpy as np

from ..errors import FapstreamError
from ..util.optional import install_hint, require
from .timing import Phone

log = logging.getLogger(__name__)

RATE = 16_000  # Hz, the en-us acoustic model's
MAX_SECONDS = 600.0  # ten minutes: an utterance, not an audiobook; alignment memory grows with length
MIN_SECONDS = 0.1  # shorter than a syllable: nothing to recognise (and PocketSphinx gets too few frames)
MIN_LEVEL_DBFS = -55.0  # loudest 20 ms frames below this: near-silent (quiet speech is -35..-20 dBFS)
SILENCE = "SIL"
_INSTALL = install_hint("speech")
_ARPABET = frozenset("AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW "
                     "V W Y Z ZH".split())

# WAV format tags
_PCM, _FLOAT, _EXTENSIBLE = 0x0001, 0x0003, 0xFFFE
_TAG_NAMES = {0x0002: "MS ADPCM", 0x0006: "A-law", 0x0007: "mu-law", 0x0011: "IMA ADPCM", 0x0031: "GSM 6.10",
              0x0055: "MP3", 0x0050: "MPEG"}


# ---------------------------------------------------------------------------------------------- reading audio

def _where(path) -> str:
    """How errors name the audio."""
    return "<samples>" if path is None else os.fspath(path)


def _parse_wav(f, where: str) -> tuple[int, int, int, int, int, int, int, bool]:
    """(format tag, channels, rate, bits, block align, data offset, data bytes, as is) from a RIFF/RF64 WAVE header.

    Only the chunk headers are read. ``as is``: scipy.io.wavfile reads the file correctly as it stands (a RIFF
    file, 'fmt ' before 'data', the data size true, frames not padded); it misreads or refuses the others.
    """
    f.seek(0, io.SEEK_END)
    size = f.tell()
    f.seek(0)
    head = f.read(12)
    if len(head) < 12 or head[:4] not in (b"RIFF", b"RF64") or head[8:12] != b"WAVE":
        raise FapstreamError(f"{where}: not a WAV file (expected a RIFF/WAVE header, found {head[:4]!r}); "
                             f"convert it with ffmpeg -i IN -c:a pcm_s16le OUT.wav")
    fmt = None
    data = None
    ds64_data = None
    true_size = True
    pos = 12
    while pos + 8 <= size:
        f.seek(pos)
        cid, csize = struct.unpack("<4sI", f.read(8))
        body = pos + 8
        if cid == b"ds64" and csize >= 16:  # RF64: the real sizes, 64-bit
            ds64_data = struct.unpack("<QQ", f.read(16))[1]
        elif cid == b"fmt ":
            raw = f.read(min(csize, 40))
            if len(raw) < 16:
                raise FapstreamError(f"{where}: WAV 'fmt ' chunk is truncated ({len(raw)} bytes, expected 16+)")
            tag, channels, rate, _, block, bits = struct.unpack("<HHIIHH", raw[:16])
            if tag == _EXTENSIBLE and len(raw) >= 26:  # the real format is the sub-format GUID's first two bytes
                tag = struct.unpack("<H", raw[24:26])[0]
            fmt = (tag, channels, rate, bits, block)
        elif cid == b"data":
            n = ds64_data if (head[:4] == b"RF64" and csize == 0xFFFFFFFF and ds64_data) else csize
            # a writer that was killed, or one streaming to a pipe, leaves the size 0 or too large: take what is
            # there rather than refuse a file every player accepts
            if n == 0 or n > size - body:
                n = size - body
            true_size = fmt is not None and n == csize
            data = (body, n)
            csize = n
            if fmt is not None:
                break
        pos = body + csize + (csize & 1)  # chunks are padded to even sizes
    if fmt is None:
        raise FapstreamError(f"{where}: WAV file has no 'fmt ' chunk (expected one before the audio)")
    if data is None:
        raise FapstreamError(f"{where}: WAV file has no 'data' chunk (no audio)")
    tag, channels, rate, bits, block = fmt
    riff_end = struct.unpack("<I", head[4:8])[0] + 8
    as_is = (head[:4] == b"RIFF" and true_size and riff_end >= data[0] + data[1]
             and 0 < block == channels * ((bits + 7) // 8) and data[1] % block == 0)
    return tag, channels, rate, bits, block, data[0], data[1], as_is


def _check_encoding(tag: int, bits: int, where: str) -> None:
    """Refuse what is not plain PCM or float: compressed WAVs (mu-law, ADPCM, MP3 ...) and odd sample widths."""
    if (tag == _PCM and 1 <= (bits + 7) // 8 <= 4) or (tag == _FLOAT and bits in (32, 64)):
        return
    kind = _TAG_NAMES.get(tag, f"format tag 0x{tag:04x}")
    what = f"{bits}-bit {'PCM' if tag == _PCM else 'float' if tag == _FLOAT else kind}"
    raise FapstreamError(f"{where}: unsupported WAV encoding ({what}); expected 8/16/24/32-bit PCM or "
                         f"32/64-bit float (convert with ffmpeg -i IN -c:a pcm_s16le OUT.wav)")


def _repaired(f, tag: int, channels: int, rate: int, bits: int, block: int, offset: int, nbytes: int) -> io.BytesIO:
    """The fallback for a WAV scipy.io.wavfile misreads: a copy with a plain RIFF header and true sizes, its frames
    without padding, cut to whole frames (RF64, killed or streaming writers, data before 'fmt ', padded frames)."""
    f.seek(offset)
    raw = f.read(nbytes)
    frame = channels * ((bits + 7) // 8)
    if block > frame:  # frames padded beyond their samples (rare, but the header allows it)
        n = len(raw) // block
        raw = np.frombuffer(raw, np.uint8, count=n * block).reshape(n, block)[:, :frame].tobytes()
    raw = raw[:len(raw) // frame * frame]
    pad = b"\0" * (len(raw) & 1)  # chunks are padded to even sizes
    fmt = struct.pack("<HHIIHH", tag, channels, rate, rate * frame, frame, bits)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", len(raw)) + raw + pad
    return io.BytesIO(b"RIFF" + struct.pack("<I", len(body)) + body)


def _read_samples(f, as_is: bool, *layout: int) -> np.ndarray:
    """The samples as scipy.io.wavfile reads them: from the file itself when it can read it as it stands (see
    :func:`_parse_wav`), else from the :func:`_repaired` copy. ``layout``: :func:`_repaired`'s arguments."""
    from scipy.io import wavfile

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wavfile.WavFileWarning)  # the chunks it skips (LIST ...): the header is checked
        if as_is:
            f.seek(0)
            try:
                return wavfile.read(f)[1]
            except ValueError:  # a detail it reads otherwise (an unusual sub-format GUID ...): the repaired copy
                pass
        return wavfile.read(_repaired(f, *layout))[1]


def _to_float(x: np.ndarray, where: str) -> np.ndarray:
    """(frames, channels) float32 in [-1, 1] from scipy.io.wavfile's samples (8-bit is unsigned; 24-bit arrives
    left-justified in int32, so one scale serves 24 and 32 bits)."""
    if x.dtype == np.uint8:
        y = (x.astype(np.float32) - 128.0) / 128.0
    elif x.dtype == np.int16:
        y = x.astype(np.float32) / 32768.0
    elif x.dtype == np.int32:
        y = (x.astype(np.float64) / float(1 << 31)).astype(np.float32)
    else:
        y = x.astype(np.float32)
        if not np.all(np.isfinite(y)):
            raise FapstreamError(f"{where}: float WAV contains NaN or infinite samples")
        y = np.clip(y, -1.0, 1.0)
    return y if y.ndim == 2 else y[:, None]


def _resample(x: np.ndarray, src: int, dst: int) -> np.ndarray:
    """Polyphase resampling of mono float samples from ``src`` Hz to ``dst`` Hz."""
    if src == dst:
        return x
    from scipy.signal import resample_poly

    # odd rates (44101 Hz) would need a filter thousands of taps long; a ratio within 0.1 % of exact is inaudible
    # and off by less than a millisecond over ten minutes
    ratio = Fraction(dst, src).limit_denominator(1000)
    return resample_poly(x, ratio.numerator, ratio.denominator).astype(np.float32)


def _level_dbfs(x: np.ndarray, rate: int) -> float:
    """Level of the loudest 2 % of 20 ms frames, dBFS: speech is loud somewhere; a click or two is not speech."""
    n = max(int(rate * 0.02), 1)
    frames = len(x) // n
    if frames == 0:
        rms = float(np.sqrt(np.mean(np.square(x, dtype=np.float64)))) if len(x) else 0.0
    else:
        e = np.sqrt(np.mean(np.square(x[:frames * n].reshape(frames, n), dtype=np.float64), axis=1))
        rms = float(np.percentile(e, 98))
    return 20 * math.log10(rms) if rms > 0 else -math.inf


def _finish(x: np.ndarray, rate: int, target: int | None, where: str, check_level: bool) -> tuple[np.ndarray, int]:
    """Checks shared by files and arrays: length, level, then resampling."""
    if len(x) == 0:
        raise FapstreamError(f"{where}: the audio is empty (no samples)")
    seconds = len(x) / rate
    if seconds < MIN_SECONDS:
        raise FapstreamError(f"{where}: the audio is {seconds * 1000:.0f} ms long: expected at least "
                             f"{MIN_SECONDS * 1000:.0f} ms of speech")
    if seconds > MAX_SECONDS:
        raise FapstreamError(f"{where}: the audio is {seconds / 60:.1f} min long: expected at most "
                             f"{MAX_SECONDS / 60:.0f} min (split it)")
    if check_level:
        level = _level_dbfs(x, rate)
        if level < MIN_LEVEL_DBFS:
            shown = "digital silence" if level == -math.inf else f"{level:.0f} dBFS"
            raise FapstreamError(f"{where}: the audio is near-silent ({shown} in its loudest frames): expected "
                                 f"speech above {MIN_LEVEL_DBFS:.0f} dBFS")
    if target is not None and target != rate:
        x, rate = _resample(x, rate, target), target
    return np.ascontiguousarray(x, dtype=np.float32), rate


def read_audio(path: str | os.PathLike, rate: int | None = RATE, *, check_level: bool = True
               ) -> tuple[np.ndarray, int]:
    """Read a WAV file as float32 mono samples in [-1, 1] at ``rate`` Hz (16 kHz; None keeps the file's)."""
    where = _where(path)
    try:
        with open(path, "rb") as f:
            tag, channels, src, bits, block, offset, nbytes, as_is = _parse_wav(f, where)
            if channels < 1 or channels > 64 or src < 1000 or src > 768_000 or bits < 8 or bits > 64:
                raise FapstreamError(f"{where}: implausible WAV header ({channels} channels, {src} Hz, {bits}-bit)")
            frame = max(block, channels * ((bits + 7) // 8))
            seconds = nbytes // frame / src
            if seconds > MAX_SECONDS:  # before reading it: a 4 GB file is refused in microseconds
                raise FapstreamError(f"{where}: the audio is {seconds / 60:.1f} min long: expected at most "
                                     f"{MAX_SECONDS / 60:.0f} min (split it)")
            _check_encoding(tag, bits, where)
            data = _read_samples(f, as_is, tag, channels, src, bits, block, offset, nbytes)
    except OSError as e:
        raise FapstreamError(f"{where}: cannot read it ({e.strerror or e})") from None
    x = _to_float(data, where)
    mono = x[:, 0] if channels == 1 else x.mean(axis=1, dtype=np.float32)
    return _finish(mono, src, rate, where, check_level)


def _as_samples(audio, rate: int | None) -> tuple[np.ndarray, str]:
    """16 kHz float mono samples from a path, a Speech, a (samples, rate) pair or an array (at ``rate``)."""
    if isinstance(audio, (str, os.PathLike)):
        x, _ = read_audio(audio, RATE)
        return x, os.fspath(audio)
    if hasattr(audio, "samples") and hasattr(audio, "rate"):  # fapstream.speech.espeak.Speech
        audio, rate = audio.samples, audio.rate
    elif isinstance(audio, tuple) and len(audio) == 2:
        audio, rate = audio
    a = np.asarray(audio)
    where = "<samples>"
    if rate is None:
        raise FapstreamError(f"{where}: expected the sample rate with the samples (rate=...)")
    if isinstance(rate, bool) or not isinstance(rate, (int, np.integer)) or not 1000 <= rate <= 768_000:
        raise FapstreamError(f"{where}: sample rate {rate!r}: expected whole Hz, 1000 to 768000")
    if a.ndim == 2:
        a = a.mean(axis=1) if a.dtype.kind == "f" else a.astype(np.float64).mean(axis=1)
    if a.ndim != 1:
        raise FapstreamError(f"{where}: expected mono samples or (frames, channels), got shape {np.shape(audio)}")
    if a.dtype.kind in "iu":  # full scale of the integer type (int16 from synthesis and most recorders)
        info = np.iinfo(a.dtype)
        half = (int(info.max) + 1) / 2 if info.min == 0 else int(info.max) + 1
        x = ((a.astype(np.float64) - (half if info.min == 0 else 0)) / half).astype(np.float32)
    elif a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise FapstreamError(f"{where}: samples contain NaN or infinity")
        x = np.clip(a, -1.0, 1.0).astype(np.float32)
    else:
        raise FapstreamError(f"{where}: expected integer or float samples, got {a.dtype}")
    x, _ = _finish(x, int(rate), RATE, where, check_level=True)
    return x, where


def _pcm(x: np.ndarray) -> bytes:
    """16-bit PCM for PocketSphinx: peak-normalised, with a fixed-seed one-LSB dither (see the module docstring)."""
    peak = float(np.max(np.abs(x))) if len(x) else 0.0
    gain = 0.9 * 32767.0 / peak if peak > 0 else 1.0  # gain does not matter to CMN-normalised features
    noise = np.random.default_rng(0).standard_normal(len(x))
    return np.clip(np.round(x * gain + noise), -32768, 32767).astype("<i2").tobytes()


# ------------------------------------------------------------------------------------------------ PocketSphinx

_lock = threading.Lock()  # one decoder of each kind per process: loading the model takes ~0.3 s
_decoders: dict[str, object] = {}


def _pocketsphinx():
    """The pocketsphinx module, or a one-line MissingDependency with the install command."""
    return require("pocketsphinx", "speech", "phone recognition", "PocketSphinx")


# recognise_phones' phone-LM weight and word (here: phone) insertion penalty: the defaults (lw 6.5, wip 0.65,
# values for word decoding) let the phone LM drop half the phones; these were chosen with
# ``scripts/eval_lipsync.py --tune`` on sentences other than the evaluated ones (pip has no effect in allphone)
ALLPHONE_LW = 1.0
ALLPHONE_WIP = 10.0


def _decoder(kind: str):
    """The process's aligning or phone-recognising decoder (created on first use; call with _lock held)."""
    d = _decoders.get(kind)
    if d is None:
        ps = _pocketsphinx()
        common = dict(samprate=RATE, loglevel="FATAL")
        try:
            if kind == "align":
                # bestpath re-scores the word lattice; its hypothesis then often cannot be phone-aligned
                # ("Failed to set up sub-word alignment", a third of test sentences); the FSG pass needs no lattice
                d = ps.Decoder(lm=None, bestpath=False, **common)
            else:
                d = ps.Decoder(allphone=ps.get_model_path("en-us/en-us-phone.lm.bin"), lw=ALLPHONE_LW,
                               wip=ALLPHONE_WIP, **common)
        except (RuntimeError, ValueError) as e:
            raise FapstreamError(f"PocketSphinx could not load its en-us model ({e}); reinstall it: "
                                 f"{_INSTALL}") from None
        _decoders[kind] = d
    # feature extraction (the cepstral mean and its history) carries over from one utterance to the next;
    # resetting it (0.1 ms) makes the answer depend on the audio alone, not on what was decoded before
    d.reinit_feat()
    return d


def _frame_time(decoder):
    """Seconds of frame index k as a phone boundary: k / frate + (window / 2 - hop / 2).

    Frame k's analysis window starts at k / frate and is centred half a window later (12.8 ms of 25.6 ms); a
    boundary PocketSphinx puts between frames k-1 and k lies between their centres, 7.8 ms after k / frate.
    Without this, every onset comes out 8 ms early (measured: -11.6 ms median against espeak-ng's truth)."""
    frate = int(decoder.config["frate"])
    offset = float(decoder.config["wlen"]) / 2 - 0.5 / frate
    return lambda k: k / frate + offset


def _phone(name: str) -> str:
    """ARPAbet without stress digits; silence, noise and fillers (+NSN+, <sil>, ...) as SIL."""
    base = name.rstrip("012")
    return base if base in _ARPABET else SILENCE


def _phones(segments, duration: float) -> tuple[Phone, ...]:
    """Phones from (name, start s, end s): clipped to the audio, gaps and the ends filled with SIL, SIL merged."""
    out: list[Phone] = []
    t = 0.0
    for name, start, end in segments:
        start, end = min(max(start, t), duration), min(max(end, start), duration)
        symbol = _phone(name)
        if start > t:
            out.append(Phone(SILENCE, t, start, "arpabet"))
        if end <= start:
            continue
        out.append(Phone(symbol, start, end, "arpabet"))
        t = end
    if t < duration:
        out.append(Phone(SILENCE, t, duration, "arpabet"))
    merged: list[Phone] = []
    for p in out:
        if merged and p.symbol == SILENCE and merged[-1].symbol == SILENCE:
            merged[-1] = Phone(SILENCE, merged[-1].start, p.end, "arpabet")
        else:
            merged.append(p)
    return tuple(merged)


def _words(decoder, transcript: str) -> list[str]:
    """The transcript as dictionary words (lower case, punctuation gone), or an error naming the unknown ones."""
    if not isinstance(transcript, str):
        raise FapstreamError(f"transcript: expected a string, got {type(transcript).__name__}")
    text = transcript.lower().replace("\u2019", "'").replace("\u2018", "'")
    words, unknown = [], []
    for token in re.findall(r"[^\W_]+(?:'[^\W_]+)*'?", text):
        for w in (token, token.strip("'")):
            if w and decoder.lookup_word(w) is not None:
                words.append(w)
                break
        else:
            unknown.append(token)
    if unknown:
        shown = ", ".join(dict.fromkeys(unknown[:12]))
        raise FapstreamError(f"transcript: {len(unknown)} word(s) not in PocketSphinx's en-us dictionary: {shown} "
                             f"(spell out numbers and abbreviations)")
    if not words:
        raise FapstreamError("transcript is empty: expected the words spoken in the audio")
    return words


class AlignmentFailed(FapstreamError):
    """PocketSphinx found no alignment of the transcript to the audio (the words are known, the audio is speech)."""


def align_or_recognise(audio, transcript: str, *, rate: int | None = None) -> tuple[Phone, ...]:
    """:func:`align`, and when PocketSphinx cannot align the transcript (it fails on some clean synthetic speech)
    :func:`recognise_phones` with a warning saying so; other errors (unknown words, no speech) are raised."""
    try:
        return align(audio, transcript, rate=rate)
    except AlignmentFailed as e:
        log.warning("%s; falling back to free phone recognition, which is less accurate", e)
        return recognise_phones(audio, rate=rate)


def align(audio, transcript: str, *, rate: int | None = None) -> tuple[Phone, ...]:
    """Phone timings (ARPAbet, SIL for silence) of ``audio`` forced-aligned to ``transcript`` with PocketSphinx."""
    # audio: a WAV path, a Speech, a (samples, rate) pair, or a bare array at ``rate`` Hz (16 kHz if not given)
    x, where = _as_samples(audio, rate if rate is not None else (RATE if isinstance(audio, np.ndarray) else None))
    duration = len(x) / RATE
    pcm = _pcm(x)
    with _lock:
        d = _decoder("align")
        words = _words(d, transcript)
        try:
            d.set_align_text(" ".join(words))
            d.start_utt()
            d.process_raw(pcm, full_utt=True)
            d.end_utt()
            if d.hyp() is None:
                raise RuntimeError
            d.set_alignment()  # second pass: the word alignment gives the phone (and state) segmentation
            d.reinit_feat()
            d.start_utt()
            d.process_raw(pcm, full_utt=True)
            d.end_utt()
            alignment = d.get_alignment()
        except RuntimeError:
            raise AlignmentFailed(f"{where}: PocketSphinx could not align the transcript to the audio (expected "
                                 f"speech of these {len(words)} words: {' '.join(words[:8])}"
                                 f"{' ...' if len(words) > 8 else ''})") from None
        at = _frame_time(d)
        segments = [(p.name, at(p.start), at(p.start + p.duration)) for p in alignment.phones()]
    phones = _phones(segments, duration)
    if not any(p.symbol != SILENCE for p in phones):
        raise FapstreamError(f"{where}: PocketSphinx aligned no phones (expected speech)")
    return phones


def recognise_phones(audio, *, rate: int | None = None) -> tuple[Phone, ...]:
    """Phone timings (ARPAbet, SIL for silence) recognised from ``audio`` alone with PocketSphinx's phone LM."""
    x, where = _as_samples(audio, rate if rate is not None else (RATE if isinstance(audio, np.ndarray) else None))
    duration = len(x) / RATE
    pcm = _pcm(x)
    with _lock:
        d = _decoder("allphone")
        try:
            d.start_utt()
            d.process_raw(pcm, full_utt=True)
            d.end_utt()
            at = _frame_time(d)
            segments = [(s.word, at(s.start_frame), at(s.end_frame + 1)) for s in d.seg() or ()]  # end_frame inclusive
        except RuntimeError as e:
            raise FapstreamError(f"{where}: PocketSphinx phone recognition failed ({e})") from None
    phones = _phones(segments, duration)
    if not any(p.symbol != SILENCE for p in phones):
        raise FapstreamError(f"{where}: no speech recognised (expected spoken English)")
    return phones
