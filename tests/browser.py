"""Render a .glb in real headless Chromium with three.js, for tests that prove an exported file plays in a
browser: a local static server, tests/web/frame.html (one frame at a given animation time, with a camera
given from Python in the OpenGL convention) and the canvas pixels back as a numpy array.

    reason = browser_missing()          # skip with it where Chromium, Playwright or three.js is absent
    img, info = render_glb(glb, 1.0, pose, yfov, aspect, 0.05, 50.0, size=(320, 240), info=True)
    mask = silhouette(img, background=(0.0, 0.0, 0.0))

``camera_pose`` is the OpenGL camera-to-world 4x4 (camera looks down its -Z, +Y up), ``yfov`` in radians,
the projection exactly OpenGL's (f = 1/tan(yfov/2), x_ndc = f/aspect * X/-Z). Every clip plays once from
t = 0 and holds its last pose at and past its end. Pixels are (h, w, 3) uint8 RGB, top row first, read from
the canvas backing store (toDataURL), so no screenshot scaling. Colours (``background``, ``flat_color``) are
sRGB floats 0..1, the values the output pixels get. ``flat_color`` draws every mesh unlit in one colour (a
pure silhouette, independent of the file's materials: a metallic material without an environment map
renders nearly black). ``info`` is the page's count of what GLTFLoader kept: meshes, morphTargets (largest
per mesh), morphTargetNames, skinnedMeshes, bones (largest skeleton), clips, tracks, duration (longest).

The browser is started on first use, reused by later calls (one thread only: Playwright's sync API is
bound to the thread that started it) and closed at interpreter exit, or by ``close_browser()``."""

from __future__ import annotations

import atexit
import base64
import http.server
import io
import shutil
import threading
from pathlib import Path
from urllib.parse import unquote, urlencode, urlsplit

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
WEB = Path(__file__).resolve().parent / "web"
THREE = ROOT / "node_modules" / "three"

CHROMIUM_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                 "--autoplay-policy=no-user-gesture-required",  # the live viewer plays sound without a click
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run", "--disable-quic"]

MIME = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
        ".mjs": "text/javascript; charset=utf-8", ".json": "application/json", ".glb": "model/gltf-binary",
        ".gltf": "model/gltf+json", ".bin": "application/octet-stream", ".png": "image/png",
        ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".wasm": "application/wasm"}


def chromium_path() -> str | None:
    """The system Chromium executable, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def browser_missing() -> str | None:
    """Why a browser render cannot run here (Chromium, Playwright or node_modules/three absent), or None."""
    if chromium_path() is None:
        return "chromium is not installed"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright for Python is not installed"
    for need in (THREE / "build" / "three.module.js", THREE / "examples" / "jsm" / "loaders" / "GLTFLoader.js"):
        if not need.is_file():
            return f"{need} is absent (run npm install in {ROOT})"
    return None


VIEWER_THREE = ROOT / "fapstream" / "live" / "web" / "vendor" / "three" / "build" / "three.module.js"


def skip_unless_live_viewer() -> None:
    """Skip a test of the live viewer where aiohttp or a browser is absent; fail if its vendored three.js is."""
    import pytest

    pytest.importorskip("aiohttp")
    missing = browser_missing()
    if missing:
        pytest.skip(missing)
    assert VIEWER_THREE.is_file(), f"{VIEWER_THREE} is absent: run scripts/vendor_three.py"


def canvas_pixels(page, canvas_id: str = "view") -> np.ndarray:
    """A page's canvas backing store as (h, w, 3) uint8 RGB, after the next two animation frames."""
    from PIL import Image

    page.evaluate("new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done)))")
    data_url = page.evaluate(f"document.getElementById({canvas_id!r}).toDataURL('image/png')")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1]))).convert("RGB"))


