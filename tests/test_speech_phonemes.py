"""Speech to FAP: the viseme table and phoneme mappings, the coarticulation model, the stream builder, and lips
that close on the built-in head."""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from fapstream.mpeg4 import read_fap
from fapstream.mpeg4.faps import VISEME_PHONEMES, fap
from fapstream.speech import coarticulation as co
from fapstream.speech import phonemes
from fapstream.speech.phonemes import ARPABET, ESPEAK, viseme
from fapstream.speech.stream import frame_count, phones_to_frames, write_phones_fap
from fapstream.speech.timing import Phone

FPS = 25.0
COLS = np.array(co.FAP_NUMBERS) - 1  # the low-level FAPs the model writes, as 0-based frame columns
# of those, the ones a bilabial holds (its closure), as indices into FAP_NUMBERS
HELD = [k for k, par in enumerate(co.FAP_PARAM) if co.PARAM_NAMES[par] in co.BILABIAL]
JAW, T_MID, B_MID, T_MID_O, B_MID_O = 2, 3, 4, 50, 51  # 0-based columns of FAPs 3, 4, 5, 51, 52


def timed(symbols_durations, start=0.3, alphabet="espeak") -> list[Phone]:
    """Phones back to back from ``start``: [(symbol, seconds), ...]."""
    out, t = [], start
    for s, d in symbols_durations:
        out.append(Phone(s, t, t + d, alphabet))
        t += d
    return out


def word(symbols: str, consonant=0.09, vowel=0.16) -> list[tuple[str, float]]:
    """(symbol, duration) for space-separated espeak symbols at a normal rate (vowels longer)."""
    return [(s, vowel if viseme(s) >= 10 else consonant) for s in symbols.split()]


def values(frames) -> np.ndarray:
    """(n, 68) FAP values of frames."""
    return np.array([f.values for f in frames])


# -- the table and the mappings ------------------------------------------------------------------------------


def test_the_table_is_the_standards_fifteen_visemes():
    assert len(phonemes.VISEME_TABLE) == phonemes.N_VISEMES == 15
    expected = ["", "p b m", "f v", "T D", "t d", "k g", "tS dZ S", "s z", "n l", "r", "A:", "e", "I", "Q", "U"]
    assert [phonemes.VISEME_TABLE[i][1] for i in range(15)] == expected == list(VISEME_PHONEMES)
    assert phonemes.VISEME_TABLE[0][0] == "sil"
    assert phonemes.VISEME_TABLE[1][0] == "PP"


# the standard's SAMPA phonemes of each row in both alphabets (espeak writes SAMPA Q, the lot vowel, as 0)
STANDARD_ROWS = {
    1: ("p b m", "P B M"), 2: ("f v", "F V"), 3: ("T D", "TH DH"), 4: ("t d", "T D"), 5: ("k g", "K G"),
    6: ("tS dZ S", "CH JH SH"), 7: ("s z", "S Z"), 8: ("n l", "N L"), 9: ("r", "R"), 10: ("A:", "AA"),
    11: ("e", "EH"), 12: ("I", "IH"), 13: ("0", "AO"), 14: ("U", "UH"),
}


@pytest.mark.parametrize("row", sorted(STANDARD_ROWS))
def test_each_rows_own_phonemes_map_to_it(row):
    esp, arpa = STANDARD_ROWS[row]
    assert {viseme(s, "espeak") for s in esp.split()} == {row}
    assert {viseme(s, "arpabet") for s in arpa.split()} == {row}


def test_every_mapped_phoneme_resolves_with_and_without_stress_marks():
    for alphabet, table in (("espeak", ESPEAK), ("arpabet", ARPABET)):
        assert set(table.values()) == set(range(15)), f"{alphabet} reaches every viseme"
        for sym, vis in table.items():
            assert viseme(sym, alphabet) == vis
            marked = ["'" + sym, "," + sym, "%" + sym] if alphabet == "espeak" else [sym + "0", sym + "1", sym + "2",
                                                                                     sym.lower()]
            if not phonemes.is_silence(sym, alphabet):
                assert all(viseme(m, alphabet) == vis for m in marked), sym


