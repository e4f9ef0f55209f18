"""The live viewer page in real headless Chromium against a real server: it loads the face, follows a
stream pushed to /ingest (drawing the newest frame, pausing and catching up), and the face it draws
matches fapstream's own OpenGL render of the same frame at the same camera; with a token, the page
passes it on to /bank.glb and /ws."""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from browser import canvas_pixels, console_lines, iou, open_viewer, silhouette, skip_unless_live_viewer
from live_server import ClientThread

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "samples" / "blink_turn.fap"
SIZE = (320, 240)
BG = (0.0, 1.0, 0.0)  # ?bg=00ff00: no part of the face is this green
FPS = 25.0
PAUSE_AT = 40  # pause the page once it has drawn this frame (the head is turned by then)
# the clip is 4 s; software GL (SwiftShader on a busy CI machine) draws a few frames a second, so the
# clip is sent twice to see the page draw a good number of them
PASSES = 2


@pytest.fixture(autouse=True)
def _needs_browser_and_aiohttp():
    skip_unless_live_viewer()


class Pusher(ClientThread):
    """Sends a .fap file ``passes`` times to /ingest in real time (the header, then one frame per message)
    while a /ws client of its own keeps every frame message it gets, by the server's frame number."""

    def __init__(self, base_url: str, path: Path, fps: float = FPS, passes: int = PASSES):
        super().__init__()
        lines = [s for s in path.read_text().splitlines() if s.strip() and not s.lstrip().startswith("#")]
        self.header, body = lines[0], lines[1:]
        self.messages = [body[i] + "\n" + body[i + 1] for i in range(0, len(body) - 1, 2)]
        self.passes = passes
        self.last = passes * len(self.messages) - 1  # the server's number of the last frame (a new server)
        self.base = base_url.rstrip("/")
        self.fps = fps
        self.hello: dict | None = None  # the server's hello, once connected
        self.frames: dict[int, dict] = {}
        self.latest: dict | None = None

    async def _run(self):
        import aiohttp

        ws_url = self.base.replace("http://", "ws://")
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{ws_url}/ws") as viewer, session.ws_connect(f"{ws_url}/ingest") as ingest:
                hello = self.hello = await viewer.receive_json(timeout=10)
                assert hello["type"] == "hello", hello
                done = asyncio.Event()

                async def listen():
                    async for msg in viewer:
                        frame = msg.json()
                        if frame.get("type") == "frame":
                            self.frames[frame["frame"]] = frame
                            self.latest = frame
                            if frame["frame"] == self.last:  # a viewer may skip frames, never the newest
                                done.set()

                listener = asyncio.get_running_loop().create_task(listen())
                self.connected.set()
                t0 = time.perf_counter()
                for i, text in enumerate(self.messages * self.passes):
                    await asyncio.sleep(max(0.0, t0 + i / self.fps - time.perf_counter()))
                    if i % len(self.messages) == 0:
                        text = self.header + "\n" + text  # a header starts the stream (again)
                    await ingest.send_str(text)
                await asyncio.wait_for(done.wait(), 20)
                listener.cancel()


def _set_camera(page, cam) -> None:
    """Give the page fapstream's OpenGL camera (orbiting stops)."""
    page.evaluate("([pose, yfov, aspect, near, far]) => window.fapstream.setCamera(pose, yfov, aspect, near, far)",
                  [np.asarray(cam.pose, float).reshape(-1).tolist(), cam.yfov, cam.aspect, cam.znear, cam.zfar])


def _mesh(bank, frame: dict) -> np.ndarray:
    """The (V, 3) mesh of a frame message, as the player builds it."""
    from fapstream.bank.posed import frame_positions

    return frame_positions(bank, np.asarray(frame["weights"]), np.asarray(frame["head"]), np.asarray(frame["eyes"]),
                           np.asarray(frame["thrust"]))


def _compare(ours: np.ndarray, theirs: np.ndarray, what: str, log) -> float:
    """The silhouette IoU of the player's and the page's pictures, after checking the page drew a face."""
    assert theirs.shape == (SIZE[1], SIZE[0], 3), theirs.shape
    b = silhouette(theirs, BG)
    assert b.mean() > 0.05, f"{what}: the page drew (almost) nothing" + console_lines(log)
    assert not b.all(), f"{what}: the page's canvas is covered"
    score = iou(silhouette(ours, BG), b)
    assert score >= 0.97, f"{what}: page vs player silhouette IoU {score:.3f}"
    return score


