"""A user's avatar in the live viewer (``fapplay serve samples/smile.fap --bank AVATAR``), and ARKit-52 weights to
viewers that ask (``/ws?weights=arkit``).

The avatar is tests/avatars.py's held-out glTF (another face, vertex order and node chain than any in the repo);
its bank is built from its true FP vertices (a YAML FP map), not from an FP finder, and served as a bank file
that remembers the avatar's path. In real headless Chromium the page loads the avatar file itself from
/bank.glb, frames it as fapstream's renderer does (silhouettes compared), and its morph target influences, read
from the page by target name, are the server's solved weights of the drawn frame; between a neutral and a smile
frame the pixels change where the mouth is. Without a browser: ARKit viewers get the 52 names in every frame
(directly on the avatar's ARKit entries, through the fitted ICT mapping on the built-in head); a ``.gltf`` avatar
is served packed as one ``.glb``; an avatar file gone or changed after the server started is a one-line error
from /bank.glb and the server goes on.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from avatars import write_avatar
from browser import (
    browser_missing,
    canvas_pixels,
    console_lines,
    iou,
    open_viewer,
    silhouette,
    skip_unless_live_viewer,
)
from live_server import Viewer, ws_url

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
SMILE = ROOT / "samples" / "smile.fap"
SIZE = (320, 240)
BG = (0.0, 1.0, 0.0)  # ?bg=00ff00: no part of the face is this green
NEUTRAL = (73, 74, 0, 1)  # smile.fap frames (looping) whose FAPs are at most 1 % of the smile's
SMILING = tuple(range(22, 53))  # the smile held
INFLUENCE_TOL = 1e-4  # the frames' weights are rounded to 1e-4
MOUTH_FPS = ("8.1", "8.2", "8.3", "8.4", "2.2", "2.3")  # lip midpoints and corners


def _needs_aiohttp():
    pytest.importorskip("aiohttp")


def _avatar_bank(folder: Path, fmt: str = "glb"):
    """(test avatar, bank, bank file) of a held-out avatar whose bank is built from its true FP vertices."""
    from fapstream.bank.bank import build_bank
    from fapstream.importers.avatar import load_avatar_rig

    a = write_avatar(folder, fmt)
    fp = folder / f"{fmt}_fp.yaml"
    fp.write_text("fp:\n" + "".join(f'  "{k}": {v}\n' for k, v in sorted(a.fp_vertex.items())))
    bank = build_bank(load_avatar_rig(a.path, fp_map=fp), "rig")
    path = folder / f"{fmt}.npz"
    bank.save(path)
    return a, bank, path


@pytest.fixture(scope="module")
def avatars(tmp_path_factory):
    """fmt -> (test avatar, bank, bank file), built when first asked."""
    folder = tmp_path_factory.mktemp("live_avatar")
    cache: dict = {}

    def get(fmt: str):
        if fmt not in cache:
            cache[fmt] = _avatar_bank(folder, fmt)
        return cache[fmt]
    return get


@pytest.fixture(scope="module")
def glb_avatar(avatars):
    return avatars("glb")


def _get(url: str) -> tuple[int, bytes, str | None]:
    """(status, body, Content-Type) of a GET (plain urllib: Playwright's sync API holds this thread's event loop)."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url, timeout=60) as r:
            return r.status, r.read(), r.headers.get("Content-Type")
    except urllib.error.HTTPError as e:
        return e.code, e.read(), e.headers.get("Content-Type")


PAUSE_AT = """([wanted, ms]) => new Promise((done, fail) => {
  // after each drawing (the viewer's loop runs first in every animation frame): pause once one of the wanted
  // source frames is on the canvas, so it stays there
  const t0 = performance.now();
  const check = () => {
    const f = window.fapstream;
    if (wanted.includes(f.sourceFrame)) { document.getElementById('play').click(); done(f.frame); return; }
    if (performance.now() - t0 > ms) { fail(new Error(`drew none of ${wanted} (last ${f.sourceFrame})`)); return; }
    requestAnimationFrame(check);
  };
  requestAnimationFrame(check);
})"""


def _paused_at(page, wanted, log) -> tuple[int, np.ndarray, dict]:
    """Pause the page when it draws one of the ``wanted`` source frames: (its frame number, the canvas, the morph
    influences by glTF mesh and target name); then play again."""
    try:
        n = page.evaluate(PAUSE_AT, [list(wanted), 60_000])
    except Exception as exc:  # Playwright's Error, with the page's message
        raise AssertionError(f"the page never paused: {exc}" + console_lines(log)) from None
    img = canvas_pixels(page)
    morphs = page.evaluate("window.fapstream.morphs()")
    assert page.evaluate("window.fapstream.frame") == n, "a paused page drew another frame"
    page.evaluate("document.getElementById('play').click()")
    return n, img, morphs


