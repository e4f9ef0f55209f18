"""Hostile and careless input to say, lipsync and eval (issue 22, classes 1, 3, 4, 5 and 7): every espeak-ng
voice speaks or is refused with one line, every phoneme of every installed phoneme table maps to a viseme, no
output overwrites an input or another output, and eval's sizes are bounded up front. What could allocate or
run away runs in a child under the memory and CPU limits of ``tests/limits.py``."""

from __future__ import annotations

import json
import os
import struct
import zipfile

import limits
import numpy as np
import pytest

from fapstream.cli import INTERNAL_ERROR
from fapstream.solvers import evaluate as ev
from fapstream.speech import phonemes

BOB = "Bob my mum bought maple bread by the beach."


def one_line_error(r, *expect):
    """Exit 2 and one line naming each of ``expect``."""
    lines = [ln for ln in r.err.strip().splitlines() if ln]
    assert r.code == 2, r.err
    assert len(lines) == 1, r.err
    assert lines[0].startswith("fapplay: error: "), r.err
    for word in expect:
        assert word in lines[0], r.err


# -- phonemes: every entry of every phoneme table espeak-ng ships ------------------------------------------------
def _phontab():
    """(table, mnemonic, type) of every phoneme in the installed phontab (the layout of espeak-ng's synthdata.c)."""
    loader = pytest.importorskip("espeakng_loader")
    with open(os.path.join(loader.get_data_path(), "phontab"), "rb") as f:
        data = f.read()
    pos, out = 4, []
    for _ in range(data[0]):
        count, pos = data[pos], pos + 4
        name, pos = data[pos:pos + 32].split(b"\0")[0].decode(), pos + 32
        for _ in range(count):
            mnemonic, _, _, code, kind = struct.unpack_from("<IIHBB", data, pos)
            pos += 16
            symbol = mnemonic.to_bytes(4, "little").rstrip(b"\0").decode("utf-8", "replace")
            out.append((name, symbol, kind, code))
    return out


# phoneme types that sound (pause, vowel, liquid, stops, fricatives, nasal); stress (1), virtual (9) do not
_SOUNDING = {0, 2, 3, 4, 5, 6, 7, 8}


def test_every_phoneme_of_every_installed_table_maps_to_a_viseme():
    entries = _phontab()
    assert len({t for t, *_ in entries}) > 100  # every language, not only English
    missing = []
    for table, symbol, kind, code in entries:
        # the base table's first entries are the fixed control codes (stress, pause kinds, lengthen, switch,
        # the virtual vowel types #@ #a ...; phoneme.h's phonCONTROL..phonVOWELTYPES)
        if not symbol or kind not in _SOUNDING or (table == "base" and code < 34):
            continue
        if phonemes.is_control(symbol):
            missing.append((table, symbol))
            continue
        assert 0 <= phonemes.viseme(symbol) < phonemes.N_VISEMES
    assert not missing, missing


@pytest.mark.parametrize("symbol, vis", [
    ("y", 14), ("Y", 13), ("W", 13), ("E~", 11), ("a~", 10), ("tS;h", 6), ("ts", 7), ("dz;", 7), ("s.", 7),
    ("t.", 4), ("d;", 4), ("m;", 1), ("n_", 8), ("ng", 5), ("R^", 9), ("?e", 11), ("H", 0), ("i.", 12),
    ("iou", 12), ("@r", 11), ("u-:", 14), ("sx", 6), ("x2", 5), ("k#", 5), ("ph", 1),
])
def test_other_voices_phonemes_map_by_articulation_class(symbol, vis):
    assert phonemes.viseme(symbol) == vis


@pytest.mark.parametrize("symbol", ["(en)", "(vi-hue)", ":0", ":1", "~", "55", "214"])
def test_switches_tones_and_virtual_phonemes_are_control_not_phones(symbol):
    assert phonemes.is_control(symbol)
    with pytest.raises(ValueError, match="unknown espeak phoneme"):
        phonemes.viseme(symbol)


def test_silence_and_transparency_of_class_mapped_symbols():
    assert phonemes.is_silence("||") and phonemes.is_silence("!")
    assert phonemes.is_transparent("H") and phonemes.is_transparent("h#")
    assert not phonemes.is_silence("(en)") and not phonemes.is_transparent("(en)")


# -- voices ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("voice, text", [("fr", "bonjour"), ("cmn", "你好世界, hello"), ("vi", "xin chào"),
                                         ("en-gb", "hello"), ("zh", "你好")])
def test_non_english_voices_speak(tmp_path, fapplay, voice, text):
    pytest.importorskip("espeakng_loader")
    fap = tmp_path / "x.fap"
    r = fapplay("say", "--voice", voice, text, "--fap", fap, "-q")
    assert r.code == 0, r.err
    assert fap.stat().st_size > 0