@pytest.mark.slow
def test_viewer_follows_the_stream_and_matches_the_players_render():
    from live_server import running_server

    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    bank = load_bank("default")
    settings = RenderSettings(width=SIZE[0], height=SIZE[1], background=BG)
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings,
                  framing_vertices(bank)) as r, running_server() as srv:
        t0 = time.perf_counter()
        context, page, log = open_viewer(srv.url, f"bg=00ff00&overlay=0&aa=0&w={SIZE[0]}&h={SIZE[1]}", SIZE)
        t_ready = time.perf_counter() - t0
        try:
            assert page.evaluate("window.fapstream.frame") == -1  # nothing streamed yet
            _set_camera(page, r.camera)  # the camera never changes: the bank's framing, not the frame's
            pusher = Pusher(srv.url, SAMPLE)
            pusher.start()
            pusher.connected.wait(15)
            seen: list[int] = []
            paused = paused_img = None
            while pusher.is_alive():
                n = page.evaluate("window.fapstream.frame")
                if n >= 0 and (not seen or n != seen[-1]):
                    seen.append(n)
                if paused is None and n >= PAUSE_AT:
                    # pause: the page keeps showing its frame while the stream goes on
                    paused = page.evaluate("document.getElementById('play').click(), window.fapstream.frame")
                    time.sleep(0.2)
                    assert page.evaluate("window.fapstream.frame") == paused, "a paused page drew a new frame"
                    assert pusher.latest["frame"] > paused + 2, "the stream should have gone on meanwhile"
                    paused_img = canvas_pixels(page)
                    page.evaluate("document.getElementById('play').click()")  # play: jumps to the newest
                time.sleep(0.02)
            pusher.join()
            if pusher.error is not None:
                raise pusher.error
            assert paused is not None, f"the page never drew frame {PAUSE_AT}: drew {seen}" + console_lines(log)
            assert len(seen) >= 10, f"drawn frames, in order: {seen}"
            assert seen == sorted(set(seen)), f"drawn frames, in order: {seen}"
            last = pusher.latest
            assert last["frame"] == pusher.last, last["frame"]
            page.wait_for_function(f"window.fapstream.frame === {last['frame']}", timeout=10_000)
            last_img = canvas_pixels(page)
        finally:
            context.close()
        paused_msg = pusher.frames.get(paused)
        assert paused_msg is not None, f"the /ws client missed frame {paused}"
        view = bank.with_layout(pusher.hello["layout"])  # the layout the server's weights blend with
        ours_paused, ours_last = r.render(_mesh(view, paused_msg)), r.render(_mesh(view, last))
        rest = r.render(bank.neutral)

    score_last = _compare(ours_last, last_img, f"last frame {last['frame']}", log)
    score_paused = _compare(ours_paused, paused_img, f"paused frame {paused}", log)
    # the paused frame is animated: the page shows the turned head, not the rest pose
    still = iou(silhouette(paused_img, BG), silhouette(rest, BG))
    print(f"ready after {t_ready:.1f} s; drew {len(seen)} distinct frames of {pusher.last + 1}; "
          f"IoU page vs player: last frame {score_last:.4f}, paused frame {paused} {score_paused:.4f} "
          f"(vs rest pose {still:.4f})")
    assert still < score_paused - 0.02, (still, score_paused)


@pytest.mark.slow
def test_token_is_passed_on_to_the_glb_and_the_socket():
    from live_server import running_server

    from fapstream.live.server import ServeConfig

    with running_server(config=ServeConfig(port=0, token="s3cret")) as srv:
        context, page, log = open_viewer(srv.url, "token=s3cret&overlay=0", SIZE)
        try:
            assert page.evaluate("window.fapstream.ready") is True
            assert not [line for line in log if "HTTP 401" in line], console_lines(log)
        finally:
            context.close()


@pytest.mark.slow
def test_the_viewer_plays_a_senders_sound_with_its_frames(tmp_path):
    """fapplay say --to: the page decodes the announced WAV and starts it when it draws the clip's frames."""
    import wave

    from live_server import running_server

    from fapstream.live.send import send_stream

    wav = tmp_path / "tone.wav"
    t = np.arange(int(16000 * 4.0)) / 16000.0
    with wave.open(str(wav), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
        w.writeframes((np.sin(2 * np.pi * 220 * t) * 8000).astype("<i2").tobytes())
    with running_server() as srv:
        context, page, log = open_viewer(srv.url, "overlay=1&aa=0&w=320&h=240", SIZE)
        try:
            url = srv.url.replace("http://", "ws://") + "ingest"
            sender = threading.Thread(target=send_stream, args=(url, str(SAMPLE), str(wav)), daemon=True)
            sender.start()
            page.wait_for_function("window.fapstream.audio.clips >= 1 && window.fapstream.audio.playing",
                                   timeout=30_000)
            page.wait_for_function("document.getElementById('sound').textContent === 'playing'", timeout=5_000)
            sender.join(30)
        except Exception as exc:
            raise AssertionError(f"the viewer did not play the sound ({exc.__class__.__name__})" + console_lines(log)) \
                from None
        finally:
            context.close()
