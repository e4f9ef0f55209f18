"""The Renderer on the default GL platform: pictures, parts, options, errors and lifecycle."""

import numpy as np
import pytest

from fapstream.errors import ConfigError, RenderError
from fapstream.render import CameraSettings, Renderer, RenderSettings, selected_platform
from fapstream.render.materials import DEFAULT_MATERIALS
from fapstream.testing import WobbleSource, parts_mesh, sphere_mesh

SMALL = RenderSettings(width=128, height=96)


def bg_pixel(settings):
    return np.round(np.array(settings.background) * 255).astype(int)


def pixel_of(view, point, width, height):
    """(row, col) where a world point lands in the picture."""
    p = np.linalg.inv(view.pose) @ np.append(point, 1.0)
    t = np.tan(view.yfov / 2)
    x, y = p[0] / (-p[2] * t * view.aspect), p[1] / (-p[2] * t)
    return int((1 - y) / 2 * height), int((1 + x) / 2 * width)


def test_sphere_renders_lit_on_the_background():
    faces, verts = sphere_mesh(3)
    with Renderer(faces, verts, settings=SMALL) as r:
        img = r.render(verts)
        assert r.size == (128, 96)
        assert r.platform == selected_platform()
    assert img.shape == (96, 128, 3)
    assert img.dtype == np.uint8
    for corner in (img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]):
        np.testing.assert_array_equal(corner, bg_pixel(SMALL))
    mask = (img != bg_pixel(SMALL)).any(axis=2)
    ys, xs = np.nonzero(mask)
    assert abs(xs.mean() - 63.5) < 1.5
    assert abs(ys.mean() - 47.5) < 1.5  # centred
    assert ys.max() - ys.min() > 0.8 * 96  # auto framing fills most of the height
    centre = img[48, 64].astype(int)
    assert centre[0] > centre[1] > centre[2]  # skin is warm
    # the key light is high on the left: the upper-left of the ball is brighter than the lower-right
    assert img[30, 48].astype(int).sum() > img[66, 80].astype(int).sum() + 60


def test_rendering_is_deterministic_and_follows_the_positions():
    faces, verts = sphere_mesh(3)
    src = WobbleSource(verts, 20)
    with Renderer(faces, verts, settings=SMALL) as r:
        a = r.render(src.positions(3))
        b = r.render(src.positions(9))
        c = r.render(src.positions(3))
    np.testing.assert_array_equal(a, c)
    assert (a != b).any(axis=2).mean() > 0.02


def test_parts_get_their_materials_and_hidden_parts_are_not_drawn():
    names = ("skin", "mouth", "sclera", "pupil", "cornea", "earring")
    faces, verts, part = parts_mesh(names, columns=3)
    with Renderer(faces, verts, part, names, settings=RenderSettings(width=192, height=128, shading="fast")) as r:
        assert [p.name for p in r._parts] == ["skin", "mouth", "sclera", "pupil", "earring"]
    with Renderer(faces, verts, part, names, settings=RenderSettings(width=192, height=128)) as r:
        img = r.render(verts).astype(int)
        # the skin shading draws the hidden cornea's glint, after every other part
        assert [p.name for p in r._parts] == ["skin", "mouth", "sclera", "pupil", "earring", "cornea"]
        view = r.camera
    centres = {}
    for k, name in enumerate(names):
        ball = verts[np.unique(faces[part == k])].mean(axis=0) + np.array([0.0, 0.0, 0.42])  # front pole
        centres[name] = img[pixel_of(view, ball, 192, 128)]
    lum = {k: v.sum() for k, v in centres.items()}
    assert lum["mouth"] < lum["skin"] / 2.5
    assert lum["pupil"] < lum["skin"] / 4
    assert centres["mouth"][0] > centres["mouth"][2]  # dark red
    assert lum["sclera"] > lum["skin"]
    np.testing.assert_array_equal(centres["cornea"], bg_pixel(RenderSettings()))  # no surface, only its glint
    np.testing.assert_allclose(centres["earring"], centres["skin"], atol=8)  # unknown names render as skin


def test_material_override_changes_the_colour():
    faces, verts = sphere_mesh(2)
    s = SMALL.with_(materials={"skin": {"color": (0.1, 0.3, 0.9)}})
    with Renderer(faces, verts, settings=s) as r:
        c = r.render(verts)[48, 64].astype(int)
    assert c[2] > c[1] > c[0]


