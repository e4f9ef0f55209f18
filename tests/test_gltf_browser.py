"""The animated .glb plays in a real browser: three.js in headless Chromium loads it (quantised, the default; and
meshopt-compressed, with three.js's MeshoptDecoder), seeks to a frame with the head turned and the eyes closing,
and its face silhouette matches the player's own OpenGL frame."""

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


def _browser_against_player(tmp_path, spec: str, encoding: str = "quantized") -> None:
    """Play blink_turn on ``spec`` to a .glb in ``encoding``; three.js's frame where the head turns most must
    match the player's own frame (silhouette IoU), and show the turn."""
    bank = load_bank(spec)
    glb, twin, meshes = tmp_path / "clip.glb", tmp_path / "twin.glb", tmp_path / "clip.npz"
    play(SAMPLES / "blink_turn.fap", twin, PlayOptions(bank=spec, export_meshes=str(meshes)))
    if encoding != "quantized":
        play(SAMPLES / "blink_turn.fap", glb, PlayOptions(bank=spec, gltf_encoding=encoding))
    else:
        glb = twin
    asset = GltfFile(glb)
    i = _turned_frame(GltfFile(twin))  # read from the quantised twin: gltfpack compresses the rotations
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
    print(f"{spec} ({encoding}): frame {i}, browser vs player silhouette IoU {score:.4f}")
    assert score >= 0.97, f"browser vs player silhouette IoU {score:.3f}"
    # the frame is animated: the browser's face is the turned one, not the rest pose
    assert iou(b, still) < score - 0.02, (iou(b, still), score)


@pytest.mark.slow
@pytest.mark.parametrize("bank_fixture", ["head_spec", "ict_spec"])
def test_three_js_in_chromium_shows_the_players_face(tmp_path, request, bank_fixture):
    missing = browser_missing()
    if missing:
        pytest.skip(missing)
    _browser_against_player(tmp_path, request.getfixturevalue(bank_fixture))


@pytest.mark.slow
def test_three_js_plays_a_meshopt_clip_with_its_decoder(tmp_path):
    from fapstream.gltf.meshopt import _why_not, find_gltfpack

    missing = browser_missing()
    if missing:
        pytest.skip(missing)
    exe = find_gltfpack()
    if exe is None or _why_not(exe) is not None:
        pytest.skip("gltfpack is not installed or does not run (npm ci)")
    _browser_against_player(tmp_path, "default", "meshopt")


@pytest.fixture
def head_spec():
    return "default"


@pytest.fixture
def ict_spec(ict_dir):
    return f"ict:{ict_dir}"
