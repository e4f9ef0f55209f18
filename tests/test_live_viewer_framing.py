"""The live viewer's own framing, in real headless Chromium: at its default size (the page fills the window,
nothing set from Python) it shows the whole head with a margin, top of the skull and hair included, as
fapstream's renderer frames the same face at the same aspect; a resized window is framed again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from browser import canvas_pixels, get_browser, iou, silhouette, skip_unless_live_viewer

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
BG = (0.0, 1.0, 0.0)  # ?bg=00ff00: no part of the face is this green


@pytest.fixture(autouse=True)
def _needs_browser_and_aiohttp():
    skip_unless_live_viewer()


def _player(bank, size) -> np.ndarray:
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    settings = RenderSettings(width=size[0], height=size[1], background=BG, shading="fast")
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, framing_vertices(bank)) as r:
        return r.render(bank.neutral)


@pytest.mark.parametrize("bank_word", ["default", "ict"])
def test_the_viewer_frames_the_whole_head_like_the_player(bank_word):
    from live_server import running_server

    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.options import PlayOptions

    bank = load_bank(bank_word)
    sizes = [(640, 480), (480, 640)]  # landscape, then the same window turned portrait
    ours = {s: _player(bank, s) for s in sizes}
    with running_server(options=PlayOptions(bank=bank_word)) as srv:
        context = get_browser().new_context(viewport={"width": sizes[0][0], "height": sizes[0][1]},
                                            device_scale_factor=1)
        try:
            page = context.new_page()
            page.goto(f"{srv.url}?bg=00ff00&overlay=0&aa=0", timeout=60_000)
            page.wait_for_function("window.fapstream && (window.fapstream.ready || window.fapstream.error)",
                                   timeout=60_000)
            assert page.evaluate("window.fapstream.error") is None
            pages = {sizes[0]: canvas_pixels(page)}
            page.set_viewport_size({"width": sizes[1][0], "height": sizes[1][1]})
            page.wait_for_function(f"document.getElementById('view').width === {sizes[1][0]}", timeout=10_000)
            pages[sizes[1]] = canvas_pixels(page)
        finally:
            context.close()
    for size in sizes:
        theirs = pages[size]
        assert theirs.shape == (size[1], size[0], 3), theirs.shape
        face = silhouette(theirs, BG)
        rows = np.flatnonzero(face.any(axis=1))
        cols = np.flatnonzero(face.any(axis=0))
        # the top of the head is in the picture, with room above it, and so are both ears
        assert rows[0] >= 0.03 * size[1], f"{bank_word} {size}: the head starts at row {rows[0]}"
        assert cols[0] >= 0.02 * size[0] and cols[-1] <= 0.98 * size[0], f"{bank_word} {size}: cols {cols[[0, -1]]}"
        score = iou(silhouette(ours[size], BG), face)
        assert score >= 0.95, f"{bank_word} {size}: page vs player silhouette IoU {score:.3f}"