def test_arpabet_has_every_cmu_phone_and_silences():
    cmu = ("AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW V W Y Z "
           "ZH").split()
    for p in cmu:
        assert 0 <= viseme(p, "arpabet") <= 14
    for s in ("SIL", "SP", "sil", "sp"):
        assert viseme(s, "arpabet") == 0
        assert phonemes.is_silence(s, "arpabet")


def test_espeak_silences_and_documented_choices():
    for s in ("_", "_:", "_!", "_|", "||"):
        assert viseme(s) == 0
        assert phonemes.is_silence(s)
    assert viseme("h") == 0
    assert phonemes.is_transparent("h")
    assert phonemes.is_transparent("HH", "arpabet")
    assert viseme("w") == 14
    assert viseme("j") == 12
    assert viseme("@") == 11
    assert viseme("N") == 5
    assert viseme("aI") == 10
    assert phonemes.glide("aI") == 12
    assert viseme("oU") == 13
    assert phonemes.glide("oU") == 14
    assert viseme("OY", "arpabet") == 13
    assert phonemes.glide("OY", "arpabet") == 12
    assert viseme("'A:") == viseme("A:") == 10
    assert viseme("e:") == 11
    assert phonemes.is_reduced("@")
    assert phonemes.is_reduced("AH0", "arpabet")
    assert not phonemes.is_reduced("'A:")


@pytest.mark.parametrize("symbol, alphabet", [("\u00a7xyz", "espeak"), ("(en)", "espeak"), ("QQ", "arpabet"),
                                              ("", "espeak"), (":", "espeak"), ("'", "espeak"), ("AX", "arpabet"),
                                              ("#@", "espeak")])
def test_unknown_symbols_raise_naming_the_symbol(symbol, alphabet):
    # espeak-ng symbols outside the table map by articulation class (x... is velar); "\u00a7" starts no phoneme
    with pytest.raises(ValueError, match=repr(symbol).replace("'", ".")):
        viseme(symbol, alphabet)


def test_unknown_alphabet_raises():
    with pytest.raises(ValueError, match="alphabet"):
        viseme("p", "ipa")


def _espeak_loader():
    try:
        import espeakng_loader
    except ImportError:
        pytest.skip("espeakng_loader (the optional speech extra) is not installed")
    return espeakng_loader


# phoneme codes of espeak-ng's base table that are controls, not phones: none, control, lengthen ':',
# default tone, syllabic '-', virtual #@ #a ...
_CONTROL_MNEMONICS = {"", "_\x01", "1", ":", "-", "#@", "#a", "#e", "#i", "#o", "#u"}
_STRESS_TYPE, _VIRTUAL_TYPE = 1, 9


def _english_phonemes(phontab: bytes) -> set[str]:
    """Mnemonics of every phoneme of espeak-ng's English tables (``en`` and every table inheriting from it, with
    what they inherit), from its compiled ``phontab``: a count, then per table (count, includes, 2 pad bytes,
    32-byte name, 16-byte PHONEME_TAB records: mnemonic (4 chars), flags, program, code, type, ...)."""
    n, p, tables = phontab[0], 4, []
    for _ in range(n):
        count, includes = phontab[p], phontab[p + 1]
        name = phontab[p + 4:p + 36].split(b"\0")[0].decode()
        p += 36
        rows = []
        for _ in range(count):
            mnemonic, _flags, _prog, code, kind = struct.unpack_from("<IIHBB", phontab, p)
            rows.append((code, mnemonic.to_bytes(4, "little").split(b"\0")[0].decode("latin-1"), kind))
            p += 16
        tables.append((name, includes, rows))
    names = [t[0] for t in tables]
    out = set()
    for i, (name, _, _) in enumerate(tables):
        if name != "en" and not name.startswith("en-"):
            continue
        chain, j = [], i
        while True:  # includes = 1 + the index of the table a table inherits from (0: none)
            chain.append(j)
            inc = tables[j][1]
            if inc == 0 or inc - 1 == j:
                break
            j = inc - 1
        merged = {}
        for j in reversed(chain):
            for code, sym, kind in tables[j][2]:
                if sym:
                    merged[code] = (sym, kind)
        out |= {s for s, kind in merged.values()
                if kind not in (_STRESS_TYPE, _VIRTUAL_TYPE) and s not in _CONTROL_MNEMONICS}
    assert "en" in names
    assert "en-us" in names
    return out


