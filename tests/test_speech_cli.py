"""fapplay say and fapplay lipsync end to end: an MP4 whose sound and pictures last as long as each other, lips
that close at the bilabials of the synthesised speech, a lip-synced recording, and the live hand-off."""

import asyncio
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("espeakng_loader")
pytest.importorskip("pocketsphinx")

from fapstream.bank.sources import load_bank  # noqa: E402
from fapstream.mpeg4 import read_fap  # noqa: E402
from fapstream.pipeline.options import PlayOptions  # noqa: E402
from fapstream.pipeline.play import play  # noqa: E402
from fapstream.speech.phonemes import viseme  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _durations(mp4: Path, size=(640, 480)) -> tuple[float, float]:
    """(video seconds, audio seconds) of an MP4, by decoding both streams with imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg

    ff = imageio_ffmpeg.get_ffmpeg_exe()
    frames = subprocess.run([ff, "-i", str(mp4), "-map", "0:v", "-f", "rawvideo", "-pix_fmt", "gray", "-"],
                            capture_output=True).stdout
    audio = subprocess.run([ff, "-i", str(mp4), "-map", "0:a", "-f", "s16le", "-ac", "1", "-ar", "16000", "-"],
                           capture_output=True).stdout
    return len(frames) / (size[0] * size[1]) / 25.0, len(audio) / 2 / 16000.0


def _lip_gap(bank, npz) -> np.ndarray:
    """(F,) inner-lip gap (FP 2.2 above 2.3) of every exported frame, model units."""
    fp = dict(zip(bank.fp_ids, bank.fp_vertex, strict=True))
    with np.load(npz) as z:
        pos = z["positions"]
    return pos[:, fp["2.2"], 1] - pos[:, fp["2.3"], 1]


@pytest.mark.slow
def test_say_makes_an_mp4_with_sound_and_moving_closing_lips(tmp_path, fapplay):
    out, fap, wav = tmp_path / "hello.mp4", tmp_path / "hello.fap", tmp_path / "hello.wav"
    r = fapplay("say", "Hello, I am a talking face.", "-o", out, "--fap", fap, "--wav", wav, "-q")
    assert r.code == 0, r.err
    video_s, audio_s = _durations(out)
    assert video_s > 1.0, (video_s, audio_s)
    assert abs(video_s - audio_s) <= 0.05, (video_s, audio_s)
    stream = read_fap(fap)
    assert stream.frames[0].viseme is not None  # FAP 1 and the lip FAPs, as the issue asks
    npz = tmp_path / "hello.npz"
    play(fap, None, PlayOptions(video=False, export_meshes=str(npz)))
    bank = load_bank("default")
    gap = _lip_gap(bank, npz)
    rest = float(gap[0])
    mns = bank.fapu.MNS0
    assert gap.max() > rest + 0.3 * mns  # visibly open on the vowels
    from fapstream.speech.espeak import synthesize

    phones = synthesize("Hello, I am a talking face.").phones
    closing = [p for p in phones if viseme(p.symbol) == 1]  # the m of "am"
    assert closing
    for p in closing:
        i = int(round(0.5 * (p.start + p.end) * 25))
        assert gap[i] <= rest + 0.02 * mns, (p, gap[i], rest)


@pytest.mark.slow
def test_lipsync_with_a_transcript_and_without(tmp_path, fapplay):
    from fapstream.speech.espeak import synthesize, write_wav

    speech = synthesize("My mother made a pumpkin pie.")
    wav = tmp_path / "rec.wav"
    write_wav(wav, speech.samples, speech.rate)
    out = tmp_path / "aligned.fap"
    r = fapplay("lipsync", wav, "--text", "My mother made a pumpkin pie.", "-o", out, "-q")
    assert r.code == 0, r.err
    aligned = read_fap(out)
    assert abs(len(aligned.frames) / 25.0 - speech.duration) < 0.5
    r = fapplay("lipsync", wav, "-o", tmp_path / "free.fap", "-q")
    assert r.code == 0, r.err
    mp4 = tmp_path / "aligned.mp4"
    r = fapplay("lipsync", wav, "--text", "My mother made a pumpkin pie.", "-o", mp4, "--size", "160x128", "-q")
    assert r.code == 0, r.err
    video_s, audio_s = _durations(mp4, (160, 128))
    assert abs(video_s - audio_s) <= 0.05


@pytest.mark.parametrize("args, expect", [
    (["say", "", "-o", "x.fap"], "text"),
    (["say", "hi", "--voice", "zz-nowhere", "-o", "x.fap"], "voice"),
    (["say", "hi"], "nothing to write"),
    (["say", "hi", "-o", "x.fap", "--intensity", "3"], "--intensity"),
    (["lipsync", "README.md", "-o", "x.fap"], "README.md"),
    (["lipsync", "missing.wav", "-o", "x.fap"], "missing.wav"),
])
def test_bad_speech_input_is_one_line(tmp_path, args, expect, fapplay):
    if args[:2] == ["lipsync", "README.md"]:
        (tmp_path / "README.md").write_bytes((ROOT / "README.md").read_bytes())  # a file that is no recording
    r = fapplay(*args, cwd=tmp_path)
    lines = [ln for ln in r.err.strip().splitlines() if ln]
    assert r.code == 2, r.err
    assert len(lines) == 1, r.err
    assert expect in lines[0], r.err
    assert not (tmp_path / "x.fap").exists()


@pytest.mark.slow
def test_say_to_a_running_server_sends_frames_and_audio(fapplay):
    aiohttp = pytest.importorskip("aiohttp")
    from live_server import running_server

    async def watch(base, seconds):
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(base + "ws")
            await ws.receive()
            got = {"audio": 0, "frames": 0, "binary": 0}
            loop = asyncio.get_running_loop()
            end = loop.time() + seconds
            while loop.time() < end:
                try:
                    msg = await ws.receive(timeout=max(0.1, end - loop.time()))
                except asyncio.TimeoutError:
                    break
                if msg.type == aiohttp.WSMsgType.BINARY:
                    got["binary"] += 1
                elif msg.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    got["audio" if m["type"] == "audio" else "frames"] += m["type"] in ("audio", "frame")
            await ws.close()
            return got

    with running_server() as srv:
        url = srv.url.replace("http://", "ws://") + "ingest"

        async def both():
            viewer = asyncio.create_task(watch(srv.url, 8.0))
            await asyncio.sleep(0.5)
            # the sender in a thread of this process, beside the server's thread and the viewer's event loop
            r = await asyncio.to_thread(fapplay, "say", "Papa made a map.", "--to", url, "-q")
            assert r.code == 0, r.err
            return await viewer

        got = asyncio.run(both())
    assert got["audio"] == 1, got
    assert got["binary"] == 1, got
    assert got["frames"] > 20, got


def test_play_phones_is_the_library_under_say_and_lipsync(tmp_path):
    """The library step both commands end in: streams written where asked, errors named by argument, not flag."""
    from fapstream.errors import ConfigError
    from fapstream.pipeline.speech import play_phones
    from fapstream.speech.timing import Phone

    phones = [Phone("p", 0.0, 0.1), Phone("a", 0.1, 0.3), Phone("_", 0.3, 0.5)]
    done = play_phones(phones, None, tmp_path / "a.fap", fap=tmp_path / "b.fap")
    assert done.fap == str(tmp_path / "b.fap")
    assert done.play is None
    assert done.phones == 3
    assert (tmp_path / "a.fap").read_bytes() == (tmp_path / "b.fap").read_bytes()
    kept = play_phones(phones, None, workdir=tmp_path)
    assert kept.fap == str(tmp_path / "speech.fap")
    assert read_fap(kept.fap).frames
    with pytest.raises(ConfigError, match=r"^intensity: expected 0\.\.2, got 3$"):
        play_phones(phones, None, tmp_path / "c.fap", intensity=3)
    assert not (tmp_path / "c.fap").exists()
