"""The browser harness (tests/browser.py, tests/web/frame.*) itself: a tiny .glb square with one morph target
that slides it sideways, animated 0 -> 1 over a second, rendered by three.js in headless Chromium. The
square's silhouette is also computed analytically with the OpenGL pinhole model from the same camera, so a
match proves the page uses pose, field of view and aspect exactly as OpenGL (and fapstream's renderer) do."""

from __future__ import annotations

import http.client
import time

import numpy as np
import pygltflib
import pytest
from browser import WEB, StaticServer, browser_missing, iou, render_glb, silhouette

SIZE = (320, 240)  # w, h: not square, so a swapped aspect shows
YFOV = 0.6
ASPECT = SIZE[0] / SIZE[1]
ZNEAR, ZFAR = 0.05, 50.0
BACKGROUND = (0.1, 0.2, 0.3)
HALF = 0.5  # the square spans [-HALF, HALF]^2 in the z = 0 plane
SLIDE = np.array([0.8, 0.0, 0.0])  # the morph target's displacement at weight 1
LIFT = np.array([0.0, 0.3, 0.0])  # the skinned variant's joint translation at t = 1


@pytest.fixture(scope="module")
def needs_browser():
    """Skip where Chromium, Playwright or three.js is absent."""
    reason = browser_missing()
    if reason:
        pytest.skip(reason)


def look_at(eye, target, up) -> np.ndarray:
    """OpenGL camera-to-world pose at ``eye`` looking at ``target`` (camera -Z forward, +Y up)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = eye - target
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, eye
    return pose


# off-axis, off-centre and slightly rolled, so a transposed, inverted or mirrored pose cannot pass
POSE = look_at(eye=(0.9, 0.5, 3.2), target=(0.3, 0.1, 0.0), up=(0.15, 1.0, 0.0))


def corners(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The square's corners (counter-clockwise seen from +Z), moved by ``offset``."""
    return np.array([[-HALF, -HALF, 0], [HALF, -HALF, 0], [HALF, HALF, 0], [-HALF, HALF, 0]], float) + offset


def project(points: np.ndarray) -> np.ndarray:
    """World points -> pixel coordinates (x right, y down from the top row), OpenGL pinhole model."""
    cam = (np.linalg.inv(POSE) @ np.c_[points, np.ones(len(points))].T).T[:, :3]
    assert (cam[:, 2] < -ZNEAR).all(), "the square must be in front of the camera"
    f = 1.0 / np.tan(YFOV / 2.0)
    x_ndc = f / ASPECT * cam[:, 0] / -cam[:, 2]
    y_ndc = f * cam[:, 1] / -cam[:, 2]
    w, h = SIZE
    return np.c_[(x_ndc + 1.0) / 2.0 * w, (1.0 - y_ndc) / 2.0 * h]