def test_every_english_phoneme_of_espeak_ng_maps():
    loader = _espeak_loader()
    with open(os.path.join(loader.get_data_path(), "phontab"), "rb") as fh:
        english = _english_phonemes(fh.read())
    assert {"p", "A:", "oU", "aI", "t#", "@L", "3:", "_:"} <= english
    assert len(english) > 120
    missing = sorted(s for s in english if s not in ESPEAK)
    assert not missing, f"espeak-ng English phonemes without a viseme: {missing}"


_ESPEAK_SCRIPT = r"""
import ctypes, json, sys, espeakng_loader as e
lib = ctypes.CDLL(e.get_library_path())
assert lib.espeak_Initialize(2, 0, e.get_data_path().encode(), 0) > 0  # AUDIO_OUTPUT_SYNCHRONOUS
lib.espeak_TextToPhonemes.restype = ctypes.c_char_p
lib.espeak_TextToPhonemes.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_int, ctypes.c_int]
out = {}
for voice in sys.argv[1:]:
    assert lib.espeak_SetVoiceByName(voice.encode()) == 0, voice
    toks = []
    for text in %r:
        buf = ctypes.create_string_buffer(text.encode())
        p = ctypes.c_void_p(ctypes.addressof(buf))
        while p.value:  # mnemonics (mode 0), '+' between phonemes (bits 8-23: the separator)
            toks += lib.espeak_TextToPhonemes(ctypes.byref(p), 1, ord('+') << 8).decode().replace(' ', '+').split('+')
    out[voice] = [t for t in toks if t]
print(json.dumps(out))
"""
_SENTENCES = [
    "Hello world, papa mama fifi sushi.", "The quick brown fox jumps over the lazy dog.",
    "She sells sea shells; judge church thing this year.", "Butter, bottle, water, little, button, measure, vision.",
    "How now brown cow, I boy oil, fire hour, cure poor, here there, start north force thought.",
    "Father car cat bath dance cot caught about comma letter happy bird nurse goose foot strut.",
]


