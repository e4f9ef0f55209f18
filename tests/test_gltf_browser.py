"""The animated .glb plays in a real browser: three.js in headless Chromium loads it, seeks to a frame with the
head turned and the eyes closing, and its face silhouette matches the player's own OpenGL frame."""

import numpy as np
import pytest
from browser import browser_missing, iou, render_glb, silhouette
from test_gltf import SAMPLES

from fapstream.bank.sources import load_bank
from fapstream.gltf.rebuild import GltfFile
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.play import play
from fapstream.pipeline.prepare import framing_vertices
from fapstream.render import Renderer, RenderSettings

BG = (0.0, 0.55, 0.0)  # no face part is this green
SIZE = (320, 240)


def _turned_frame(glb: GltfFile) -> int:
    """The keyframe where the head joint turns furthest from rest."""
    g = glb.gltf
    head = next(i for i, n in enumerate(g.nodes) if n.name == "head")
    ch = next(c for c in g.animations[0].channels if c.target.node == head and c.target.path == "rotation")
    q = glb.read(g.animations[0].samplers[ch.sampler].output)
    return int(np.argmin(np.abs(q[:, 3])))


@pytest.mark.slow
@pytest.mark.parametrize("bank_fixture", ["head_spec", "ict_spec"])
def test_three_js_in_chromium_shows_the_players_face(tmp_path, request, bank_fixture):
    missing = browser_missing()
    if missing:
        pytest.skip(missing)
    spec = request.getfixturevalue(bank_fixture)
    bank = load_bank(spec)
    glb, meshes = tmp_path / "clip.glb", tmp_path / "clip.npz"
    play(SAMPLES / "blink_turn.fap", glb, PlayOptions(bank=spec, export_meshes=str(meshes)))
    asset = GltfFile(glb)
    i = _turned_frame(asset)
    with np.load(meshes) as z:
        mesh_i = z["positions"][i]
    settings = RenderSettings(width=SIZE[0], height=SIZE[1], background=BG)
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, framing_vertices(bank)) as r:
        ours = r.render(mesh_i)
        rest = r.render(bank.neutral)
        cam = r.camera
    fps = asset.gltf.asset.extras["fapstream"]["fps"]
    theirs, info = render_glb(glb, i / fps, cam.pose, cam.yfov, cam.aspect, cam.znear, cam.zfar, size=SIZE,
                              background=BG, flat_color=(1.0, 1.0, 1.0), info=True)
    assert info["morphTargets"] == len(asset.target_names()), info
    assert info["skinnedMeshes"] >= 1, info
    assert info["clips"] == 1
    assert info["morphTargetNames"] == asset.target_names()
    a, b, still = silhouette(ours, BG), silhouette(theirs, BG), silhouette(rest, BG)
    assert b.mean() > 0.05, "the browser drew (almost) nothing"
    assert not b.all(), "the browser's canvas is covered"
    score = iou(a, b)
    print(f"{spec}: frame {i}, browser vs player silhouette IoU {score:.4f}")
    assert score >= 0.97, f"browser vs player silhouette IoU {score:.3f}"
    # the frame is animated: the browser's face is the turned one, not the rest pose
    assert iou(b, still) < score - 0.02, (iou(b, still), score)


@pytest.fixture
def head_spec():
    return "default"


@pytest.fixture
def ict_spec(ict_dir):
    return f"ict:{ict_dir}"