def test_options_msaa_pbr_culling_and_lights_all_render():
    faces, verts = sphere_mesh(3)
    images = {}
    for name, s in {"plain": SMALL, "msaa": SMALL.with_(msaa=4), "pbr": SMALL.with_(shading="pbr"),
                    "two-sided": SMALL.with_(cull_back_faces=False), "head": SMALL.with_(lights="headlight"),
                    "angle": SMALL.with_(normals="angle"),
                    "side": SMALL.with_(camera=CameraSettings(yaw_deg=90, fov_deg=40))}.items():
        with Renderer(faces, verts, settings=s) as r:
            images[name] = r.render(verts).astype(int)
    edge = np.abs(images["msaa"] - images["plain"]).max(axis=2) > 0
    assert 0 < edge.mean() < 0.1  # MSAA changes only the silhouette
    assert 0.1 < np.abs(images["pbr"] - images["plain"]).mean() < 4  # pyrender's shader looks much the same
    assert np.abs(images["head"] - images["plain"]).mean() > 4
    assert np.abs(images["two-sided"] - images["plain"]).max() <= 1  # a closed ball looks the same
    assert np.abs(images["angle"] - images["plain"]).max() <= 3


def test_frame_vertices_zoom_in():
    faces, verts = sphere_mesh(3)
    with Renderer(faces, verts, settings=SMALL, frame_vertices=verts[:, 2] > 0.8) as r:
        img = r.render(verts)
        assert r.camera.target[2] > 0.8
    covered = (img != bg_pixel(SMALL)).any(axis=2)
    assert covered[10:-10, 20:-20].all()
    assert covered.mean() > 0.8  # the front cap fills the picture


def test_one_renderer_per_process_and_close_is_reliable():
    faces, verts = sphere_mesh(1)
    r = Renderer(faces, verts, settings=SMALL)
    try:
        with pytest.raises(RenderError, match="already open in this process"):
            Renderer(faces, verts, settings=SMALL)
    finally:
        r.close()
    r.close()  # twice is fine
    assert r.closed
    with pytest.raises(RenderError, match="closed"):
        r.render(verts)
    with Renderer(faces, verts, settings=SMALL) as again:  # the slot is free again
        again.render(verts)
    # a renderer dropped without close() frees the slot through its finaliser
    Renderer(faces, verts, settings=SMALL)
    import gc

    gc.collect()
    with Renderer(faces, verts, settings=SMALL):
        pass


def test_errors_are_clear():
    faces, verts = sphere_mesh(1)
    with pytest.raises(ConfigError, match="size 130x96"):
        Renderer(faces, verts, settings=RenderSettings(width=130, height=96))
    with pytest.raises(ConfigError, match="face indices"):
        Renderer(faces + 1000, verts, settings=SMALL)
    with pytest.raises(ConfigError, match="face_part"):
        Renderer(faces, verts, np.zeros(3, int), settings=SMALL)
    with pytest.raises(ConfigError, match="part_names"):
        Renderer(faces, verts, np.full(len(faces), 2), ("skin",), settings=SMALL)
    with pytest.raises(ConfigError, match="nothing to draw"):
        Renderer(faces, verts, None, ("cornea",), settings=SMALL)
    other = "osmesa" if selected_platform() == "egl" else "egl"
    if selected_platform() is not None:
        with pytest.raises(RenderError, match="already initialised"):
            Renderer(faces, verts, settings=SMALL.with_(gl=other))
    with Renderer(faces, verts, settings=SMALL) as r:
        with pytest.raises(ConfigError, match=r"positions must be \(42, 3\)"):
            r.render(verts[:-1])
        bad = verts.copy()
        bad[3] = np.nan
        with pytest.raises(RenderError, match="NaN"):
            r.render(bad)


def test_default_materials_cover_every_rig_part():
    from fapstream.face.rig import PART_NAMES

    assert set(PART_NAMES) <= set(DEFAULT_MATERIALS)


def test_inconsistent_winding_is_reported(caplog):
    faces, verts = sphere_mesh(2)
    flipped = faces.copy()
    flipped[::7] = flipped[::7, ::-1]
    with caplog.at_level("WARNING", logger="fapstream.render"):
        with Renderer(faces, verts, settings=SMALL):
            pass
        assert "not wound consistently" not in caplog.text
        with Renderer(flipped, verts, settings=SMALL):
            pass
    assert "not wound consistently" in caplog.text