@pytest.mark.slow
def test_every_installed_voice_speaks_or_is_refused_with_one_line(tmp_path, fapplay):
    espeak = pytest.importorskip("fapstream.speech.espeak")
    pytest.importorskip("espeakng_loader")
    voices = espeak.voices()
    assert len(voices) > 100
    spoke = 0
    for voice in voices:
        fap = tmp_path / "v.fap"
        r = fapplay("say", "--voice", voice, "1 2 3", "--fap", fap, "-q")
        assert r.code != INTERNAL_ERROR, (voice, r.err)
        if r.code == 2:
            one_line_error(r)
        else:
            assert r.code == 0 and fap.exists(), (voice, r.err)
            spoke += 1
            fap.unlink()
    assert spoke > len(voices) - 10


def test_a_voice_without_its_dictionary_is_refused_before_synthesis(fapplay, tmp_path):
    pytest.importorskip("espeakng_loader")
    espeak = pytest.importorskip("fapstream.speech.espeak")
    if "fo" not in espeak.voices():
        pytest.skip("no Faroese voice in this espeak-ng")
    r = fapplay("say", "--voice", "fo", "hei", "--fap", tmp_path / "x.fap")
    one_line_error(r, "'fo'", "dictionary")


# -- say / lipsync options ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("fps", ["0", "-1", "nan", "inf", "1e9"])
def test_fps_out_of_range_is_one_line(tmp_path, fapplay, fps):
    r = fapplay("say", "hi", "--fap", tmp_path / "x.fap", "--fps", fps)
    one_line_error(r, "--fps")
    assert not (tmp_path / "x.fap").exists()


@pytest.fixture(scope="module")
def bob_wav(tmp_path_factory):
    """The issue's sentence, which PocketSphinx cannot align when espeak-ng says it slowly (en-us, 120 wpm)."""
    espeak = pytest.importorskip("fapstream.speech.espeak")
    pytest.importorskip("espeakng_loader")
    speech = espeak.synthesize(BOB, voice="en-us", rate_wpm=120)
    path = tmp_path_factory.mktemp("bob") / "bob.wav"
    espeak.write_wav(path, speech.samples, speech.rate)
    return path


def test_empty_transcript_is_refused(fapplay, bob_wav, tmp_path):
    for text in ("", "   "):
        r = fapplay("lipsync", bob_wav, "--text", text, "--fap", tmp_path / "x.fap")
        one_line_error(r, "--text", "empty")


@pytest.mark.parametrize("ms", [0.5, 10, 60])
def test_a_very_short_recording_is_one_line(tmp_path, fapplay, ms):
    pytest.importorskip("pocketsphinx")
    from fapstream.speech.espeak import write_wav

    n = max(int(16000 * ms / 1000), 1)
    wav = tmp_path / "short.wav"
    write_wav(wav, (np.sin(np.arange(n) / 3) * 12000).astype(np.int16), 16000)
    for extra in ([], ["--text", "hello"]):
        r = fapplay("lipsync", wav, *extra, "--fap", tmp_path / "x.fap")
        one_line_error(r, "short.wav", "ms")


@pytest.mark.slow
def test_lipsync_falls_back_to_recognition_when_alignment_fails(fapplay, bob_wav, tmp_path):
    pytest.importorskip("pocketsphinx")
    from fapstream.speech.recognise import AlignmentFailed, align

    with pytest.raises(AlignmentFailed):
        align(bob_wav, BOB)  # the premise: this recording does not align
    fap = tmp_path / "bob.fap"
    r = fapplay("lipsync", bob_wav, "--text", BOB, "--fap", fap)
    assert r.code == 0, r.err
    assert "could not align" in r.err and "falling back to free phone recognition" in r.err
    assert fap.stat().st_size > 0


# -- no output over an input or another output -------------------------------------------------------------------
@pytest.mark.parametrize("args", [
    ["say", "hi", "-o", "x.fap", "--fap", "x.fap"],
    ["say", "hi", "--fap", "x.fap", "--wav", "x.fap"],
    ["say", "hi", "-o", "x.wav", "--wav", "x.wav"],
    ["say", "hi", "-o", "sub/../x.fap", "--fap", "x.fap"],
    ["say", "hi", "-o", "keep.gltf", "--wav", "keep.bin"],
    ["say", "hi", "--fap", "keep.yaml", "--config", "keep.yaml"],
    ["lipsync", "in.wav", "--fap", "in.wav"],
    ["lipsync", "in.wav", "-o", "in.wav"],
    ["lipsync", "in.wav", "-o", "x.fap", "--fap", "x.fap"],
    ["lipsync", "in.wav", "--fap", "link.fap"],
])
def test_speech_outputs_never_overwrite_an_input_or_each_other(tmp_path, fapplay, args):
    (tmp_path / "sub").mkdir()
    (tmp_path / "in.wav").write_bytes(b"RIFF-recording")
    (tmp_path / "keep.yaml").write_text("fps: 25\n")
    (tmp_path / "keep.bin").write_bytes(b"buffer")
    os.symlink(tmp_path / "in.wav", tmp_path / "link.fap")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    r = fapplay(*args, cwd=tmp_path)
    one_line_error(r)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before  # refused before any work: nothing written, nothing changed