def test_espeak_ng_output_for_english_sentences_maps():
    _espeak_loader()
    voices = ["en", "en-us", "en-gb-x-rp", "en-gb-scotland"]
    run = subprocess.run([sys.executable, "-c", _ESPEAK_SCRIPT % (_SENTENCES,), *voices], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    tokens = json.loads(run.stdout)
    for voice in voices:
        assert len(tokens[voice]) > 150
        bad = sorted({t for t in tokens[voice] if _resolves(t) is None})
        assert not bad, f"{voice}: {bad}"
    assert {"h", "@", "l", "'oU"} <= set(tokens["en-us"])


def _resolves(symbol):
    try:
        return viseme(symbol)
    except ValueError:
        return None


# -- the coarticulation model ----------------------------------------------------------------------------------


def test_targets_follow_the_fap_table():
    assert co.FAP_NUMBERS == tuple(sorted(co.FAP_NUMBERS))
    assert 3 in co.FAP_NUMBERS
    assert 52 in co.FAP_NUMBERS
    for _name, faps in co.PARAMETERS:
        for n in faps:  # every FAP a parameter drives is a linear FAP of group 2 (jaw, lips) or 8 (outer lips)
            assert fap(n).kind == "linear"
            assert fap(n).group in (2, 8)
    a, u, i, pp = (co.TARGETS[v] for v in (10, 14, 12, 1))
    col = co.PARAM_INDEX
    assert a[col["open_jaw"]] > 0, "open_jaw: + is down (the jaw opens)"
    assert a[col["raise_b_midlip"]] < 0, "raise_b_*: + is up, the lower lip drops"
    assert a[col["raise_b_midlip_o"]] < 0, "raise_b_*: + is up, the lower lip drops"
    assert u[col["stretch_cornerlip"]] < 0 < i[col["stretch_cornerlip"]], "stretch: + outward; U rounds, I spreads"
    assert u[col["push_t_lip"]] > 0, "push: + forward; U protrudes"
    assert u[col["push_b_lip"]] > 0, "push: + forward; U protrudes"
    # p b m: jaw closed, each lip moves toward the other (upper lip down, lower lip up)
    assert pp[col["open_jaw"]] == 0
    assert pp[col["lower_t_midlip"]] > 0
    assert pp[col["raise_b_midlip"]] > 0
    assert not co.TARGETS[0].any()


def _fast_and_normal():
    fast = [(s, 0.06) for s in "p A: p A: m A: m A:".split()]
    normal = word("p A: p @") + [("_", 0.3)] + word("m A: m @")
    return {"fast": fast, "normal": normal}


@pytest.mark.parametrize("rate", ["fast", "normal"])
@pytest.mark.parametrize("intensity", [1.0, 2.0])
def test_bilabials_close_the_lips_at_their_nearest_frame(rate, intensity):
    ph = timed(_fast_and_normal()[rate])
    v = values(phones_to_frames(ph, FPS, intensity=intensity))
    closure = co.TARGETS[1] * intensity  # the press scales too
    open_a = co.TARGETS[10] * intensity
    for p in ph:
        if viseme(p.symbol) != 1:
            continue
        i = int(round(0.5 * (p.start + p.end) * FPS))
        row = v[i, COLS][HELD]
        target = closure[list(co.FAP_PARAM)][HELD]
        # every closure FAP within 6 % of the open vowel's excursion of its closure target
        tol = 0.06 * np.abs(open_a[list(co.FAP_PARAM)][HELD] - target) + 3
        assert np.all(np.abs(row - target) <= tol), (p, dict(zip(np.array(co.FAP_NUMBERS)[HELD], row, strict=True)))
        assert v[i, JAW] <= 0.06 * open_a[0] + 3
        # the lips meet: the upper lip has come down at least as far as the lower lip has dropped
        assert v[i, T_MID] + v[i, B_MID] >= -5
        assert v[i, T_MID_O] + v[i, B_MID_O] >= -5


@pytest.mark.parametrize("rate", ["fast", "normal"])
def test_vowels_between_bilabials_still_open(rate):
    ph = timed(_fast_and_normal()[rate])
    v = values(phones_to_frames(ph, FPS))
    for p in ph:
        if p.symbol == "A:":
            i = int(round(0.5 * (p.start + p.end) * FPS))
            assert v[i, JAW] >= (0.45 if rate == "fast" else 0.85) * co.TARGETS[10][0]


def _mixed(d: float) -> list[Phone]:
    syms = "h @ l oU w 3: l d _ p A: p @ m A: m @ f I f i s u: S i b aI t S E k aU".split()
    return timed([(s, d) for s in syms], start=0.0)


@pytest.mark.parametrize("d", [0.06, 0.12])
def test_no_jump_between_frames(d):
    """Fast speech at 25 fps: every opening or closing spans at least two frames (no step over 70 % of a FAP's
    range), and every segment's shape shows (the values are not held flat)."""
    v = values(phones_to_frames(_mixed(d), FPS))[:, COLS]
    targets = np.array([co.TARGETS[k][list(co.FAP_PARAM)] for k in range(15)])
    span = targets.max(axis=0) - targets.min(axis=0)  # (F,) each FAP's range over the visemes
    steps = np.abs(np.diff(v, axis=0)).max(axis=0)
    assert np.all(steps <= 0.7 * span), dict(zip(co.FAP_NUMBERS, steps / span, strict=True))
    assert np.ptp(v[:, co.FAP_NUMBERS.index(3)]) > 200  # it does move


def test_values_are_continuous_in_time():
    """A finer time step shrinks every step in proportion: no discontinuity anywhere (Lipschitz, ~20 FAPU/ms)."""
    ph = _mixed(0.06)
    end = ph[-1].end + 0.3
    coarse = co.articulate(ph, np.arange(0.0, end, 1e-3)).params
    fine = co.articulate(ph, np.arange(0.0, end, 1e-4)).params
    step_c = np.abs(np.diff(coarse, axis=0)).max()
    step_f = np.abs(np.diff(fine, axis=0)).max()
    assert step_c < 30, (step_c, step_f)
    assert step_f < 0.15 * step_c, (step_c, step_f)


def test_long_silence_is_exact_rest_and_eased_into_and_out_of():
    ph = timed(word("p A: m A:") + [("_", 1.5)] + word("m A: p A:"))
    frames = phones_to_frames(ph, FPS)
    v = values(frames)[:, COLS]
    sil = next(p for p in ph if p.symbol == "_")
    mid = int(round(0.5 * (sil.start + sil.end) * FPS))
    assert not v[mid - 3:mid + 4].any(), "the middle of a long silence is exactly neutral"
    jaw = v[:, 0]
    i0, i1 = int(math.ceil(sil.start * FPS)), int(sil.end * FPS)
    # out of the last vowel: down to rest over several frames, each step a fraction of the way
    out = jaw[i0 - 1:mid]
    assert np.all(np.diff(out) <= 0)
    assert out[0] > 300
    assert np.abs(np.diff(out)).max() < 0.5 * out[0]
    assert np.count_nonzero(out > 5) >= 3
    # and back in before the next word: the mouth is still shut at the next /m/ (it is a bilabial), opens after
    back = jaw[mid:i1 + 1]
    assert np.all(np.diff(back) >= 0)
    assert back[-1] < 60


def test_silence_symbols_of_both_alphabets_rest_the_face():
    for sil, alphabet in (("_:", "espeak"), ("SIL", "arpabet"), ("sil", "arpabet"), ("SP", "arpabet")):
        a = "A:" if alphabet == "espeak" else "AA"
        ph = timed([(a, 0.2), (sil, 1.2), (a, 0.2)], alphabet=alphabet)
        v = values(phones_to_frames(ph, FPS))[:, COLS]
        assert not v[int(0.5 * (ph[1].start + ph[1].end) * FPS)].any()
        assert v[int(ph[0].start * FPS + 2), 0] > 300


def test_intensity_scales_the_targets():
    ph = timed(word("m A: s u: f I"))
    t = np.arange(0, 2.0, 0.01)
    one = co.articulate(ph, t, 1.0).params
    np.testing.assert_allclose(co.articulate(ph, t, 2.0).params, 2 * one, atol=1e-9)
    np.testing.assert_allclose(co.articulate(ph, t, 0.5).params, 0.5 * one, atol=1e-9)
    assert not values(phones_to_frames(ph, FPS, intensity=0.0)).any()
    louder = np.abs(values(phones_to_frames(ph, FPS, intensity=1.5))).max()
    assert louder > np.abs(values(phones_to_frames(ph, FPS))).max()
    for bad in (-0.1, 2.5, math.nan, "a", None, True):
        with pytest.raises(ValueError, match="intensity"):
            phones_to_frames(ph, FPS, intensity=bad)


def test_reduced_vowels_and_transparent_h():
    t = np.arange(0, 1.5, 0.01)
    full = co.articulate(timed([("_", 0.5), ("'A:", 0.3), ("_", 0.6)], start=0), t).params[:, 0].max()
    schwa = co.articulate(timed([("_", 0.5), ("@", 0.3), ("_", 0.6)], start=0), t).params[:, 0].max()
    assert schwa < 0.7 * co.TARGETS[11][0]
    assert full > 0.9 * co.TARGETS[10][0]
    # h before A: takes the vowel's shape (opening) rather than a shape of its own
    ph = timed([("h", 0.1), ("A:", 0.2)], start=0.5)
    a = co.articulate(ph, np.array([0.58]))
    assert a.params[0, 0] > 0.25 * co.TARGETS[10][0]


def test_diphthongs_glide_to_their_second_element():
    ph = timed([("aI", 0.4)], start=0.5)
    segs = co.segments(ph)
    assert [(s.viseme, s.kind) for s in segs if s.kind != "pause"] == [(10, "vowel"), (12, "glide")]
    frames = phones_to_frames(ph, FPS, visemes=True)
    sel = [f.viseme.select1 for f in frames[14:23]]  # the phone runs over frames 12.5-22.5
    assert sel[0] == 10
    assert sel[-1] == 12


# -- the stream -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fps, pad, last_end",
                         [(25.0, 0.3, 2.0), (30.0, 0.3, 1.234), (25.0, 0.0, 1.0), (12.5, 0.5, 0.9)])