def expected_mask(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Pixels whose centres fall inside the projected square (what a rasteriser without AA covers)."""
    poly = project(corners(offset))
    w, h = SIZE
    px, py = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    sides = []
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        sides.append((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0))
    sides = np.stack(sides)
    return (sides > 0).all(axis=0) | (sides < 0).all(axis=0)


def centroid(mask: np.ndarray) -> np.ndarray:
    """Mean (x, y) pixel position of a mask."""
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def square_glb(path, skinned: bool = False):
    """Write a one-square .glb: morph target "slide" (+SLIDE), animation weight 0 at t=0 -> 1 at t=1, LINEAR;
    ``skinned`` adds a one-joint skin whose joint the same animation lifts by LIFT."""
    blob = bytearray()
    views, accessors = [], []

    def add(array, component, kind, target=None, minmax=False):
        while len(blob) % 4:
            blob.append(0)
        array = np.ascontiguousarray(array)
        views.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=array.nbytes, target=target))
        blob.extend(array.tobytes())
        count = array.shape[0]
        acc = pygltflib.Accessor(bufferView=len(views) - 1, componentType=component, count=count, type=kind)
        if minmax:
            flat = array.reshape(count, -1)
            acc.min, acc.max = flat.min(axis=0).tolist(), flat.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    F, U8, U16 = pygltflib.FLOAT, pygltflib.UNSIGNED_BYTE, pygltflib.UNSIGNED_SHORT
    verts = corners().astype(np.float32)
    attributes = pygltflib.Attributes(
        POSITION=add(verts, F, "VEC3", pygltflib.ARRAY_BUFFER, minmax=True),
        NORMAL=add(np.tile(np.float32([0, 0, 1]), (4, 1)), F, "VEC3", pygltflib.ARRAY_BUFFER))
    if skinned:
        attributes.JOINTS_0 = add(np.zeros((4, 4), np.uint8), U8, "VEC4", pygltflib.ARRAY_BUFFER)
        attributes.WEIGHTS_0 = add(np.tile(np.float32([1, 0, 0, 0]), (4, 1)), F, "VEC4", pygltflib.ARRAY_BUFFER)
    slide = add(np.tile(SLIDE.astype(np.float32), (4, 1)), F, "VEC3", pygltflib.ARRAY_BUFFER, minmax=True)
    indices = add(np.uint16([0, 1, 2, 0, 2, 3]), U16, "SCALAR", pygltflib.ELEMENT_ARRAY_BUFFER)
    times = add(np.float32([0.0, 1.0]), F, "SCALAR", minmax=True)
    weights = add(np.float32([0.0, 1.0]), F, "SCALAR")

    material = pygltflib.Material(doubleSided=True, pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=[0.9, 0.6, 0.3, 1.0], metallicFactor=0.0, roughnessFactor=0.8))
    mesh = pygltflib.Mesh(name="square", extras={"targetNames": ["slide"]}, weights=[0.0], primitives=[
        pygltflib.Primitive(attributes=attributes, indices=indices, material=0,
                            targets=[pygltflib.Attributes(POSITION=slide)])])
    nodes = [pygltflib.Node(name="square", mesh=0)]
    samplers = [pygltflib.AnimationSampler(input=times, output=weights, interpolation="LINEAR")]
    channels = [pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=0,
                                                                                             path="weights"))]
    skins = []
    if skinned:
        nodes[0].skin = 0
        nodes.append(pygltflib.Node(name="joint"))
        skins.append(pygltflib.Skin(joints=[1]))  # inverse bind matrices default to identity
        lift = add(np.stack([np.zeros(3), LIFT]).astype(np.float32), F, "VEC3")
        samplers.append(pygltflib.AnimationSampler(input=times, output=lift, interpolation="LINEAR"))
        channels.append(pygltflib.AnimationChannel(sampler=1, target=pygltflib.AnimationChannelTarget(
            node=1, path="translation")))

    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="fapstream test_browser_harness"),
        scene=0, scenes=[pygltflib.Scene(nodes=list(range(len(nodes))))], nodes=nodes, meshes=[mesh],
        materials=[material], skins=skins,
        animations=[pygltflib.Animation(name="slide", samplers=samplers, channels=channels)],
        accessors=accessors, bufferViews=views, buffers=[pygltflib.Buffer(byteLength=len(blob))])
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(path))
    return path


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    """The morph-only square .glb."""
    return square_glb(tmp_path_factory.mktemp("glb") / "square.glb")


@pytest.fixture(scope="module")
def first_frame(needs_browser, square):
    """(pixels, info) of the square at t = 0."""
    return render_glb(square, 0.0, POSE, YFOV, ASPECT, ZNEAR, ZFAR, size=SIZE, background=BACKGROUND, info=True)


def render(path, t, **kw):
    """The harness call every test makes, with this file's camera."""
    return render_glb(path, t, POSE, YFOV, ASPECT, ZNEAR, ZFAR, size=SIZE, background=BACKGROUND, **kw)


def test_first_frame_is_the_square_where_the_camera_looks(first_frame):
    img, _ = first_frame
    w, h = SIZE
    assert img.shape == (h, w, 3)
    assert img.dtype == np.uint8
    # the background comes out as the sRGB colour asked for (three.js colour management round-trips it)
    bg = np.floor(np.array(BACKGROUND) * 255 + 0.5)
    assert np.abs(img[0, 0].astype(int) - bg).max() <= 1, img[0, 0]
    mask = silhouette(img, BACKGROUND)
    want = expected_mask()
    assert 0.8 < mask.sum() / want.sum() < 1.2, (mask.sum(), want.sum())
    assert np.linalg.norm(centroid(mask) - centroid(want)) < 2.0
    assert iou(mask, want) >= 0.95
    # lit, not black: the mesh is clearly distinct from the background
    assert img[mask].mean() > 60


@pytest.mark.slow
def test_morph_target_moves_the_square_sideways(needs_browser, square, first_frame):
    still = silhouette(first_frame[0], BACKGROUND)
    moved = silhouette(render(square, 1.0), BACKGROUND)
    shift = centroid(moved) - centroid(still)
    want = centroid(expected_mask(SLIDE)) - centroid(expected_mask())
    assert shift[0] > 0.8 * want[0] > 10, (shift, want)  # to the right, as the target moves it
    assert iou(still, moved) < 0.6
    assert iou(moved, expected_mask(SLIDE)) >= 0.95
    # halfway: mixer.setTime lands on the LINEAR keyframe interpolation
    half = silhouette(render(square, 0.5), BACKGROUND)
    assert iou(half, expected_mask(SLIDE / 2)) >= 0.95


def test_info_counts_what_the_loader_kept(first_frame):
    _, info = first_frame
    assert info["meshes"] == 1
    assert info["morphTargets"] == 1
    assert info["morphTargetNames"] == ["slide"]
    assert info["skinnedMeshes"] == 0
    assert info["clips"] == 1
    assert info["tracks"] == 1
    assert info["duration"] == pytest.approx(1.0)


def test_skinned_square_follows_its_joint_and_its_morph(needs_browser, tmp_path):
    path = square_glb(tmp_path / "skinned.glb", skinned=True)
    img, info = render(path, 1.0, info=True)
    assert info["skinnedMeshes"] == 1
    assert info["bones"] == 1
    assert info["morphTargets"] == 1
    assert info["clips"] == 1
    assert info["tracks"] == 2
    assert iou(silhouette(img, BACKGROUND), expected_mask(SLIDE + LIFT)) >= 0.95


def test_flat_colour_draws_a_pure_silhouette(needs_browser, square, first_frame):
    img = render(square, 0.0, flat_color=(1.0, 1.0, 1.0))
    mask = silhouette(img, BACKGROUND)
    assert np.array_equal(mask, silhouette(first_frame[0], BACKGROUND))
    assert (img[mask] == 255).all()


def test_broken_glb_fails_with_the_load_error(needs_browser, tmp_path):
    path = tmp_path / "broken.glb"
    path.write_bytes(np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    start = time.monotonic()
    with pytest.raises(AssertionError, match="GLTFLoader could not load /assets/broken.glb"):
        render(path, 0.0, timeout=60)
    assert time.monotonic() - start < 30, "a load error must fail at once, not at the timeout"


def test_server_serves_only_its_folders(tmp_path):
    (tmp_path / "a.glb").write_bytes(b"glTF")
    with StaticServer({"/web/": WEB, "/assets/": tmp_path}) as server:
        host, port = server.url.removeprefix("http://").split(":")

        def get(path):
            conn = http.client.HTTPConnection(host, int(port), timeout=10)
            conn.request("GET", path)
            resp = conn.getresponse()
            resp.read()
            conn.close()
            return resp.status, resp.getheader("Content-Type")

        assert get("/web/frame.js") == (200, "text/javascript; charset=utf-8")
        assert get("/web/frame.html?x=1")[0] == 200
        assert get("/assets/a.glb") == (200, "model/gltf-binary")
        for outside in ("/web/../browser.py", "/web/%2e%2e/browser.py", "/assets/../", "/web/", "/browser.py",
                        "/assets/%2fetc%2fpasswd", "/web//etc/passwd"):
            assert get(outside)[0] == 404, outside
