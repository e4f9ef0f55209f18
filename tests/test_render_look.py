"""The skin look (shading="skin", the default): per-part look uniforms, wrapped diffuse, baked ambient occlusion
(groups, glint parts, the cache), the cornea's glint, the light rig's tables, and the old lean look kept."""

import logging

import numpy as np
import pytest

from fapstream.errors import ConfigError
from fapstream.render import Renderer, RenderSettings, ao
from fapstream.render.lights import HEMISPHERE, PRESETS
from fapstream.render.materials import DEFAULT_MATERIALS, Material, material_for
from fapstream.render.settings import LIGHT_PRESETS, SHADINGS
from fapstream.testing import sphere_mesh

SMALL = RenderSettings(width=128, height=96)


def _nested(names_radii, subdivisions=3):
    """Concentric spheres, one part each: (faces, vertices, face_part, part names)."""
    faces, verts, part = [], [], []
    n = 0
    for k, (_, radius) in enumerate(names_radii):
        f, v = sphere_mesh(subdivisions, radius=radius)
        faces.append(f + n)
        verts.append(v)
        part.append(np.full(len(f), k))
        n += len(v)
    return np.concatenate(faces), np.concatenate(verts), np.concatenate(part), tuple(n for n, _ in names_radii)


def _pair(offset=0.55, radius=0.75, subdivisions=4):
    """Two overlapping spheres side by side (one part): a crease runs round where they meet."""
    f, v = sphere_mesh(subdivisions, radius=radius)
    faces = np.concatenate([f, f + len(v)])
    verts = np.concatenate([v - [offset, 0, 0], v + [offset, 0, 0]])
    return faces, verts


@pytest.fixture()
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("FAPSTREAM_CACHE", str(d))
    return d


def test_the_skin_look_is_the_default_and_the_lean_look_stays_selectable():
    assert RenderSettings().shading == "skin"
    assert SHADINGS == ("skin", "fast", "pbr")
    faces, verts = sphere_mesh(3)
    images = {}
    for s in SHADINGS:
        with Renderer(faces, verts, settings=SMALL.with_(shading=s)) as r:
            images[s] = r.render(verts).astype(int)
            assert (r.ambient_occlusion is not None) == (s == "skin")
            assert r._vbuf.shape[1] == (10 if s == "skin" else 6)  # position, normal (+ COLOR_0: occlusion)
    covered = (images["fast"] != np.round(np.array(SMALL.background) * 255)).any(axis=2)
    assert np.abs(images["skin"] - images["fast"])[covered].mean() > 2  # another look on the same ball


def test_every_light_preset_has_its_ambient_hemisphere():
    assert set(PRESETS) == set(HEMISPHERE) == set(LIGHT_PRESETS)


def test_look_fields_are_checked_and_overridable():
    m = material_for("skin", {"skin": {"subsurface": 0.5, "scatter": [1.0, 0.5, 0.25]}})
    assert m.wrap() == (0.5, 0.25, 0.125)
    assert m.color == DEFAULT_MATERIALS["skin"].color  # the other fields keep the default's
    for field, value, says in (("specular", 9.0, "0..8"), ("subsurface", -0.1, "0..1"), ("ao", 2.0, "0..1"),
                               ("scatter", (1.0, 2.0, 0.0), "three floats"), ("ao_group", "", "non-empty")):
        with pytest.raises(ConfigError, match=rf"render\.materials\.lips\.{field}: .*{says}"):
            material_for("lips", {"lips": {field: value}})
    assert Material((0.5, 0.5, 0.5)).check().glint is False
    # the hidden cornea is the only glint part; the mouth's inside is shadowed within its own groups
    assert [n for n, m in DEFAULT_MATERIALS.items() if m.glint] == ["cornea"]
    assert not DEFAULT_MATERIALS["cornea"].visible
    assert {n: m.ao_group for n, m in DEFAULT_MATERIALS.items() if m.ao_group != "outer"} == {
        "teeth": "inner", "gums": "inner", "tongue": "inner", "mouth": "cavity"}