def test_frame_count_and_numbering(fps, pad, last_end):
    ph = [Phone("p", 0.1, 0.2), Phone("A:", 0.2, last_end)]
    frames = phones_to_frames(ph, fps, end_pad=pad)
    assert len(frames) == frame_count(ph, fps, pad) == math.ceil(round((last_end + pad) * fps, 9))
    assert [f.number for f in frames] == list(range(len(frames)))


def test_frames_line_up_with_audio_time_and_are_neutral_at_both_ends():
    ph = timed([("_", 0.6), ("A:", 0.2), ("_", 0.6), ("p", 0.1), ("A:", 0.2)], start=0.0)
    frames = phones_to_frames(ph, FPS)
    v = values(frames)[:, COLS]
    assert not v[0].any()
    assert not v[-1].any()
    # frame i is audio time i / fps: the first vowel's widest frame is at its centre (0.7 s = frame 17.5)
    first = v[:30, 0]
    assert int(np.argmax(first)) in (17, 18)
    # speech from audio time 0 still starts from rest and eases in over start_pad
    early = values(phones_to_frames(timed([("A:", 0.3)], start=0.0), FPS, start_pad=0.2))[:, 2]
    assert early[0] == 0
    assert 0 < early[2] < early[4]
    assert early[6] > 300


