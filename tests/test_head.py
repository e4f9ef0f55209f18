"""The built-in procedural head rig: geometry, FP map, FAPU, action units, cache."""

from __future__ import annotations

import numpy as np
import pytest

from fapstream.face.aus import ACTION_UNITS, target_names
from fapstream.face.fpcheck import check_fp_map
from fapstream.face.rig import PART_NAMES
from fapstream.head import build as head
from fapstream.head.geometry import mirror_map
from fapstream.mpeg4.fapu import fapu_from_points
from fapstream.mpeg4.fdp import FP_IDS, SURFACE_FPS
from fapstream.util import cache

MX = np.array([-1.0, 1.0, 1.0])

EMOTIONS = {
    "joy": {"AU6": 1, "AU12": 1, "AU25": 0.6},
    "sadness": {"AU1": 1, "AU4": 0.6, "AU15": 1, "AU17": 0.5},
    "anger": {"AU4": 1, "AU5": 0.7, "AU7": 1, "AU23": 1, "AU24": 0.5},
    "fear": {"AU1": 1, "AU2": 1, "AU4": 0.6, "AU5": 1, "AU7": 0.4, "AU20": 1, "AU26": 0.6},
    "disgust": {"AU9": 1, "AU10": 1, "AU15": 0.6, "AU16": 0.6},
    "surprise": {"AU1": 1, "AU2": 1, "AU5": 1, "AU26": 1},
}
VISEMES = {
    "PP": {"AU24": 1, "AU23": 0.4}, "FF": {"AU10": 0.5, "AU28": 0.6, "AU26": 0.15, "AU17": 0.3},
    "aa": {"AU26": 1.0, "AU25": 0.5}, "ou": {"AU18": 1.0, "AU22": 0.5, "AU25": 0.2},
    "oh": {"AU18": 0.6, "AU22": 0.3, "AU26": 0.6, "AU25": 0.4}, "E": {"AU25": 0.8, "AU26": 0.4, "AU20": 0.5},
}


@pytest.fixture(scope="module")
def rig():
    """The cached built-in rig (built once per generator version; loaded from disk after that)."""
    return head.default_rig()


def pose(rig, recipe: dict[str, float]) -> np.ndarray:
    """(V, 3) vertex positions of a recipe of AUs (a sided AU named without a side means both sides)."""
    P = rig.neutral.copy()
    for au, w in recipe.items():
        names = [f"{au}_L", f"{au}_R"] if f"{au}_L" in rig.targets else [au]
        for n in names:
            P += w * rig.targets[n]
    return P