def test_wrapped_diffuse_warms_and_lifts_the_shadow_side():
    faces, verts = sphere_mesh(4)
    img = {}
    for name, sub in (("lambert", 0.0), ("wrapped", 1.0)):
        s = SMALL.with_(materials={"skin": {"subsurface": sub, "specular": 0.0}}, ambient_occlusion=False)
        with Renderer(faces, verts, settings=s) as r:
            img[name] = r.render(verts).astype(float)
    # the lower right of the ball faces away from the key light (high on the left)
    shadow = img["lambert"][60:80, 70:90].reshape(-1, 3), img["wrapped"][60:80, 70:90].reshape(-1, 3)
    lit = img["lambert"][25:35, 45:55].reshape(-1, 3), img["wrapped"][25:35, 45:55].reshape(-1, 3)
    assert shadow[1].sum(axis=1).mean() > shadow[0].sum(axis=1).mean() + 20  # light reaches past the terminator
    red_share = [x[:, 0].sum() / x.sum() for x in shadow]
    assert red_share[1] > red_share[0] + 0.01  # and it is warmer there: red wraps furthest
    assert abs(lit[1].sum(axis=1).mean() - lit[0].sum(axis=1).mean()) < 25  # the lit side stays much the same


def test_specular_scale_is_per_part():
    faces, verts = sphere_mesh(4)
    peak = {}
    for spec in (0.0, 1.0, 4.0):
        s = SMALL.with_(materials={"skin": {"specular": spec, "roughness": 0.4}}, ambient_occlusion=False)
        with Renderer(faces, verts, settings=s) as r:
            peak[spec] = r.render(verts).astype(int).sum(axis=2).max()
    assert peak[0.0] < peak[1.0] < peak[4.0]
    assert peak[4.0] > 3 * 245  # a glossy part's highlight goes white


def test_occlusion_darkens_a_crease_and_reaches_the_shader(cache_dir):
    faces, verts = _pair()
    with Renderer(faces, verts, settings=SMALL) as r:
        occ = r.ambient_occlusion
        with_ao = r.render(verts).astype(int)
    with Renderer(faces, verts, settings=SMALL.with_(ambient_occlusion=False)) as r:
        assert r.ambient_occlusion is None
        without = r.render(verts).astype(int)
    assert occ.shape == (len(verts),) and occ.dtype == np.float32
    # visible vertices: not inside the other sphere
    half = len(verts) // 2
    outside = np.concatenate([np.linalg.norm(verts[:half] - [0.55, 0, 0], axis=1),
                              np.linalg.norm(verts[half:] + [0.55, 0, 0], axis=1)]) > 0.76
    crease = outside & (np.abs(verts[:, 0]) < 0.06)  # a ring of vertices along the crease (a right angle)
    far = outside & (np.abs(verts[:, 0]) > 1.0)
    assert crease.sum() > 50
    assert occ[far].min() > 0.9  # an open, convex surface sees the whole sky
    assert occ[crease].mean() < 0.7  # the crease much less of it
    assert occ[crease].max() < 0.85
    # in the picture: darker where the balls meet, the same far from it
    diff = (without - with_ao).sum(axis=2)
    assert diff[40:56, 60:68].mean() > 10  # the middle of the picture: the crease
    assert abs(diff[40:56, 10:20].mean()) < 6  # the outer side of the left ball


def test_occlusion_groups_and_glint_parts(cache_dir):
    # a small ball inside a big one: buried when both cast in the same group, open in a group of its own,
    # and open under a glint part, which casts nothing
    cases = {("skin", "lips"): "buried", ("skin", "teeth"): "open", ("cornea", "skin"): "open"}
    for (outer, inner), expect in cases.items():
        faces, verts, part, names = _nested([(outer, 1.0), (inner, 0.5)])
        with Renderer(faces, verts, part, names, settings=SMALL) as r:
            occ = r.ambient_occlusion
        inner_v = np.linalg.norm(verts, axis=1) < 0.75
        if expect == "buried":
            assert occ[inner_v].max() < 0.05, (outer, inner)
        else:
            assert occ[inner_v].min() > 0.9, (outer, inner)
        if outer != "cornea":
            assert occ[~inner_v].min() > 0.9, (outer, inner)  # the outer ball is open either way