def test_every_frame_sends_the_same_fap_set():
    for visemes in (True, False):
        for f in phones_to_frames(timed(word("m A: m A:")), FPS, visemes=visemes):
            assert (f.viseme is not None) == visemes
            assert f.expression is None
            assert f.mask[0] == visemes
            assert sorted(np.flatnonzero(f.mask[2:]) + 3) == list(co.FAP_NUMBERS)
            assert not f.mask[1]
        assert np.all(f.values == np.round(f.values))


def test_fap1_visemes():
    ph = timed(word("p A: p A:") + [("_", 1.2)] + word("s u:"))
    frames = phones_to_frames(ph, FPS, visemes=True)
    assert all(f.mask[0] and f.viseme is not None for f in frames)
    assert frames[0].viseme.select1 == 0
    assert frames[-1].viseme.select1 == 0
    for p in ph:
        i = int(round(0.5 * (p.start + p.end) * FPS))
        vis = frames[i].viseme
        if p.symbol == "p":
            assert vis.select1 == 1
            assert vis.blend >= 60
        elif p.symbol == "A:":
            assert vis.select1 == 10
        elif p.symbol == "u:":
            assert vis.select1 == 14
        elif p.symbol == "_":
            assert (vis.select1, vis.select2, vis.blend) == (0, 0, 63)
    # the low-level FAPs do not depend on whether FAP 1 is sent
    np.testing.assert_array_equal(values(frames)[:, 2:], values(phones_to_frames(ph, FPS))[:, 2:])


def test_bad_arguments():
    ph = timed(word("p A:"))
    with pytest.raises(ValueError, match="fps"):
        phones_to_frames(ph, 0.0)
    with pytest.raises(ValueError, match="end_pad"):
        phones_to_frames(ph, FPS, end_pad=-1)
    with pytest.raises(ValueError, match="start_pad"):
        phones_to_frames(ph, FPS, start_pad=math.inf)
    with pytest.raises(ValueError, match="'\u00a7q'"):  # qq would map by class now (uvular): no phoneme starts so
        phones_to_frames([Phone("\u00a7q", 0.0, 0.1)], FPS)
    with pytest.raises(ValueError, match="Phone"):
        phones_to_frames([("p", 0.0, 0.1)], FPS)
    assert len(phones_to_frames([], FPS)) == frame_count([], FPS) >= 1