def _expected_influences(bank, frame: dict) -> dict[str, float]:
    """Target name -> weight of a frame message on the avatar's file, by the bank's recipes (an entry moves the
    targets its recipe names; every other target is 0), the test's own reading of the names."""
    w = np.asarray(frame["weights"], float)
    assert w.shape == (1, bank.K), w.shape
    out: dict[str, float] = {}
    for k, label in enumerate(bank.labels):
        for target, c in bank.recipes.get(label, {label: 1.0}).items():
            out[target] = out.get(target, 0.0) + c * w[0, k]
    return out


def _check_influences(bank, frame: dict, morphs: dict, what: str) -> dict[str, float]:
    """The face mesh's influences (by target index: the importer's table names them, as a VRM 0.x file's own
    names are only its expressions') and every other driven mesh's named ones against the frame's weights; returns
    the face's influences by target name."""
    expected = _expected_influences(bank, frame)
    meta = bank.meta["rig_meta"]
    face = str(meta["face_mesh"])
    assert face in morphs, f"{what}: the page drives meshes {sorted(morphs)}, not the face mesh {face}"
    page = morphs[face]["influences"]
    assert len(page) == len(meta["targets"]), (len(page), len(meta["targets"]))
    by_name, worst = {}, 0.0
    for row in meta["targets"]:
        keys = [n for n in (row["name"], row.get("canonical")) if n in expected]
        want = expected[keys[0]] if keys else 0.0
        by_name[row.get("canonical") or row["name"]] = page[row["index"]]
        worst = max(worst, abs(page[row["index"]] - want))
    for mesh, m in morphs.items():
        if mesh != face:  # the teeth's jawOpen ...: the face target of the same name
            worst = max([worst] + [abs(v - expected[n]) for n, v in zip(m["names"], m["influences"], strict=True)
                                   if n in expected])
    assert worst <= INFLUENCE_TOL, f"{what}: page influences differ from the frame's weights by {worst:.2e}"
    return by_name