class StaticServer:
    """Context manager: a quiet 127.0.0.1 HTTP server (ephemeral port, background thread) of only the given folders."""

    # mounts map URL prefixes to folders, e.g. {"/three/": node_modules/three, "/web/": tests/web}; a path
    # that resolves outside its folder (.., %2e%2e, an absolute tail, a symlink out) is a 404

    def __init__(self, mounts: dict[str, Path | str]):
        self.mounts = {"/" + prefix.strip("/") + "/": Path(folder).resolve() for prefix, folder in mounts.items()}
        self._server: http.server.ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    def resolve(self, url_path: str) -> Path | None:
        """The file a request path maps to, or None when it lies outside every mount or is not a file."""
        path = unquote(urlsplit(url_path).path)
        for prefix, root in self.mounts.items():
            if path.startswith(prefix):
                target = (root / path[len(prefix):]).resolve()
                if target.is_relative_to(root) and target.is_file():
                    return target
                return None
        return None

    def __enter__(self) -> StaticServer:
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                self._answer(body=True)

            def do_HEAD(self):
                self._answer(body=False)

            def _answer(self, body: bool):
                target = server.resolve(self.path)
                if target is None:
                    self.send_error(404)
                    return
                data = target.read_bytes()
                self.send_response(200)
                self.send_header("Content-Type", MIME.get(target.suffix.lower(), "application/octet-stream"))
                self.send_header("Content-Length", str(len(data)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                if body:
                    self.wfile.write(data)

            def log_message(self, format, *args):  # quiet: the tests report what matters
                pass

        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="glb-static-server", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        """The base address, e.g. ``http://127.0.0.1:40123``."""
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def __exit__(self, *exc) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)


_playwright = None
_browser = None


def get_browser():
    """The shared headless Chromium, started on first use."""
    global _playwright, _browser
    if _browser is not None and _browser.is_connected():
        return _browser
    reason = browser_missing()
    if reason:
        raise RuntimeError(f"cannot render in a browser: {reason}")
    from playwright.sync_api import sync_playwright
    if _playwright is None:
        _playwright = sync_playwright().start()
        atexit.register(close_browser)
    _browser = _playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True)
    return _browser


def close_browser() -> None:
    """Close the shared browser and Playwright (safe to call twice; called at exit)."""
    global _playwright, _browser
    if _browser is not None:
        try:
            _browser.close()
        except Exception:  # already gone with its process
            pass
        _browser = None
    if _playwright is not None:
        _playwright.stop()
        _playwright = None


def _csv(values) -> str:
    """Numbers as the page reads them: comma-separated, shortest round-trip repr."""
    return ",".join(repr(float(v)) for v in values)


def frame_query(glb_url: str, time_s: float, camera_pose, yfov: float, aspect: float, znear: float, zfar: float,
                size: tuple[int, int], background, flat_color=None) -> str:
    """The query string frame.html reads (see tests/web/frame.js for the parameters)."""
    pose = np.asarray(camera_pose, dtype=float)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"camera_pose must be a finite 4x4 matrix, got shape {pose.shape}")
    w, h = (int(v) for v in size)
    params = {"glb": glb_url, "w": w, "h": h, "t": repr(float(time_s)), "bg": _csv(background),
              "fov": repr(float(yfov)), "aspect": repr(float(aspect)), "near": repr(float(znear)),
              "far": repr(float(zfar)), "pose": _csv(pose.reshape(-1))}  # row-major, as Matrix4.set takes it
    if flat_color is not None:
        params["flat"] = _csv(flat_color)
    return urlencode(params, safe="/,")