def test_the_bake_is_cached_by_content_deterministic_and_never_an_error(cache_dir, caplog, monkeypatch):
    faces, verts = _pair(subdivisions=3)
    with caplog.at_level(logging.INFO, logger="fapstream.render"):
        with Renderer(faces, verts, settings=SMALL) as r:
            first = r.ambient_occlusion
    assert any("ambient occlusion baked" in rec.getMessage() for rec in caplog.records)
    files = sorted(p.name for p in cache_dir.iterdir())
    assert len(files) == 1 and files[0].startswith(f"{ao.CACHE_KIND}-") and files[0].endswith(".npz")
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="fapstream.render"):
        with Renderer(faces, verts, settings=SMALL) as r:  # from the cache: no bake
            np.testing.assert_array_equal(r.ambient_occlusion, first)
    assert not any("ambient occlusion baked" in rec.getMessage() for rec in caplog.records)
    # a damaged file costs a bake, never an error, and the bake gives the same values again
    (cache_dir / files[0]).write_bytes(b"not an npz")
    with Renderer(faces, verts, settings=SMALL) as r:
        np.testing.assert_array_equal(r.ambient_occlusion, first)
    # another mesh, another key
    with Renderer(faces, verts * 1.1, settings=SMALL):
        pass
    assert len(list(cache_dir.iterdir())) == 2
    # an unusable cache folder: built in memory
    cache_dir.joinpath("blocker").write_text("")
    monkeypatch.setenv("FAPSTREAM_CACHE", str(cache_dir / "blocker" / "sub"))
    with Renderer(faces, verts, settings=SMALL) as r:
        np.testing.assert_array_equal(r.ambient_occlusion, first)


def test_directions_cover_the_sphere_evenly():
    d = ao.directions()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(axis=0)).max() < 0.02  # balanced
    np.testing.assert_array_equal(d, ao.directions())  # fixed
    # every unit vector has a lattice direction within 20 degrees
    probe = sphere_mesh(2)[1]
    probe = probe / np.linalg.norm(probe, axis=1, keepdims=True)
    assert (probe @ d.T).max(axis=1).min() > np.cos(np.radians(20))


def test_the_cornea_draws_only_its_glint():
    # a matte iris ball under a cornea shell: the shell adds small bright glints and nothing else
    faces, verts, part, names = _nested([("cornea", 1.0), ("iris", 0.9)], subdivisions=4)
    img = {}
    matte = {"iris": {"specular": 0.0}}
    for name, mats in (("glint", matte), ("hidden", {**matte, "cornea": {"glint": False}})):
        with Renderer(faces, verts, part, names, settings=SMALL.with_(materials=mats, ambient_occlusion=False)) as r:
            img[name] = r.render(verts).astype(int)
            assert [p.name for p in r._parts] == (["iris", "cornea"] if name == "glint" else ["iris"])
    changed = np.abs(img["glint"] - img["hidden"]).sum(axis=2) > 0
    iris = (img["hidden"] != np.round(np.array(SMALL.background) * 255)).any(axis=2)
    assert 0 < changed.sum() < 0.3 * iris.sum()  # spots: one per light (this ball is large in the picture)
    assert img["glint"][changed].min(axis=1).max() > 230  # white at the key light's
    assert (img["glint"][changed].sum(axis=1) >= img["hidden"][changed].sum(axis=1)).all()  # only ever brighter


def test_per_frame_uploads_keep_the_occlusion_column():
    faces, verts = _pair(subdivisions=3)
    with Renderer(faces, verts, settings=SMALL) as r:
        occ = r._vbuf[:, 6].copy()
        a = r.render(verts)
        r.render(verts * 1.05 + [0.0, 0.1, 0.0])
        np.testing.assert_array_equal(r._vbuf[:, 6], occ)
        np.testing.assert_array_equal(r._vbuf[:, 7:], 1.0)
        np.testing.assert_array_equal(r.render(verts), a)


def test_faces_occlusion_is_dark_where_it_should_be():
    from fapstream.bank.sources import load_bank

    bank = load_bank("default")
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, SMALL) as r:
        occ = r.ambient_occlusion
        by_part = {p.name: r._vbuf[p.rows, 6] for p in r._parts}
    assert np.median(by_part["skin"]) > 0.8  # most of the skin is open
    assert np.median(by_part["hair"]) > 0.9
    assert np.median(by_part["mouth"]) < 0.2  # the mouth's inside is dark
    # the nostrils and the eye sockets: skin near the FPs there is more occluded than the cheek
    fp = {pid: bank.neutral[bank.fp_vertex[bank.fp_index(pid)]] for pid in ("9.1", "9.2", "3.5", "3.6", "5.1")}
    skin = np.unique(bank.faces[bank.face_part == bank.part_names.index("skin")])

    def near(point, radius):
        return skin[np.linalg.norm(bank.neutral[skin] - point, axis=1) < radius]

    cheek = np.median(occ[near(fp["5.1"], 1.0)])
    assert np.median(occ[near(fp["9.1"], 0.6)]) < cheek - 0.1  # nostril
    assert np.median(occ[near(fp["3.5"], 1.6)]) < cheek - 0.05  # round the eye
