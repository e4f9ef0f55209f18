"""How often a play starts ffmpeg: counted by a logging wrapper that $IMAGEIO_FFMPEG_EXE points to.

fapstream finds ffmpeg through imageio_ffmpeg.get_ffmpeg_exe, which honours that variable, so every launch
(encoder list, audio probe, encoding, version for the manifest) goes through the wrapper. A play with audio
starts ffmpeg at most 3 times: the encoder list (whose banner gives the version), the audio probe, and the
encoding pass, which takes the audio as its second input.
"""

import json
import os
import stat
import wave
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from fapstream.cli import main
from fapstream.testing import probe_media

ROOT = Path(__file__).resolve().parent.parent
SPEECH = ROOT / "samples" / "speech.fap"
FRAMES = 20


@pytest.fixture
def launches(tmp_path, monkeypatch):
    """A function returning the ffmpeg command lines started so far (one per launch) under a logging wrapper."""
    real = imageio_ffmpeg.get_ffmpeg_exe()
    log = tmp_path / "ffmpeg.log"
    wrapper = tmp_path / "ffmpeg-wrapper.sh"
    wrapper.write_text(f'#!/bin/sh\nprintf "%s\\n" "$*" >> "{log}"\nexec "{real}" "$@"\n')
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    monkeypatch.delenv("FAPSTREAM_FFMPEG", raising=False)
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(wrapper))
    return lambda: log.read_text().splitlines() if log.exists() else []


def _wav(path: Path, seconds: float, rate: int = 16000) -> Path:
    """A sine tone written with the wave module (no ffmpeg launch)."""
    t = np.arange(int(seconds * rate)) / rate
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes((np.sin(2 * np.pi * 440 * t) * 8000).astype("<i2").tobytes())
    return path


def _play(out: Path, *extra) -> None:
    args = [str(SPEECH), "-o", str(out), "--size", "160x128", "--frames", f"0:{FRAMES}", "-q", *extra]
    assert main(args) == 0


def test_a_play_with_audio_launches_ffmpeg_at_most_three_times(tmp_path, launches):
    wav = _wav(tmp_path / "a.wav", 2.0)
    out = tmp_path / "x.mp4"
    _play(out, "--audio", str(wav))
    started = launches()
    assert len(started) <= 3, "\n".join(started)
    encoding = [cmd for cmd in started if "pipe:0" in cmd]
    assert len(encoding) == 1, started
    assert str(wav) in encoding[0]  # muxed in the encoding pass, not in a separate step
    manifest = json.loads((tmp_path / "x.mp4.json").read_text())
    assert manifest["versions"]["ffmpeg"]  # the version too, from the encoder list's banner: no launch of its own
    info = probe_media(out)
    assert info.frames == FRAMES
    assert info.audio_duration == pytest.approx(FRAMES / 25, abs=1 / 25)


def test_a_play_without_audio_launches_ffmpeg_twice(tmp_path, launches):
    out = tmp_path / "x.mp4"
    _play(out)
    started = launches()
    assert len(started) <= 2, "\n".join(started)
    info = probe_media(out)
    assert info.frames == FRAMES
    assert info.audio_duration is None
    assert os.path.isfile(tmp_path / "x.mp4.json")