def test_deterministic():
    ph = _mixed(0.08)
    a, b = phones_to_frames(ph, FPS, visemes=True), phones_to_frames(ph, FPS, visemes=True)
    assert all(np.array_equal(x.values, y.values) and x.viseme == y.viseme for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("visemes", [False, True])
def test_round_trip_through_the_fap_file(tmp_path, visemes):
    ph = timed(word("h @ l oU") + [("_", 0.2)] + word("w 3: l d"))
    path = tmp_path / "hello.fap"
    n = write_phones_fap(path, ph, FPS, visemes=visemes, name="hello world")
    frames = phones_to_frames(ph, FPS, visemes=visemes)
    back = read_fap(path, strict=True)
    assert n == len(frames) == len(back.frames) == back.header.nframes
    assert back.warnings == []
    assert back.fps == FPS
    assert back.header.name == "hello world"
    for a, b in zip(frames, back.frames, strict=True):
        assert a.number == b.number
        assert np.array_equal(a.mask, b.mask)
        assert np.array_equal(a.values, b.values)
        assert a.viseme == b.viseme
    assert [p.name for p in tmp_path.iterdir()] == ["hello.fap"]  # written atomically: no temporary left


def test_arpabet_phones_close_the_lips_too():
    ph = timed([("P", 0.09), ("AA1", 0.16), ("P", 0.09), ("AH0", 0.16)], alphabet="arpabet")
    v = values(phones_to_frames(ph, FPS))
    for p in ph:
        if p.symbol == "P":
            i = int(round(0.5 * (p.start + p.end) * FPS))
            assert v[i, JAW] <= 20
            assert v[i, T_MID] + v[i, B_MID] >= -5


# -- on the built-in head ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def head_bank():
    from fapstream.bank.sources import load_bank

    return load_bank("default")


def _lip_gaps(bank, npz) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(frames,) outer lip gap 8.1 - 8.2 and inner 2.2 - 2.3 (vertical, model units), and their neutral values."""
    pos = np.load(npz)["positions"].astype(np.float64)  # (frames, V, 3)
    v = {k: bank.fp_vertex[bank.fp_ids.index(k)] for k in ("8.1", "8.2", "2.2", "2.3")}
    outer = pos[:, v["8.1"], 1] - pos[:, v["8.2"], 1]
    inner = pos[:, v["2.2"], 1] - pos[:, v["2.3"], 1]
    n = bank.neutral
    return outer, inner, float(n[v["8.1"], 1] - n[v["8.2"], 1]), float(n[v["2.2"], 1] - n[v["2.3"], 1])


@pytest.mark.parametrize("rate", [1.0, 0.6])
def test_lips_visibly_close_on_the_built_in_head(tmp_path, head_bank, rate):
    """"papa mama" played through the player: at every bilabial the lips are back at (or pressed a little past)
    their closed rest gap, at every vowel clearly open."""
    from fapstream.pipeline.play import PlayOptions, play

    spec = word("p A: p @") + [("_", 0.25)] + word("m A: m @")
    ph = timed([(s, d * rate) for s, d in spec])
    fap_path, npz = tmp_path / "papa_mama.fap", tmp_path / "papa_mama.npz"
    write_phones_fap(fap_path, ph, FPS)
    play(str(fap_path), None, PlayOptions(video=False, export_meshes=str(npz)))
    outer, inner, rest_outer, rest_inner = _lip_gaps(head_bank, npz)
    mns = head_bank.fapu.MNS0  # model units: the mouth-nose separation
    assert abs(outer[0] - rest_outer) < 1e-4
    assert abs(outer[-1] - rest_outer) < 1e-4
    for p in ph:
        i = int(round(0.5 * (p.start + p.end) * FPS))
        if viseme(p.symbol) == 1:
            # closed: the inner lips touch (as at rest), the outer contour is at its rest gap or pressed a little
            assert inner[i] <= rest_inner + 0.01 * mns, (p, inner[i])
            assert rest_outer - 0.12 * mns <= outer[i] <= rest_outer + 0.01 * mns, (p, outer[i], rest_outer)
        elif p.symbol == "A:":
            assert outer[i] >= rest_outer + (0.3 if rate < 1 else 0.6) * mns, (p, outer[i])
            assert inner[i] >= (0.2 if rate < 1 else 0.5) * mns