def test_play_phones_refuses_a_stream_over_its_audio(tmp_path):
    from fapstream.errors import ConfigError
    from fapstream.pipeline.speech import play_phones
    from fapstream.speech.timing import Phone

    wav = tmp_path / "a.wav"
    wav.write_bytes(b"keep")
    with pytest.raises(ConfigError, match="audio"):
        play_phones([Phone("a", 0.0, 0.2)], wav, fap=wav)
    assert wav.read_bytes() == b"keep"


# -- eval --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, expect", [
    (["eval", "--frames", "0"], "--frames"),
    (["eval", "--frames", "-5"], "--frames"),
    (["eval", "--frames", "100000000"], "--frames"),
    (["eval", "--plot", "x.txt"], ".png"),
    (["eval", "--json", "same.png", "--plot", "same.png"], "plot"),
    (["eval", "--seed-check", ",".join(map(str, range(ev.MAX_SEEDS + 1)))], "seeds"),
    (["eval", "--seed-check", "1,-2"], "--seed-check"),
])
def test_eval_options_are_bounded_up_front(tmp_path, fapplay, args, expect):
    r = fapplay(*args, cwd=tmp_path)
    one_line_error(r, expect)
    assert list(tmp_path.iterdir()) == []


def _npz(path, name: str, array=None, header_shape=None):
    """An .npz with one member; ``header_shape``: a header claiming that shape over no data."""
    if header_shape is None:
        np.savez(path, **{name: array})
        return path
    with zipfile.ZipFile(path, "w") as zf, zf.open(name + ".npy", "w") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": header_shape})
    return path


@pytest.fixture(scope="module")
def default_V():
    from fapstream.bank.sources import load_bank

    return load_bank("default").V


@pytest.mark.parametrize("case, expect", [
    ("zero", "0 frames"), ("nan", "NaN"), ("inf", "NaN or infinite"), ("huge", "frames"), ("missing", "'positions'"),
    ("text", "not a readable .npz"), ("shape", "needs (frames"),
])
def test_bad_truth_archives_are_one_line_naming_file_and_member(tmp_path, fapplay, default_V, case, expect):
    path = tmp_path / "truth.npz"
    if case == "zero":
        _npz(path, "positions", np.zeros((0, default_V, 3)))
    elif case in ("nan", "inf"):
        a = np.zeros((4, default_V, 3))
        a[2, 7, 1] = np.nan if case == "nan" else np.inf
        _npz(path, "positions", a)
    elif case == "huge":
        _npz(path, "positions", header_shape=(10 ** 7, default_V, 3))
    elif case == "missing":
        _npz(path, "meshes", np.zeros((2, default_V, 3)))
    elif case == "text":
        path.write_text("not a zip")
    else:
        _npz(path, "positions", np.zeros((2, 5, 3)))
    r = fapplay("eval", "--truth", path)
    one_line_error(r, "truth.npz", expect)
    if case not in ("missing", "text"):
        assert "'positions'" in r.err
    if case == "nan":
        assert "frame 2" in r.err


def test_a_truth_archive_claiming_gigabytes_is_refused_within_limits(tmp_path, default_V):
    path = _npz(tmp_path / "big.npz", "positions", header_shape=(1500, default_V, 3))  # 1500 x V x 3 x 8 > 512 MiB
    proc = limits.run_limited("""
        import sys
        from fapstream.cli import main
        sys.exit(main(["eval", "--truth", sys.argv[1]]))
        """, str(path), cpu_seconds=30)
    assert proc.returncode == 2, proc.stderr
    assert "MiB" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_seed_check_reports_progress_and_keeps_its_bounds(monkeypatch):
    from toyface import toy_rig

    from fapstream.bank.bank import build_bank

    rig = toy_rig()
    rb, kb = build_bank(rig, "rig"), build_bank(rig, "default")
    monkeypatch.setattr(ev, "rig_banks", lambda spec: (rig, rb, kb))
    fake = [ev.Row(name, 0.1, 0.1, 0.1, 0.1, {"jitter": 1.0}) for name in ("ga", ev.OLD_DEFAULT)]
    monkeypatch.setattr(ev, "sequence_eval", lambda *a, **k: fake)
    calls = []
    data, _ = ev.seed_check(["toy"], [0, 1], frames=6, progress=lambda *a: calls.append(a))
    assert calls[-1] == ("seeds", 2 * 3 * 6, 2 * 3 * 6)
    assert [c[1] for c in calls] == sorted(c[1] for c in calls) and len(calls) == 6
    json.dumps(data)
    with pytest.raises(Exception, match="seeds"):
        ev.seed_check(["toy"], list(range(ev.MAX_SEEDS + 1)))
    with pytest.raises(Exception, match="frames"):
        ev.run_evaluation(["toy"], frames=0)
