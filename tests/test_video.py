"""Writers and whole clips: PNG, GIF, MP4 (with audio), atomic output, parallel rendering, kill safety."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from fractions import Fraction

import numpy as np
import pytest

from fapstream.errors import ConfigError, RenderError
from fapstream.render import (
    ArraySource,
    Renderer,
    RenderSettings,
    clip,
    ffmpeg,
    open_writer,
    render_clip,
    resolve_workers,
)
from fapstream.render.clip import split_range
from fapstream.render.ffmpeg import ffmpeg_exe
from fapstream.testing import WobbleSource, load_png, probe_media, read_video_frames, sphere_mesh

SETTINGS = RenderSettings(width=128, height=96)
FPS = 25


@pytest.fixture(scope="module")
def mesh():
    return sphere_mesh(2)


def tone(path, seconds):
    """A sine-tone WAV of the given length."""
    subprocess.run([ffmpeg_exe(), "-hide_banner", "-v", "error", "-y", "-f", "lavfi", "-i",
                    f"sine=frequency=440:sample_rate=44100:duration={seconds}", str(path)], check=True)
    return path


def reference_frames(mesh, source):
    faces, verts = mesh
    with Renderer(faces, verts, settings=SETTINGS) as r:
        return np.stack([r.render(source.positions(i)) for i in range(len(source))])


def leftovers(folder):
    return sorted(p for p in os.listdir(folder) if p.startswith("."))


def test_png_gif_and_mp4_of_a_deforming_mesh(tmp_path, mesh):
    faces, verts = mesh
    src = WobbleSource(verts, 12)
    expected = reference_frames(mesh, src)
    assert (expected[0] != expected[6]).any()  # it does deform

    seen = []
    render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "f_%04d.png", fps=FPS, progress=seen.append)
    assert seen == list(range(1, 13))
    for i in range(12):
        np.testing.assert_array_equal(load_png(tmp_path / f"f_{i:04d}.png"), expected[i])

    render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "clip.gif", fps=FPS)
    gif = read_video_frames(tmp_path / "clip.gif")
    assert gif.shape == (12, 96, 128, 3)
    assert np.abs(gif.astype(int) - expected).mean() < 4  # 256 colours per frame, dithered

    result = render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "clip.mp4", fps=FPS)
    assert result.frames == 12
    assert result.workers == 1
    info = probe_media(tmp_path / "clip.mp4")
    assert (info.frames, info.fps, info.width, info.height) == (12, FPS, 128, 96)
    assert (info.codec, info.pix_fmt) == ("h264", "yuv420p")
    assert info.audio_duration is None
    decoded = read_video_frames(tmp_path / "clip.mp4")
    assert np.abs(decoded.astype(int) - expected).mean() < 3  # crf 18 is visually lossless

    one = WobbleSource(verts, 1)
    render_clip(one, faces, verts, settings=SETTINGS, output=tmp_path / "still.png", fps=FPS)
    np.testing.assert_array_equal(load_png(tmp_path / "still.png"), expected[0])
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("audio_seconds", [1.7, 0.3])  # longer (cut) and shorter (padded) than the video
def test_audio_is_fitted_to_the_video(tmp_path, mesh, audio_seconds):
    faces, verts = mesh
    wav = tone(tmp_path / "tone.wav", audio_seconds)
    out = tmp_path / "talk.mp4"
    render_clip(WobbleSource(verts, 20), faces, verts, settings=SETTINGS, output=out, fps=FPS, audio=wav)
    info = probe_media(out)
    assert info.frames == 20
    assert info.video_duration == pytest.approx(0.8)
    assert abs(info.audio_duration - info.video_duration) < 1 / FPS
    assert leftovers(tmp_path) == []


def test_fractional_frame_rate(tmp_path):
    with open_writer(tmp_path / "ntsc.mp4", 29.97, (64, 48)) as w:
        for i in range(10):
            w.append(np.full((48, 64, 3), 20 * i, np.uint8))
    info = probe_media(tmp_path / "ntsc.mp4")
    assert info.frames == 10
    assert info.fps == Fraction(2997, 100)


def test_bad_audio_fails_before_rendering(tmp_path, mesh):
    faces, verts = mesh
    (tmp_path / "noise.wav").write_bytes(b"this is not a wav file at all" * 10)
    seen = []
    for audio, match in [(tmp_path / "noise.wav", "cannot read an audio stream"), (tmp_path / "none.wav", "no such")]:
        with pytest.raises(RenderError, match=match):
            render_clip(WobbleSource(verts, 5), faces, verts, settings=SETTINGS, output=tmp_path / "a.mp4",
                        fps=FPS, audio=audio, progress=seen.append)
    assert seen == []
    assert not (tmp_path / "a.mp4").exists()
    with pytest.raises(ConfigError, match="audio needs a video output"):
        open_writer(tmp_path / "a.gif", FPS, (64, 48), audio=tmp_path / "noise.wav")


def test_missing_codec_is_reported_at_start(tmp_path, monkeypatch):
    monkeypatch.setattr(ffmpeg, "_encoders", lambda exe: frozenset({"gif", "png"}))
    with pytest.raises(RenderError, match="has no libx264 encoder"):
        open_writer(tmp_path / "x.mp4", FPS, (64, 48))
    assert os.listdir(tmp_path) == []


def test_writer_checks(tmp_path):
    with pytest.raises(ConfigError, match="size 100x48: width and height must be"):
        open_writer(tmp_path / "x.mp4", FPS, (100, 48))
    with pytest.raises(ConfigError, match="unknown kind .avi"):
        open_writer(tmp_path / "x.avi", FPS, (64, 48))
    with pytest.raises(ConfigError, match="crf"):
        open_writer(tmp_path / "x.mp4", FPS, (64, 48), crf=99)
    with pytest.raises(ConfigError, match="preset"):
        open_writer(tmp_path / "x.mp4", FPS, (64, 48), preset="warp")
    with pytest.raises(ConfigError, match="fps"):
        open_writer(tmp_path / "x.mp4", 0, (64, 48))
    with pytest.raises(Exception, match="does not exist"):
        open_writer(tmp_path / "no" / "x.mp4", FPS, (64, 48))
    with open_writer(tmp_path / "x.png", FPS, (64, 48)) as w:
        w.append(np.zeros((48, 64, 3), np.uint8))
        with pytest.raises(RenderError, match="one frame"):
            w.append(np.zeros((48, 64, 3), np.uint8))
        with pytest.raises(RenderError, match=r"\(48, 64, 3\) uint8"):
            w.append(np.zeros((48, 64, 3), np.float32))
    assert (tmp_path / "x.png").is_file()
    with pytest.raises(ConfigError, match="the clip has 3"):
        render_clip(ArraySource(np.zeros((3, 4, 3))), np.array([[0, 1, 2]]), np.eye(4, 3), output=tmp_path / "y.png")


@pytest.mark.parametrize("name", ["out.mp4", "out.gif", "seq_%03d.png"])
def test_a_failure_mid_clip_leaves_nothing(tmp_path, mesh, name):
    faces, verts = mesh

    class Exploding(WobbleSource):
        def positions(self, i):
            if i == 6:
                raise ValueError("bad frame")
            return super().positions(i)

    with pytest.raises(ValueError, match="bad frame"):
        render_clip(Exploding(verts, 10), faces, verts, settings=SETTINGS, output=tmp_path / name, fps=FPS)
    assert os.listdir(tmp_path) == []


def _rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
def test_memory_does_not_grow_with_clip_length(tmp_path, mesh):
    faces, verts = mesh
    samples = {}

    def progress(done):
        if done in (100, 600):
            samples[done] = _rss_mb()

    render_clip(WobbleSource(verts, 600), faces, verts, settings=RenderSettings(width=160, height=128),
                output=tmp_path / "long.mp4", fps=FPS, progress=progress)
    assert samples[600] - samples[100] < 15  # 500 more frames (30 MB of pixels) add next to nothing
    assert probe_media(tmp_path / "long.mp4").frames == 600


def test_workers_auto_and_ranges():
    assert resolve_workers(1, 1000, "video") == 1
    assert resolve_workers(4, 3, "video") == 3
    assert resolve_workers(4, 1000, "gif") == 1  # one GIF stream
    assert 1 <= resolve_workers(None, 10_000, "video") <= os.cpu_count()
    assert resolve_workers(0, 5, "video") == 1  # too short to be worth a worker start
    with pytest.raises(ConfigError):
        resolve_workers(-2, 100, "video")
    assert split_range(10, 3) == [range(0, 3), range(3, 7), range(7, 10)]
    assert [len(r) for r in split_range(5, 5)] == [1] * 5


@pytest.mark.slow
def test_parallel_render_is_frame_for_frame_identical(tmp_path, mesh, monkeypatch):
    faces, verts = mesh
    monkeypatch.setattr(clip, "MIN_STEAL", 3)  # so this short clip is also split up by work stealing
    src = ArraySource(np.stack([WobbleSource(verts, 30).positions(i) for i in range(30)]))
    serial = render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "serial.mp4", fps=FPS, crf=0)
    seen = []
    par = render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "par.mp4", fps=FPS, crf=0,
                      workers=2, progress=seen.append)
    assert (serial.workers, par.workers) == (1, 2)
    assert seen[-1] == 30
    assert seen == sorted(seen)
    info = probe_media(tmp_path / "par.mp4")
    assert (info.frames, info.fps, info.width, info.height, info.pix_fmt) == (30, FPS, 128, 96, "yuv420p")
    a = read_video_frames(tmp_path / "serial.mp4")
    b = read_video_frames(tmp_path / "par.mp4")
    assert a.shape == b.shape == (30, 96, 128, 3)
    np.testing.assert_array_equal(a, b)  # lossless (crf 0): the joined segments decode to the same frames

    # the workers' RGB frames themselves equal the in-process renders
    render_clip(src, faces, verts, settings=SETTINGS, output=tmp_path / "p_%04d.png", fps=FPS, workers=3)
    expected = reference_frames(mesh, src)
    for i in range(30):
        np.testing.assert_array_equal(load_png(tmp_path / f"p_{i:04d}.png"), expected[i])
    assert leftovers(tmp_path) == []


@pytest.mark.slow
def test_parallel_render_with_audio(tmp_path, mesh):
    faces, verts = mesh
    wav = tone(tmp_path / "tone.wav", 2.0)
    render_clip(WobbleSource(verts, 30), faces, verts, settings=SETTINGS, output=tmp_path / "p.mp4", fps=FPS,
                workers=2, audio=wav)
    info = probe_media(tmp_path / "p.mp4")
    assert info.frames == 30
    assert abs(info.audio_duration - 1.2) < 1 / FPS


@pytest.mark.slow
def test_a_failing_worker_is_reported_and_leaves_nothing(tmp_path, mesh):
    faces, verts = mesh
    frames = np.stack([verts] * 20)
    frames[15, 0] = np.nan
    with pytest.raises(RenderError, match=r"worker 1 \(starting on frames 10-19\) failed: RenderError: positions "):
        render_clip(ArraySource(frames), faces, verts, settings=SETTINGS, output=tmp_path / "x.mp4", workers=2)
    assert os.listdir(tmp_path) == []


KILL_SCRIPT = """
import multiprocessing, sys
from fapstream.render import RenderSettings, render_clip
from fapstream.testing import WobbleSource, sphere_mesh