def render_glb(glb_path, time_s: float, camera_pose, yfov: float, aspect: float, znear: float, zfar: float,
               size: tuple[int, int] = (320, 240), background=(0.0, 0.0, 0.0), *, flat_color=None,
               info: bool = False, timeout: float = 60.0):
    """One three.js frame of ``glb_path`` at ``time_s`` as (h, w, 3) uint8, or (pixels, info) with ``info=True``."""
    # any page failure (load error, shader error, timeout) raises AssertionError with the page's console
    from PIL import Image

    glb_path = Path(glb_path).resolve()
    if not glb_path.is_file():
        raise FileNotFoundError(glb_path)
    w, h = (int(v) for v in size)
    log: list[str] = []
    mounts = {"/three/": THREE, "/web/": WEB, "/assets/": glb_path.parent}
    with StaticServer(mounts) as server:
        query = frame_query(f"/assets/{glb_path.name}", time_s, camera_pose, yfov, aspect, znear, zfar,
                            (w, h), background, flat_color)
        context = get_browser().new_context(viewport={"width": w, "height": h}, device_scale_factor=1)
        try:
            page = context.new_page()
            page.on("console", lambda m: log.append(f"console.{m.type}: {m.text}"))
            page.on("pageerror", lambda e: log.append(f"pageerror: {e}"))
            page.on("requestfailed", lambda r: log.append(f"request failed: {r.url} {r.failure}"))
            page.on("response", lambda r: r.status >= 400 and log.append(f"HTTP {r.status}: {r.url}"))
            try:
                page.goto(f"{server.url}/web/frame.html?{query}", timeout=timeout * 1000)
                page.wait_for_function("window.__frameReady === true || !!window.__frameError",
                                       timeout=timeout * 1000)
            except Exception as exc:  # Playwright's TimeoutError (or Error: the page went away)
                raise AssertionError(f"the page rendered nothing within {timeout:g} s ({exc.__class__.__name__})"
                                     + console_lines(log)) from None
            error = page.evaluate("window.__frameError")
            if error:
                raise AssertionError(f"the page failed: {error}" + console_lines(log))
            page_info = page.evaluate("window.__info")
            data_url = page.evaluate("document.getElementById('frame').toDataURL('image/png')")
        finally:
            context.close()
    png = base64.b64decode(data_url.split(",", 1)[1])
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert pixels.shape == (h, w, 3), f"canvas is {pixels.shape}, asked for {(h, w, 3)}" + console_lines(log)
    return (pixels, page_info) if info else pixels


def console_lines(log: list[str]) -> str:
    """The page's console lines, for an error message."""
    return ("\npage console:\n  " + "\n  ".join(log)) if log else "\n(page console empty)"


def silhouette(img: np.ndarray, background, tol: int = 8) -> np.ndarray:
    """Boolean (h, w) mask of pixels differing from ``background`` (sRGB floats 0..1) by more than ``tol``."""
    bg = np.floor(np.asarray(background, dtype=float) * 255.0 + 0.5).astype(np.int16)  # half up, as WebGL
    return (np.abs(np.asarray(img)[..., :3].astype(np.int16) - bg) > tol).any(axis=-1)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def open_viewer(url: str, query: str, size: tuple[int, int], timeout: float = 45.0, fail_on_error: bool = True):
    """(context, page, console log) with the live viewer open at ``url?query`` in a ``size`` (w, h) viewport and
    ready (its glb loaded, the hello in); ``fail_on_error`` False also returns a viewer that failed (its
    ``window.fapstream.error`` set), for a test that expects it to. The log keeps the console and HTTP errors."""
    log: list[str] = []
    context = get_browser().new_context(viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
    page = context.new_page()
    page.on("console", lambda m: log.append(f"console.{m.type}: {m.text}"))
    page.on("pageerror", lambda e: log.append(f"pageerror: {e}"))
    page.on("response", lambda r: r.status >= 400 and log.append(f"HTTP {r.status}: {r.url}"))
    try:
        page.goto(f"{url}?{query}", timeout=timeout * 1000)
        page.wait_for_function("window.fapstream && (window.fapstream.ready || window.fapstream.error)",
                               timeout=timeout * 1000)
    except Exception as exc:  # Playwright's TimeoutError
        context.close()
        raise AssertionError(f"the viewer was neither ready nor failed within {timeout:g} s "
                             f"({exc.__class__.__name__})" + console_lines(log)) from None
    error = page.evaluate("window.fapstream.error")
    if error and fail_on_error:
        context.close()
        raise AssertionError(f"the viewer failed: {error}" + console_lines(log))
    return context, page, log