def first_hit_part(V, F, part, origin, direction):
    """Part name of the first triangle hit by a ray (Moller-Trumbore over all triangles), or None."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    if not hit.any():
        return None
    k = np.nonzero(hit)[0][np.argmin(t[hit])]
    return PART_NAMES[part[k]]


@pytest.mark.slow
def test_build_is_deterministic_and_matches_the_cache(rig, tmp_path):
    fresh = head.build_head_rig()
    head._save(fresh, str(tmp_path / "rig.npz"))  # noqa: SLF001 - the cache's own round trip
    for other in (rig, head._load(tmp_path / "rig.npz")):  # noqa: SLF001
        assert np.array_equal(fresh.neutral, other.neutral)
        assert np.array_equal(fresh.faces, other.faces)
        assert np.array_equal(fresh.face_part, other.face_part)
        assert fresh.fp == other.fp
        # in the same order: a bank's entries follow it, and the solver's choices with them (a cached rig
        # with its targets sorted once solved every stream differently from a freshly built one)
        assert list(fresh.targets) == list(other.targets)
        for k in other.targets:
            assert np.array_equal(fresh.targets[k], other.targets[k]), k


def test_default_rig_is_shared_and_read_only(rig):
    assert head.default_rig() is rig
    with pytest.raises(ValueError):
        rig.neutral[0, 0] = 1.0


def test_size_units_and_check(rig):
    assert 5000 <= rig.n_vertices <= 20000
    assert 10000 <= len(rig.faces) <= 40000
    assert rig.units == "cm"
    rig.check()
    assert set(rig.part_names) == set(PART_NAMES)
    used = {rig.part_names[i] for i in np.unique(rig.face_part)}
    assert {"skin", "lips", "brows", "sclera", "iris", "pupil", "teeth", "gums", "tongue", "mouth", "lashes",
            "hair"} <= used
    assert rig.meta["vertices"] == rig.n_vertices
    assert rig.meta["generator_version"]
    import json

    json.dumps(rig.meta)  # plain data: banks copy it into their JSON


def test_real_proportions(rig):
    V = rig.neutral[rig.skin_vertices]
    P = rig.fp_positions()
    face_height = P["11.1"][1] - P["2.1"][1]  # chin to hairline
    assert 18.0 < face_height < 21.5
    assert 13.0 < np.ptp(rig.neutral[:, 0]) < 17.5  # ear to ear
    assert V[:, 2].max() == pytest.approx(P["9.3"][2])


def test_closed_consistently_oriented_surfaces(rig):
    F = rig.faces
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, counts = np.unique(np.sort(E, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2), "every edge is shared by exactly two triangles (no holes, no fins)"
    _, dcounts = np.unique(E, axis=0, return_counts=True)
    assert np.all(dcounts == 1), "neighbouring triangles agree on orientation"
    a, b, c = (rig.neutral[F[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert area.min() > 1e-8
    edge = np.linalg.norm(rig.neutral[E[:, 0]] - rig.neutral[E[:, 1]], axis=1)
    assert edge.max() < 3.0  # no spikes


def test_mesh_is_mirror_symmetric(rig):
    m = mirror_map(rig.neutral)
    assert np.array_equal(m[m], np.arange(rig.n_vertices))
    assert np.allclose(rig.neutral[m], rig.neutral * MX, atol=1e-9)


def test_fp_map_passes_geometric_checks(rig):
    P = rig.fp_positions()
    assert check_fp_map(P) == []
    assert set(SURFACE_FPS) <= set(rig.fp)
    assert len(rig.fp) == len(FP_IDS)  # every FDP point, ears, teeth, tongue and skull included
    V = rig.neutral
    mid = rig.skin_vertices[V[rig.skin_vertices, 0] == 0.0]
    assert P["9.3"][2] == pytest.approx(V[mid, 2].max())  # nose tip: the front-most face point
    front_mid = mid[V[mid, 2] > 6.0]
    assert P["2.1"][1] == pytest.approx(V[front_mid, 1].min())  # chin bottom: the lowest point of the chin
    for pupil, side in (("3.5", "L"), ("3.6", "R")):
        c = rig.eye_centres[side]
        assert P[pupil][0] == pytest.approx(c[0])
        assert P[pupil][1] == pytest.approx(c[1])
        assert P[pupil][2] > c[2] + 1.0
        assert rig.fp[pupil] in set(rig.eye_vertices[side].tolist())
    assert P["3.5"][0] > 0
    assert P["8.3"][0] > 0
    assert P["4.1"][0] > 0


def test_fapu_plausible(rig):
    f = fapu_from_points(rig.fp_positions())
    assert 6.0 <= f.ES0 <= 6.6
    assert 1.0 <= f.IRISD0 <= 1.3
    assert 3.0 <= f.ENS0 <= 4.0
    assert 1.5 <= f.MNS0 <= 2.2
    assert 4.5 <= f.MW0 <= 5.5


def test_neutral_lids_touch_the_iris_and_lips_meet(rig):
    P = rig.fp_positions()
    iris_r = 0.58
    for up, lo, side in (("3.1", "3.3", "L"), ("3.2", "3.4", "R")):
        y0 = rig.eye_centres[side][1]
        assert P[up][1] - y0 == pytest.approx(iris_r, abs=0.03)
        assert y0 - P[lo][1] == pytest.approx(iris_r, abs=0.03)
    assert 0 < P["2.2"][1] - P["2.3"][1] < 0.05


def test_every_action_unit_is_present_and_finite(rig):
    assert set(target_names()) <= set(rig.targets)
    for name in target_names():
        d = rig.targets[name]
        assert d.dtype == np.float32
        assert d.shape == (rig.n_vertices, 3)
        assert np.isfinite(d).all()
        assert np.abs(d).max() > 0.05, f"{name} does nothing"
        limit = 6.0 if name == "AU27" else 3.5  # mouth stretch: the chin travels ~5 cm
        assert np.abs(d).max() < limit, f"{name} is implausibly large"


def test_sided_units_are_mirror_images(rig):
    m = mirror_map(rig.neutral)
    for au in ACTION_UNITS.values():
        if au.sided:
            L, R = rig.targets[f"{au.id}_L"], rig.targets[f"{au.id}_R"]
            assert np.allclose(R[m], L * MX, atol=1e-6), au.id
            assert not np.allclose(L, R)
        else:
            d = rig.targets[au.id]
            assert np.allclose(d[m], d * MX, atol=1e-6), au.id


def test_rigid_parts_do_not_move(rig):
    eyes = np.concatenate(list(rig.eye_vertices.values()))
    vp = rig.vertex_part()
    inner = np.isin(vp, [rig.part_names.index(p) for p in ("teeth", "gums", "tongue")])
    inner &= rig.neutral[:, 1] < -3.0  # the eyes' conjunctiva is gum-coloured too
    jaw_units = {"AU26", "AU27", "AU29", "AU30_L", "AU30_R"}
    for name, d in rig.targets.items():
        assert not d[eyes].any(), f"{name} moves an eyeball"
        if name not in jaw_units:
            assert not d[inner].any(), f"{name} moves teeth or tongue without the jaw"


def test_left_units_act_on_the_left(rig):
    for name in ("AU12_L", "AU2_L", "AU43_L", "AU9_L"):
        d = np.linalg.norm(rig.targets[name], axis=1)
        x = rig.neutral[:, 0]
        assert d[x > 0.5].sum() > 5 * d[x < -0.5].sum(), name


def test_jaw_drop_opens_the_mouth(rig):
    P0 = rig.neutral
    P = pose(rig, {"AU26": 1})
    fp = rig.fp
    assert P[fp["2.1"], 1] < P0[fp["2.1"], 1] - 1.5
    gap0 = np.linalg.norm(P0[fp["2.2"]] - P0[fp["2.3"]])
    gap = np.linalg.norm(P[fp["2.2"]] - P[fp["2.3"]])
    assert gap > gap0 + 1.2
    # the lower teeth and tongue go with the jaw; the upper teeth stay
    assert P[fp["9.11"], 1] < P0[fp["9.11"], 1] - 1.0
    assert np.allclose(P[fp["9.10"]], P0[fp["9.10"]])


def test_open_mouth_is_a_real_opening(rig):
    """Looking straight into the opened mouth, the first thing hit is inside the mouth, not skin or lips."""
    P = pose(rig, {"AU26": 1})
    fp = rig.fp
    for dx in (0.0, 0.6, -0.6, 1.2):
        mid = 0.5 * (P[fp["2.2"]] + P[fp["2.3"]]) + np.array([dx, 0.0, 0.0])
        origin = mid + np.array([0.0, 0.0, 20.0])
        part = first_hit_part(P, rig.faces, rig.face_part, origin, np.array([0.0, 0.0, -1.0]))
        assert part in ("mouth", "teeth", "tongue", "gums"), (dx, part)
    # and with the mouth closed the lips are hit
    origin = 0.5 * (rig.neutral[fp["2.2"]] + rig.neutral[fp["2.3"]]) + np.array([0.0, 0.0, 20.0])
    assert first_hit_part(rig.neutral, rig.faces, rig.face_part, origin, np.array([0.0, 0.0, -1.0])) == "lips"


def test_no_triangle_bridges_the_open_lips(rig):
    P = pose(rig, {"AU26": 1})
    F = rig.faces
    gap = P[rig.fp["2.2"], 1] - P[rig.fp["2.3"], 1]
    lips = np.array([rig.part_names[i] in ("lips", "skin") for i in rig.face_part])
    cen = P[F].mean(axis=1)
    near_mid = (np.abs(cen[:, 0]) < 1.5) & (cen[:, 2] > P[rig.fp["2.2"], 2] - 0.6)
    span = P[F][:, :, 1].max(axis=1) - P[F][:, :, 1].min(axis=1)
    assert not np.any(lips & near_mid & (span > 0.8 * gap))


@pytest.mark.slow
def test_teeth_never_poke_through_closed_lips(rig):
    """With the mouth closed, every ray into the lips and the skin around them hits lips or skin."""
    fp = rig.fp
    y0 = rig.neutral[fp["2.2"], 1]
    xs = np.linspace(-2.0, 2.0, 9)
    ys = y0 + np.array([-1.4, -1.0, -0.6, -0.3, 0.3, 0.6, 1.0])
    for rec in ({"AU28": 1}, {"AU24": 1, "AU23": 1}, {"AU17": 1}, {"AU14": 1}, {"AU15": 1}, {"AU34": 1},
                {"AU18": 1}, {"AU28": 1, "AU17": 1}):
        P = pose(rig, rec)
        for x in xs:
            for y in ys:
                part = first_hit_part(P, rig.faces, rig.face_part, np.array([x, y, 30.0]), np.array([0.0, 0.0, -1.0]))
                assert part in ("skin", "lips"), (rec, x, y, part)


def _inside_eyeballs(rig, P):
    others = np.setdiff1d(np.arange(rig.n_vertices), np.concatenate(list(rig.eye_vertices.values())))
    worst = np.inf
    for s in ("L", "R"):
        d = np.linalg.norm(P[others] - rig.eye_centres[s], axis=1)
        worst = min(worst, d.min())
    return worst


def test_wink_closes_the_left_lid_without_entering_the_eyeball(rig):
    fp = rig.fp
    radius = rig.meta["eye_radius"]
    for w in (0.25, 0.5, 0.75, 1.0):
        P = rig.neutral + w * rig.targets["AU43_L"]
        assert _inside_eyeballs(rig, P) >= radius - 1e-6, w
    P = rig.neutral + rig.targets["AU43_L"]
    assert abs(P[fp["3.1"], 1] - P[fp["3.3"], 1]) < 0.08
    assert P[fp["3.1"], 1] < rig.neutral[fp["3.1"], 1] - 0.6
    # the right eye stays open
    assert np.allclose(P[fp["3.2"]], rig.neutral[fp["3.2"]])


def test_blends_of_lid_units_keep_clear_of_the_eyeball(rig):
    """Blends are straight lines between targets, not rotations: any mix of the units that move a lid
    (weights 0, 0.5, 1) must still keep every lid vertex outside the eyeball."""
    import itertools

    radius = rig.meta["eye_radius"]
    c = rig.eye_centres["L"]
    near = np.nonzero(np.linalg.norm(rig.neutral - c, axis=1) < 3.0)[0]
    near = np.setdiff1d(near, rig.eye_vertices["L"])
    units = ["AU5_L", "AU6_L", "AU7_L", "AU43_L", "AU12_L", "AU1_L", "AU4_L"]
    T = np.stack([rig.targets[u][near] for u in units])
    for ws in itertools.product((0.0, 0.5, 1.0), repeat=len(units)):
        P = rig.neutral[near] + np.tensordot(np.array(ws), T, axes=1)
        assert np.linalg.norm(P - c, axis=1).min() >= radius, dict(zip(units, ws, strict=True))


def test_smile_pulls_the_corner_up_and_out(rig):
    d = rig.targets["AU12_L"][rig.fp["8.3"]]
    assert d[1] > 0.4
    assert d[0] > 0.2
    d = rig.targets["AU15_L"][rig.fp["8.3"]]
    assert d[1] < -0.3


def test_brow_raisers_raise_the_brows(rig):
    assert rig.targets["AU1_L"][rig.fp["4.1"], 1] > 0.4
    assert rig.targets["AU2_L"][rig.fp["4.5"], 1] > 0.3
    assert rig.targets["AU4_L"][rig.fp["4.1"], 1] < -0.2


def test_secondary_effects_move_skin_off_the_fps(rig):
    """The bank is worth having because shapes carry more than FP motion: the smile bulges the cheek,
    the brow raise furrows the forehead, the frown creases the glabella."""
    V, N = rig.neutral, None
    cheek = np.argmin(np.linalg.norm(V - [3.5, -3.2, 8.8], axis=1))
    assert rig.targets["AU12_L"][cheek, 2] > 0.15
    fore = rig.skin_vertices[(np.abs(V[rig.skin_vertices, 0] - 0.5) < 1.0)
                             & (V[rig.skin_vertices, 1] > 3.0) & (V[rig.skin_vertices, 1] < 6.0)]
    dz = rig.targets["AU1_L"][fore, 2]
    assert dz.min() < -0.03
    assert dz.max() > 0.0  # grooves and ridges, not a uniform shift
    del N


def test_emotions_and_visemes_stay_plausible(rig):
    radius = rig.meta["eye_radius"]
    for name, rec in {**EMOTIONS, **VISEMES, "wink": {"AU43_L": 1}, "all": {au: 1 for au in ACTION_UNITS}}.items():
        P = pose(rig, rec)
        assert np.isfinite(P).all()
        disp = np.linalg.norm(P - rig.neutral, axis=1).max()
        limit = 12.0 if name == "all" else 3.0  # "all": every unit at once, jaw drop on top of mouth stretch
        assert disp < limit, (name, disp)
        if name != "all":
            assert _inside_eyeballs(rig, P) >= radius - 1e-6, name


def test_default_recipes_look_plausible_on_the_head(rig):
    from fapstream.bank.recipes import check_resolvable, load_recipes

    recipes = load_recipes("default")
    resolved = check_resolvable(recipes, rig.targets, rig.name)
    assert set(resolved) == set(recipes.expressions)  # the head provides every unit they use
    radius = rig.meta["eye_radius"]
    for label, weights in resolved.items():
        P = rig.neutral + sum(w * rig.targets[t] for t, w in weights.items())
        assert np.linalg.norm(P - rig.neutral, axis=1).max() < 4.0, label  # wide-open visemes move the chin most
        assert _inside_eyeballs(rig, P) >= radius, label


def test_corrupt_cache_is_rebuilt(tmp_path, monkeypatch, rig):
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "PREBUILT_DIR", tmp_path / "no-prebuilt")  # else the package's entry replaces it
    monkeypatch.setattr(head, "_memory", {})
    built = []

    def fake_build():
        built.append(1)
        return rig

    monkeypatch.setattr(head, "build_head_rig", fake_build)
    path = head.cache_path()
    path.write_bytes(b"not a zip file")
    r = head.default_rig()
    assert built == [1]
    assert r is not None
    # the rebuilt rig was written back and loads on its own
    monkeypatch.setattr(head, "_memory", {})
    r2 = head.default_rig()
    assert built == [1]
    assert np.array_equal(r2.neutral, rig.neutral)
    assert r2.fp == rig.fp


def test_unwritable_cache_is_not_fatal(tmp_path, monkeypatch, rig):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("FAPSTREAM_CACHE", str(blocker / "sub"))
    monkeypatch.setattr(head, "_memory", {})
    monkeypatch.setattr(head, "build_head_rig", lambda: rig)
    assert head.default_rig() is not None