def progress(done):
    pids = [p.pid for p in multiprocessing.active_children()]
    print(f"progress {{done}} workers {{','.join(map(str, pids))}}", flush=True)

if __name__ == "__main__":
    faces, verts = sphere_mesh(2)
    render_clip(WobbleSource(verts, 100_000), faces, verts, settings=RenderSettings(width=64, height=48),
                output={output!r}, fps=25, workers={workers}, progress=progress)
"""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by anyone) counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_a_render_leaves_no_output(tmp_path, sig, workers):
    out = tmp_path / "clip.mp4"
    script = tmp_path / "render.py"
    script.write_text(textwrap.dedent(KILL_SCRIPT.format(output=str(out), workers=workers)))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    worker_pids = []
    try:
        for line in proc.stdout:
            if line.startswith("progress"):
                done = int(line.split()[1])
                worker_pids = [int(p) for p in line.split()[3].split(",") if p] if len(line.split()) > 3 else []
                if done >= 10:
                    break
        else:
            pytest.fail(f"render did not start: {proc.stderr.read()}")
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM), proc.stderr.read()
    assert not out.exists()
    if sig == signal.SIGTERM:
        assert leftovers(tmp_path) == []  # the temporary was cleaned up too
    # workers notice that their parent is gone and stop (and remove their partial segments)
    for pid in worker_pids:
        for _ in range(600):
            if not _alive(pid):
                break
            time.sleep(0.1)
        assert not _alive(pid), f"worker {pid} outlived its parent"