def _project(cam, points: np.ndarray) -> np.ndarray:
    """(n, 2) pixel (column, row) of world points through an OpenGL camera view."""
    p = np.c_[points, np.ones(len(points))] @ np.linalg.inv(np.asarray(cam.pose, float)).T
    f = 1.0 / np.tan(cam.yfov / 2)
    x, y = f / cam.aspect * p[:, 0] / -p[:, 2], f * p[:, 1] / -p[:, 2]
    return np.c_[(x + 1) / 2 * SIZE[0], (1 - y) / 2 * SIZE[1]]


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["glb", "vrm0", "vrm1"])  # vrm0 faces -z; vrm1 is skinned to Head and Neck
def test_the_viewer_shows_the_avatar_driven_live_by_a_fap_stream(fmt, avatars, tmp_path):
    skip_unless_live_viewer()
    from live_server import running_server
    from PIL import Image

    from fapstream.bank.posed import frame_positions
    from fapstream.pipeline.options import PlayOptions
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    avatar, bank, bank_path = avatars(fmt)
    # the glb served as it is (its FPs found on it), the others through banks built from their true FPs
    word = str(avatar.path) if fmt == "glb" else str(bank_path)
    settings = RenderSettings(width=SIZE[0], height=SIZE[1], background=BG, shading="fast")
    with running_server(str(SMILE), PlayOptions(bank=word), loop=True) as srv:
        listener = Viewer(ws_url(srv.url))
        listener.start()
        assert listener.connected.wait(60) and listener.hello is not None, listener.error
        assert listener.hello["avatar"]["file"] == avatar.path.name
        context, page, log = open_viewer(srv.url, f"bg=00ff00&overlay=0&aa=0&w={SIZE[0]}&h={SIZE[1]}", SIZE,
                                         timeout=90.0)
        try:
            rest_n, rest_img, rest_morphs = _paused_at(page, NEUTRAL, log)
            smile_n, smile_img, smile_morphs = _paused_at(page, SMILING, log)
        finally:
            context.close()
            listener.stop()
    Image.fromarray(np.concatenate([rest_img, smile_img], axis=1)).save(tmp_path / "neutral_smile.png")
    rest_msg, smile_msg = listener.by_number.get(rest_n), listener.by_number.get(smile_n)
    assert rest_msg is not None and smile_msg is not None, f"the /ws client missed frame {rest_n} or {smile_n}"

    # the page's influences are the drawn frame's weights on the file's own targets
    assert max(_check_influences(bank, rest_msg, rest_morphs, f"neutral frame {rest_n}").values()) < 0.05
    smiling = _check_influences(bank, smile_msg, smile_morphs, f"smile frame {smile_n}")
    assert smiling["mouthSmileLeft"] > 0.3 and smiling["mouthSmileRight"] > 0.3, smiling

    # framed as fapstream's renderer frames the avatar bank (the head at standing height, in metres), and the
    # shape the page draws is the player's mesh of the same frame
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, framing_vertices(bank)) as r:
        cam = r.camera
        ours = {n: r.render(frame_positions(bank, np.asarray(m["weights"]), np.asarray(m["head"]),
                                            np.asarray(m["eyes"]), np.asarray(m["thrust"])))
                for n, m in ((rest_n, rest_msg), (smile_n, smile_msg))}
    assert 1.4 < cam.target[1] < 1.8, f"the framed head's centre is {cam.target[1]:.2f} m up"
    scores = []
    for n, img in ((rest_n, rest_img), (smile_n, smile_img)):
        face = silhouette(img, BG)
        assert 0.1 < face.mean() < 0.9, f"frame {n}: the page's face covers {face.mean():.2f} of the canvas"
        scores.append(iou(silhouette(ours[n], BG), face))
        assert scores[-1] >= 0.95, f"frame {n}: page vs player silhouette IoU {scores[-1]:.3f}"

    # the pixels that change between the neutral and the smile frame are the mouth's
    mouth = np.asarray([bank.neutral[bank.fp_vertex[bank.fp_ids.index(p)]] for p in MOUTH_FPS])
    (c0, r0), (c1, r1) = _project(cam, mouth).min(axis=0), _project(cam, mouth).max(axis=0)
    pad = 0.5 * (r1 - r0) + 3
    box = np.zeros(SIZE[::-1], bool)
    box[int(max(r0 - pad, 0)):int(r1 + pad) + 1, int(max(c0 - pad, 0)):int(c1 + pad) + 1] = True
    changed = (np.abs(smile_img.astype(np.int16) - rest_img.astype(np.int16)) > 12).any(axis=-1)
    inside, outside = changed[box].mean(), changed[~box].mean()
    print(f"{fmt}: frames {rest_n} (neutral) and {smile_n} (smile); IoU page vs player {scores[0]:.4f}, "
          f"{scores[1]:.4f}; changed pixels: mouth box {inside:.3f}, elsewhere {outside:.4f}; picture "
          f"{tmp_path / 'neutral_smile.png'}")
    assert inside > 0.15, f"only {inside:.3f} of the mouth's pixels changed from neutral to smile"
    assert inside > 5 * outside, f"the mouth box changed {inside:.3f}, the rest of the picture {outside:.4f}"


@pytest.mark.slow
@pytest.mark.parametrize("which", ["avatar", "default"])
def test_a_viewer_asking_for_arkit_weights_gets_52_names_per_frame(which, glb_avatar):
    _needs_aiohttp()
    from live_server import running_server

    from fapstream.arkit import ARKIT_NAMES
    from fapstream.pipeline.options import PlayOptions

    avatar, bank, bank_path = glb_avatar
    word = str(bank_path) if which == "avatar" else "default"
    with running_server(str(SMILE), PlayOptions(bank=word), loop=True) as srv:
        plain, arkit = Viewer(ws_url(srv.url)), Viewer(ws_url(srv.url, query="?weights=arkit"))
        plain.start(), arkit.start()
        try:
            assert arkit.connected.wait(60) and arkit.hello is not None, arkit.error
            arkit.wait(80)
        finally:
            arkit.stop(), plain.stop()
    info = arkit.hello["arkit"]
    assert info["names"] == list(ARKIT_NAMES) and len(info["names"]) == 52
    assert ("fitted" in info["source"] and "ict@rig" in info["source"]) == (which == "default"), info["source"]
    frames = sorted(arkit.by_number.values(), key=lambda f: f["frame"])
    assert len(frames) >= 80
    for f in frames:
        a = f["arkit"]
        assert list(a["weights"]) == list(ARKIT_NAMES), f["frame"]
        assert all(0.0 <= v <= 1.0 for v in a["weights"].values()), f["frame"]
        assert np.shape(a["head"]) == (3,) and np.shape(a["eyes"]) == (2, 3)
    assert plain.frames and all("arkit" not in f for f in plain.frames), "a plain viewer got ARKit weights"
    smile = max(f["arkit"]["weights"]["mouthSmileLeft"] for f in frames)
    rest = min(f["arkit"]["weights"]["mouthSmileLeft"] for f in frames)
    print(f"{which}: {info['source']}; mouthSmileLeft {rest:.3f} .. {smile:.3f} over {len(frames)} frames")
    assert smile > 0.3 and rest < 0.05, (rest, smile)
    if which == "avatar":  # directly: each ARKit entry's solved weight, by name
        for f in frames:
            w = np.asarray(f["weights"])[0]
            for k, label in enumerate(bank.labels):
                if label in ARKIT_NAMES:
                    assert abs(f["arkit"]["weights"][label] - min(max(w[k], 0.0), 1.0)) <= INFLUENCE_TOL


