"""``fapplay track VIDEO --to ws://HOST:PORT/ingest`` drives a running ``fapplay serve``: the tracked frames reach
the server on the clip's own clock (not in a burst) and its viewers one for one, the browser viewer shows the
face move while they come, and a server that is not there, refuses the token or goes away in the middle is one
line, exit 2."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("GLOG_minloglevel", "2")  # quiet MediaPipe (read when its libraries load)
pytest.importorskip("mediapipe")
pytest.importorskip("av")
aiohttp = pytest.importorskip("aiohttp")

from conftest import run_fapplay  # noqa: E402
from live_server import Viewer, running_server, ws_url  # noqa: E402

from fapstream.live.pacing import Pacer  # noqa: E402
from fapstream.live.server import ServeConfig  # noqa: E402
from fapstream.mpeg4 import read_fap  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
SIZE = (320, 240)
TOKEN = "s3cret"


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """One second of samples/smile.fap (the smile comes up) played by fapplay at 25 fps, 320x240."""
    out = tmp_path_factory.mktemp("track_live") / "clip.mp4"
    r = run_fapplay(ROOT / "samples" / "smile.fap", "--frames", "0:25", "-o", out, "--size", f"{SIZE[0]}x{SIZE[1]}",
                    "-q")
    assert r.code == 0, r.err
    return out


@pytest.fixture(scope="module")
def slow_clip(clip) -> Path:
    """The same 25 pictures at a quarter of the rate (6.25 fps, 4 s): a send long enough for software GL on a busy
    machine (a frame a second, or less) to draw more than one, and for a server to go away in the middle."""
    import subprocess

    import imageio_ffmpeg

    out = clip.with_name("slow.mp4")
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-i", str(clip), "-vf", "setpts=4*PTS",
                    "-r", "25/4", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(out)], check=True)
    return out


def _spy_on_arrivals(monkeypatch) -> list[tuple[float, int]]:
    """(perf_counter time, frame number) of every frame as the server takes it in from a sender, before its
    own pacing (which would space out a burst for the viewers and hide it)."""
    got: list[tuple[float, int]] = []
    put = Pacer.put

    async def spy(self, frame, fps, restart=False, alive=None):
        got.append((time.perf_counter(), frame.number))
        await put(self, frame, fps, restart=restart, alive=alive)

    monkeypatch.setattr(Pacer, "put", spy)
    return got


@pytest.fixture
def arrivals(monkeypatch) -> list[tuple[float, int]]:
    """The frames the server takes in during a test (:func:`_spy_on_arrivals`)."""
    return _spy_on_arrivals(monkeypatch)


def _wait(condition, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_tracked_frames_reach_the_server_in_real_time_and_its_viewers_one_for_one(clip, tmp_path, arrivals):
    fap = tmp_path / "tracked.fap"
    with running_server(config=ServeConfig(port=0, token=TOKEN)) as srv:
        viewer = Viewer(ws_url(srv.url, query=f"?token={TOKEN}"))
        viewer.start()
        assert viewer.connected.wait(15) and viewer.error is None, viewer.error
        r = run_fapplay("track", clip, "--to", ws_url(srv.url, "ingest"), "--token", TOKEN, "--fap", fap, "-q")
        assert r.code == 0, r.err
        numbers = [f.number for f in read_fap(fap).frames]
        _wait(lambda: len(viewer.frames) >= len(numbers), 10)
        viewer.stop()
    assert len(numbers) == 25, numbers  # a picture of the face each, none dropped
    assert [n for _, n in arrivals] == numbers, arrivals
    assert [m["source_frame"] for m in viewer.frames] == numbers
    assert srv.result["frames"] == len(numbers) and srv.result["errors"] == 0, srv.result
    # the frames were sent on the clip's clock: spread over about its length, not in a burst
    length = (numbers[-1] - numbers[0]) / 25.0
    took = arrivals[-1][0] - arrivals[0][0]
    assert took >= 0.7 * length, f"{len(numbers)} frames ({length:.2f} s of video) came in within {took:.3f} s"


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """The fraction of pixels that differ by more than 24 levels in some channel."""
    return float((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 24).mean())


# the page keeps (frame, sender's frame, clock time) of each frame it draws, from its own animation loop
DRAWN_JS = """() => {
  window.drawn = [];
  const tick = () => {
    const n = window.fapstream.frame, last = window.drawn[window.drawn.length - 1];
    if (n >= 0 && (!last || last[0] !== n)) window.drawn.push([n, window.fapstream.sourceFrame, Date.now()]);
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""


def test_the_browser_viewer_shows_the_face_move_while_track_sends(slow_clip, tmp_path):
    from browser import canvas_pixels, console_lines, open_viewer, silhouette, skip_unless_live_viewer

    skip_unless_live_viewer()
    with running_server() as srv:
        context, page, log = open_viewer(srv.url, f"bg=00ff00&overlay=0&aa=0&w={SIZE[0]}&h={SIZE[1]}", SIZE)
        try:
            rest, rest_again = canvas_pixels(page), canvas_pixels(page)
            assert page.evaluate("window.fapstream.frame") == -1

            url = ws_url(srv.url, "ingest")
            fap = tmp_path / "tracked.fap"
            result = {}

            def track():
                result["r"] = run_fapplay("track", slow_clip, "--to", url, "--fap", fap, "-q")

            sender = threading.Thread(target=track, daemon=True)
            page.evaluate(DRAWN_JS)
            sender.start()
            sender.join()
            sent = time.time()
            r = result["r"]
            assert r.code == 0, r.err
            last = len(read_fap(fap).frames) - 1
            page.wait_for_function(f"window.fapstream.frame === {last}", timeout=10_000)
            # the frame number is set before the picture is drawn: two animation frames later it is on the canvas
            page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            final = canvas_pixels(page)
            drawn = [(n, source) for n, source, t in page.evaluate("window.drawn") if t / 1000.0 < sent]
        finally:
            context.close()
    assert _changed(rest, rest_again) == 0.0  # nothing moves the picture but frames
    face = silhouette(final, (0.0, 1.0, 0.0))
    assert 0.05 < face.mean() < 0.95, f"the page's face covers {face.mean():.1%} of the picture"
    assert len(drawn) >= 2, f"the page drew (frame, sender's frame) {drawn} while track sent" + console_lines(log)
    assert [d[0] for d in drawn] == sorted({d[0] for d in drawn}), drawn
    assert [d[1] for d in drawn] == sorted({d[1] for d in drawn}), drawn
    change = _changed(rest, final)
    print(f"the page drew {len(drawn)} of {last + 1} frames while track sent; the smile changed {change:.1%} of "
          "the picture")
    # the smile alone (the head held still: the tracker's head-angle correction) changes about 1.5 % of the pixels
    assert change > 0.007, f"the smile changed {change:.2%} of the picture"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_server_is_one_line_and_exit_2(clip, tmp_path):
    url = f"ws://127.0.0.1:{_free_port()}/ingest"
    fap = tmp_path / "tracked.fap"
    r = run_fapplay("track", clip, "--to", url, "--fap", fap)
    assert r.code == 2, (r.code, r.err)
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fapplay: error: server {url}: cannot connect "), r.err
    assert "Traceback" not in r.out + r.err
    assert not fap.exists()


def test_a_wrong_token_is_one_line_and_exit_2(clip, tmp_path):
    with running_server(config=ServeConfig(port=0, token=TOKEN)) as srv:
        url = ws_url(srv.url, "ingest")
        r = run_fapplay("track", clip, "--to", url, "--token", "wrong")
    assert r.code == 2, (r.code, r.err)
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fapplay: error: server {url}: the server refused the "
                                                   "connection (401"), r.err
    assert "Traceback" not in r.out + r.err


@pytest.fixture(scope="module")
def lost_server(slow_clip, tmp_path_factory):
    """(URL, run, whether --fap's file is left) of a track --to whose server stops in the middle of the clip."""
    fap = tmp_path_factory.mktemp("lost") / "tracked.fap"
    result = {}
    with pytest.MonkeyPatch.context() as mp:
        arrivals = _spy_on_arrivals(mp)
        with running_server() as srv:
            url = ws_url(srv.url, "ingest")

            def track():
                result["r"] = run_fapplay("track", slow_clip, "--to", url, "--fap", fap)

            sender = threading.Thread(target=track, daemon=True)
            sender.start()
            # stop once the tracking is over (the .fap written) or half the frames are in, while frames still come
            assert _wait(lambda: len(arrivals) >= 3 and (fap.exists() or len(arrivals) >= 12), 30), arrivals
            assert len(arrivals) < 25, "the clip was sent before the server could stop"
        sender.join(30)
    assert not sender.is_alive(), "fapplay track hung after its server went away"
    return url, result["r"], fap.exists()


def test_a_server_going_away_mid_stream_is_one_line_and_exit_2(lost_server):
    url, r, left = lost_server
    assert r.code == 2, (r.code, r.err)
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fapplay: error: server {url}: "), r.err
    assert "Traceback" not in r.out + r.err


def test_a_server_going_away_mid_stream_leaves_no_output(lost_server):
    assert not lost_server[2]


def test_a_server_going_away_mid_stream_is_not_called_a_failure_to_connect(lost_server):
    url, r, _ = lost_server
    assert "cannot connect" not in r.err and "is fapplay serve running there" not in r.err, r.err
    assert "connection was lost after" in r.err, r.err
