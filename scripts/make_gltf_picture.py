#!/usr/bin/env python
"""docs/img/gltf_browser.png: a frame of samples/blink_turn.fap as three.js shows the exported .glb in headless
Chromium (left) beside the player's own OpenGL frame (right), with the silhouettes' IoU in the title.

Needs what the browser test needs (Chromium, Playwright, ``npm ci``). Run from the repo root.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

BG = (0.16, 0.17, 0.19)
SIZE = (480, 368)


def main() -> None:
    """Render both frames and write the picture."""
    from browser import iou, render_glb, silhouette
    from test_gltf_browser import _turned_frame

    from fapstream.bank.sources import load_bank
    from fapstream.gltf.rebuild import GltfFile
    from fapstream.pipeline.options import PlayOptions
    from fapstream.pipeline.play import play
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings, save_png
    from fapstream.render.sheet import tile

    bank = load_bank("default")
    with tempfile.TemporaryDirectory() as tmp:
        glb, meshes = Path(tmp) / "clip.glb", Path(tmp) / "clip.npz"
        play(ROOT / "samples" / "blink_turn.fap", glb, PlayOptions(export_meshes=str(meshes)))
        i = _turned_frame(GltfFile(glb))
        with np.load(meshes) as z:
            mesh = z["positions"][i]
        settings = RenderSettings(width=SIZE[0], height=SIZE[1], background=BG)
        with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, framing_vertices(bank)) as r:
            ours, cam = r.render(mesh), r.camera
        theirs = render_glb(glb, i / 25.0, cam.pose, cam.yfov, cam.aspect, cam.znear, cam.zfar, size=SIZE,
                            background=BG)
    score = iou(silhouette(ours, BG), silhouette(theirs, BG))
    out = ROOT / "docs" / "img" / "gltf_browser.png"
    save_png(tile([theirs, ours], [f"three.js in Chromium, frame {i} (IoU {score:.3f})", "fapstream (OpenGL)"],
                  columns=2), out)
    print(f"wrote {out}: frame {i}, silhouette IoU {score:.3f}")


if __name__ == "__main__":
    main()