@pytest.mark.slow
def test_weights_other_than_arkit_are_refused_in_one_line():
    _needs_aiohttp()
    from live_server import running_server

    with running_server() as srv:
        status, body, _ = _get(srv.url + "ws?weights=blendshapes")
    text = body.decode()
    assert status == 400 and text.count("\n") == 1 and "expected weights=arkit" in text, (status, text)


@pytest.mark.slow
def test_a_gltf_avatar_is_served_as_one_glb(tmp_path):
    """A .gltf with its .bin and a data: URI buffer: /bank.glb is one .glb whose meshes load as the bank's."""
    _needs_aiohttp()
    from live_server import running_server

    from fapstream.importers.avatar import load_avatar_rig
    from fapstream.pipeline.options import PlayOptions

    avatar, bank, bank_path = _avatar_bank(tmp_path, "gltf")
    with running_server(None, PlayOptions(bank=str(bank_path))) as srv:
        status, data, kind = _get(srv.url + "bank.glb")
    assert status == 200 and kind == "model/gltf-binary", (status, kind)
    magic, version, length = struct.unpack("<4sII", data[:12])
    assert (magic, version, length) == (b"glTF", 2, len(data))
    n = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20:20 + n])
    assert len(doc["buffers"]) == 1 and "uri" not in doc["buffers"][0]
    served = tmp_path / "served.glb"
    served.write_bytes(data)
    rig = load_avatar_rig(served, fp_map={p: int(v) for p, v in zip(bank.fp_ids, bank.fp_vertex, strict=True)})
    assert rig.neutral.shape == bank.neutral.shape and np.abs(rig.neutral - bank.neutral).max() < 1e-9
    for k, label in enumerate(bank.labels):  # a rig bank: each entry one target of the file
        assert np.abs(rig.targets[label] - bank.disp[k]).max() < 1e-9, label


@pytest.mark.slow
def test_an_avatar_file_changed_or_gone_after_the_start_is_one_line_and_the_server_stays_up(tmp_path):
    _needs_aiohttp()
    from live_server import running_server

    from fapstream.pipeline.options import PlayOptions

    avatar, bank, bank_path = _avatar_bank(tmp_path)
    original = avatar.path.read_bytes()
    with running_server(None, PlayOptions(bank=str(bank_path))) as srv:
        status, body, _ = _get(srv.url + "bank.glb")
        assert status == 200 and body == original  # the file itself
        with open(avatar.path, "ab") as fh:  # edited meanwhile
            fh.write(b"    ")
        changed = _get(srv.url + "bank.glb")
        os.remove(avatar.path)
        gone = _get(srv.url + "bank.glb")
        stats = _get(srv.url + "stats")
        page_error = None
        if browser_missing() is None:  # the page says the same line
            context, page, log = open_viewer(srv.url, "overlay=0", SIZE, timeout=90.0, fail_on_error=False)
            page_error = page.evaluate("window.fapstream.error")
            context.close()
            assert "no such avatar file" in (page_error or ""), page_error
        viewer = Viewer(ws_url(srv.url))
        viewer.start()
        assert viewer.connected.wait(30), viewer.error
        viewer.stop()
    for (status, body, _), code, words in ((changed, 409, "changed since the server started"),
                                           (gone, 404, "no such avatar file")):
        text = body.decode()
        assert status == code and text.count("\n") == 1 and words in text and str(avatar.path) in text, (status, text)
    assert stats[0] == 200 and json.loads(stats[1])["errors"] == 2
    print(f"404: {gone[1].decode().strip()}\npage: {page_error}")
    assert viewer.hello["type"] == "hello" and viewer.hello["avatar"]["file"] == avatar.path.name
