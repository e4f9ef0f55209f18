"""A long audio track for a short clip: checking it decodes one second and muxing reads only the clip's length,
so a 10-hour FLAC costs what a short one does. Runs in a child process under resource limits (2 GiB of
address space, a few CPU seconds per process); the old code, decoding the whole track, was killed there."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from fractions import Fraction

import limits
import numpy as np
import pytest

from fapstream.errors import RenderError
from fapstream.render import open_writer
from fapstream.render.ffmpeg import check_audio, ffmpeg_exe
from fapstream.testing import probe_media

CPU_SECONDS = 5
# peak resident memory a child (and each ffmpeg it ran) may reach: decoding the whole track into memory, as
# the old check did, took 1.2 GB, which still fits the address-space limit
PEAK_RSS_KB = 400 * 1024
HOURS = 10


@pytest.fixture(scope="module")
def long_flac(tmp_path_factory):
    """Ten hours of 8 kHz mono silence as FLAC (about 70 KB)."""
    path = tmp_path_factory.mktemp("audio") / "ten_hours.flac"
    # large frames at compression level 0 make generating it take ~2 s instead of ~12 s; decoding it whole
    # still means 288 million samples, which is what the checks must not do
    subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y", "-f", "lavfi",
                    "-i", "anullsrc=r=8000:cl=mono:n=65535", "-t", str(HOURS * 3600), "-c:a", "flac",
                    "-compression_level", "0", str(path)], check=True)
    return path


# the child's own peak from /proc (VmHWM, KB): ru_maxrss survives exec, so a child forked from a large test
# process would start out "using" the parent's size
_REPORT_RSS = """
import resource
own = next(int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmHWM:"))
print("RSS", own, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def run_limited(code: str, *args: str) -> str:
    """Run Python ``code`` in a child under the limits (ffmpeg children inherit them) and return its output;
    fail on an error, a kill, or a peak resident size above PEAK_RSS_KB in the child or its ffmpeg runs."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code) + _REPORT_RSS, *map(str, args)],
                          preexec_fn=limits.limiter(CPU_SECONDS), capture_output=True, text=True)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    out, _, rss = proc.stdout.rpartition("RSS ")
    own, children = (int(x) for x in rss.split())
    assert own < PEAK_RSS_KB, f"peak resident KB: child {own}, ffmpeg {children}"
    assert children < PEAK_RSS_KB, f"peak resident KB: child {own}, ffmpeg {children}"
    return out


def test_check_audio_of_ten_hours_decodes_only_a_second(long_flac):
    out = run_limited("""
        import sys
        from fapstream.render.ffmpeg import check_audio
        print(check_audio(sys.argv[1]))
        """, long_flac)
    assert float(out) == HOURS * 3600


@pytest.mark.parametrize("frames, fps", [(3, 25), (7, Fraction(30000, 1001))])
def test_a_short_clip_with_a_ten_hour_track_gets_exactly_its_length_of_audio(tmp_path, long_flac, frames, fps):
    out = tmp_path / "clip.mp4"
    run_limited("""
        import sys
        from fractions import Fraction
        import numpy as np
        from fapstream.render import open_writer
        audio, out, n, fps = sys.argv[1], sys.argv[2], int(sys.argv[3]), Fraction(sys.argv[4])
        with open_writer(out, fps, (64, 48), audio=audio) as w:   # checks the audio, then muxes it at close
            for i in range(n):
                w.append(np.full((48, 64, 3), 20 * i, np.uint8))
        """, long_flac, out, frames, fps)
    info = probe_media(out)
    assert info.frames == frames
    # the track keeps its 8 kHz rate, so its end rounds to the nearest of its samples
    assert info.audio_duration == pytest.approx(float(frames / fps), abs=1 / 8000)


def test_joining_segments_with_a_ten_hour_track_reads_only_the_clip(tmp_path, long_flac):
    """The parallel renderer's path: segments joined by finish_video, audio added there."""
    segments = []
    for k in range(2):
        seg = tmp_path / f"seg{k}.mp4"
        with open_writer(seg, 25, (64, 48)) as w:
            for i in range(4):
                w.append(np.full((48, 64, 3), 30 * (i + k), np.uint8))
        segments.append(seg)
    out = tmp_path / "joined.mp4"
    run_limited("""
        import sys
        from fractions import Fraction
        from fapstream.render.ffmpeg import finish_video
        finish_video(sys.argv[3:], sys.argv[2], 8, Fraction(25), sys.argv[1])
        """, long_flac, out, *segments)
    info = probe_media(out)
    assert info.frames == 8
    assert info.audio_duration == pytest.approx(8 / 25, abs=1 / 8000)


def test_check_audio_still_rejects_files_without_an_audio_stream(tmp_path):
    video_only = tmp_path / "silent.mp4"
    with open_writer(video_only, 25, (64, 48)) as w:
        w.append(np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(RenderError, match=r"silent\.mp4: ffmpeg cannot read an audio stream"):
        check_audio(video_only)
    junk = tmp_path / "junk.flac"
    junk.write_bytes(b"fLaC but not really" * 50)
    with pytest.raises(RenderError, match=r"junk\.flac: ffmpeg cannot read an audio stream"):
        check_audio(junk)
