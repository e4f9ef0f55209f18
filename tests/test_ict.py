"""ICT-FaceKit import: vertex order, topology, AU sides, FP map, FAPU, eyes, parts, inputs, cache.

Skips where ../shared (the ICT files) is absent. The full rig comes from the on-disk cache after the
first run, so these tests take a few seconds warm.
"""

from __future__ import annotations

import re
import shutil
import tarfile

import numpy as np
import pytest

from fapstream.errors import BankError
from fapstream.face.aus import split_name, target_names
from fapstream.face.fpcheck import check_fp_map
from fapstream.importers import ict
from fapstream.importers.ict import load_ict_meshes, load_ict_rig
from fapstream.mpeg4.fapu import fapu_from_points
from fapstream.mpeg4.fdp import FP_IDS, feature_point

# a handful of shapes for the tests that build rigs from extracted files: the archive's first members,
# so extracting them stops early in the xz stream
FEW = ("PupilDilate_L", "PupilDilate_R", "browDown_L", "browDown_R", "browInnerUp_L", "browInnerUp_R")


@pytest.fixture(scope="session")
def rig(ict_dir):
    """The ICT rig from the shared folder (neutral OBJ + expression archive)."""
    return load_ict_rig(ict_dir)


def _v_lines(path, which):
    """The ``v`` lines of an OBJ with the given 0-based vertex numbers, parsed by plain text splitting."""
    want, out, k = set(which), {}, -1
    with open(path, encoding="ascii") as fh:
        for line in fh:
            if line.startswith("v "):
                k += 1
                if k in want:
                    out[k] = [float(t) for t in line.split()[1:4]]
    return out


def _extract(ict_dir, dest, names):
    """Copy the neutral and extract the named expression OBJs (stems; None = all) into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy(ict_dir / ict.NEUTRAL_NAME, dest / ict.NEUTRAL_NAME)
    with tarfile.open(ict_dir / ict.ARCHIVE_NAME, "r|xz") as tf:  # one pass through the stream
        for m in tf:
            stem = m.name.rsplit("/", 1)[-1][:-4]
            if m.isfile() and (names is None or stem in names):
                (dest / f"{stem}.obj").write_bytes(tf.extractfile(m).read())
            if names is not None and all((dest / f"{n}.obj").is_file() for n in names):
                break
    return dest


@pytest.fixture(scope="session")
def few_dir(ict_dir, tmp_path_factory):
    """A loose-file ICT folder with the neutral and the FEW shapes (read-only for the tests)."""
    return _extract(ict_dir, tmp_path_factory.mktemp("ict-few"), set(FEW))


def test_vertex_count_and_upstream_order(rig, ict_dir):
    assert rig.n_vertices == ict.N_VERTICES == 26719
    rows = [0, 1, 2, 999, 9408, 9409, 17039, 21451, 26718]
    for k, xyz in _v_lines(ict_dir / ict.NEUTRAL_NAME, rows).items():
        assert np.allclose(rig.neutral[k], xyz, atol=0, rtol=0), k


def test_every_expression_loaded_with_the_neutral_topology(rig, ict_dir):
    meshes = load_ict_meshes(ict_dir)
    assert len(meshes.shapes) == 57
    assert meshes.missing == []
    assert len(meshes.neutral.faces) == 52220
    assert meshes.neutral.n_polygons == ict.N_POLYGONS
    # every expression is stored: under its AU, or under its own ICT name
    assert set(rig.meta["ict_shapes"]) == set(meshes.shapes)
    for shape, target in rig.meta["ict_shapes"].items():
        assert target in rig.targets
        if target == shape or target == ict.ict_shape_table().shape_au[shape]:
            assert np.array_equal(rig.targets[target], meshes.shapes[shape])
    for d in rig.targets.values():
        assert d.shape == (rig.n_vertices, 3)
        assert d.dtype == np.float32


def test_expression_with_other_faces_is_refused(few_dir, tmp_path):
    folder = tmp_path / "ict"
    folder.mkdir()
    for name in (ict.NEUTRAL_NAME, "browDown_L.obj"):
        shutil.copy(few_dir / name, folder / name)
    text = (folder / "browDown_L.obj").read_text()
    text = re.sub(r"\nf (\d+)/", r"\nf 1/", text, count=1)  # one corner now refers to another vertex
    (folder / "browDown_L.obj").write_text(text)
    with pytest.raises(BankError, match="browDown_L.obj.*faces differ"):
        load_ict_meshes(folder, cache=False)
    (folder / "browDown_L.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(BankError, match=r"browDown_L.obj: 3 vertices.* 26719"):
        load_ict_meshes(folder, cache=False)


def test_au_targets_use_the_vocabulary_and_sides_hold_geometrically(rig):
    valid = set(target_names())
    x = rig.neutral[:, 0]
    for name, d in rig.targets.items():
        au, side = split_name(name)
        if name.startswith("AU"):
            assert name in valid, name
        if side is None:
            continue
        mag = np.linalg.norm(d, axis=1)
        left, right = mag[x > 0.3].sum(), mag[x < -0.3].sum()
        if au == "AU30":  # a sideways jaw moves both halves alike: check the direction of motion
            moved = mag > 0.2 * mag.max()
            sign = 1 if side == "L" else -1
            assert sign * d[moved, 0].mean() > 0.3, name
        elif side == "L":
            assert left > 3 * right, (name, left, right)
        else:
            assert right > 3 * left, (name, left, right)


def test_au_mapping_table(rig):
    table = ict.ict_shape_table()
    assert len(table.shape_au) == 57
    assert table.shape_au["jawLeft"] == "AU30_L"
    assert table.shape_au["mouthSmile_L"] == "AU12_L"
    assert rig.meta["ict_shapes"]["eyeLookUp_L"] == "eyeLookUp_L"
    assert rig.meta["shape_kinds"]["eyeLookUp_L"] == "gaze"
    combos = rig.meta["ict_au_combinations"]
    assert set(combos) == {"AU23", "AU24", "AU25", "AU27", "AU28"}
    m = load_ict_meshes(rig.meta["source"])
    expect = m.shapes["mouthPress_L"].astype(float) + m.shapes["mouthPress_R"]
    assert np.allclose(rig.targets["AU24"], expect, atol=1e-6)
    # 37 shapes map one-to-one to AUs, 20 keep their names, 5 AUs are combinations
    assert len(rig.targets) == 62
    # the rig bank of solvers.md: everything but gaze and pupil shapes
    assert sum(1 for k in rig.targets if rig.meta["shape_kinds"].get(k, "face") == "face") == 47 + 5


def test_fp_map_passes_the_checks_unrelaxed(rig):
    assert set(rig.fp) == set(FP_IDS)  # all 84 points
    assert check_fp_map(rig.fp_positions()) == []  # symmetric=True: ICT is mirror-symmetric to 0.03 cm
    pos = rig.fp_positions()
    for pid, p in pos.items():
        side = feature_point(pid).side
        assert (p[0] > 0) if side == "L" else (p[0] < 0) if side == "R" else abs(p[0]) < 0.3, pid


def test_fp_map_landmark_rules(rig, ict_dir):
    import json

    lm = json.loads((ict_dir / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    assert rig.fp["8.3"] == lm[54]
    assert rig.fp["8.4"] == lm[48]
    assert rig.fp["3.7"] == lm[45]
    assert rig.fp["2.1"] == lm[8]
    N = rig.neutral
    assert rig.fp["9.3"] == int(np.argmax(N[:9409, 2]))  # the front-most face vertex
    # pupils are the cornea vertices in front of each iris
    for pid, side in (("3.5", "L"), ("3.6", "R")):
        assert rig.fp[pid] in rig.eye_vertices[side]
    # teeth points on the central incisors, upper above lower
    assert N[rig.fp["9.8"], 1] > N[rig.fp["9.10"], 1] > N[rig.fp["9.9"], 1]
    assert N[rig.fp["9.11"], 1] > N[rig.fp["9.9"], 1]
    tongue = ict.tongue_vertices(N, load_ict_meshes(ict_dir).shapes)
    assert {rig.fp[p] for p in ("6.1", "6.2", "6.3", "6.4")} <= set(tongue.tolist())


def test_fapu_plausible(rig):
    f = fapu_from_points(rig.fp_positions())
    assert 6.0 < f.ES0 < 7.0  # adult pupil separation, cm
    assert 0.8 < f.IRISD0 < 1.3
    assert 4.0 < f.ENS0 < 6.0
    assert 1.2 < f.MNS0 < 2.5
    assert 4.5 < f.MW0 < 5.8


def test_axes_and_units_are_mpeg4_cm(rig):
    N = rig.neutral
    nose, chin, top = N[rig.fp["9.3"]], N[rig.fp["2.1"]], N[rig.fp["11.4"]]
    assert nose[2] > rig.eye_centres["L"][2] + 3  # the face looks toward +z
    assert top[1] - chin[1] > 20  # y up, head about 22 cm tall: centimetres
    assert rig.eye_centres["L"][0] > 2
    assert rig.eye_centres["R"][0] < -2  # README's left eyeball is at +x
    assert rig.units == "cm"


def test_eye_centres_inside_the_eyeballs(rig):
    for side in ("L", "R"):
        c, ids = rig.eye_centres[side], rig.eye_vertices[side]
        P = rig.neutral[ids]
        assert ids.tolist() == list(range(ids[0], ids[-1] + 1))
        assert len(ids) == 1570
        d = np.linalg.norm(P - c, axis=1)
        assert d.min() > 1.0
        assert d.max() < 1.8  # a 1.2-1.7 cm shell around the centre
        assert (P.min(0) < c).all()
        assert (c < P.max(0)).all()
        sclera = rig.neutral[ict.SCLERA[side][0]:ict.SCLERA[side][1] + 1]
        r = np.linalg.norm(sclera - c, axis=1)
        assert r.std() < 0.07  # the fit is a good sphere


def test_ear_ranges_are_the_auricles(rig):
    N = rig.neutral
    a, b = ict.EARS["L"]
    c, d = ict.EARS["R"]
    assert b - a == d - c
    assert (N[a:b + 1, 0] > 5.5).all()
    assert (N[c:d + 1, 0] < -5.5).all()
    assert abs(N[a - 1, 0]) < 5.5  # the left run starts there
    # the mirror image of every left auricle vertex is a right auricle vertex
    right = N[c:d + 1]
    for p in N[a:b + 1:7] * [-1, 1, 1]:
        assert np.linalg.norm(right - p, axis=1).min() < 0.03


def test_pivot_inside_the_head_below_and_behind_the_ears(rig):
    p = rig.pivot
    canal = ict.ear_canal(rig.neutral, "L")
    assert abs(p[0]) < 1e-6
    assert p[1] < canal[1]
    assert p[2] < canal[2]
    N = rig.neutral
    skin = N[:ict.GEOMETRIES["head_neck"][1] + 1]
    level = np.abs(skin[:, 1] - p[1]) < 0.5
    assert skin[level, 2].min() < p[2] < skin[level, 2].max()  # between the back of the neck and the face
    assert np.linalg.norm(N[rig.fp["7.1"]] - p) < 2.5


def test_parts(rig):
    counts = rig.meta["part_triangles"]
    assert set(counts) == set(rig.part_names)
    assert all(n > 0 for n in counts.values()), counts
    assert counts["teeth"] == 8696
    assert counts["mouth"] == 2 * 808 + 4164  # mouth socket + both eye sockets
    assert 1000 < counts["lips"] < 3000
    assert 300 < counts["tongue"] < 2000
    assert counts["lashes"] == 1080  # the upper strips; the lower ones are dropped
    used = np.unique(rig.faces)
    for g in ict.EXCLUDED_GEOMETRIES:  # overlay meshes: vertices kept, triangles dropped
        a, b = ict.GEOMETRIES[g][:2]
        assert not np.isin(np.arange(a, b + 1), used).any(), g
    assert len(rig.faces) == 52220 - sum(rig.meta["dropped_triangles"].values())
    vp = rig.vertex_part()
    name = lambda v: rig.part_names[vp[v]]  # noqa: E731
    assert name(rig.fp["2.2"]) == "lips"
    assert name(rig.fp["2.3"]) == "lips"
    assert name(rig.fp["9.3"]) == "skin"
    assert name(rig.fp["6.2"]) == "tongue"
    assert name(rig.fp["9.10"]) == "teeth"
    assert rig.skin_vertices.tolist() == list(range(9409))


@pytest.mark.slow
def test_archive_loose_subfolder_and_archive_path_agree(rig, ict_dir, few_dir, tmp_path):
    via_archive_path = load_ict_rig(ict_dir / ict.ARCHIVE_NAME)
    _same(rig, via_archive_path)
    loose = tmp_path / "loose"
    shutil.copytree(few_dir, loose)
    (loose / "identity000.obj").write_text("v 0 0 0\n")  # upstream folders hold PCA modes: ignored
    r1 = load_ict_rig(loose, cache=False)
    assert r1.meta["ignored_files"] == ["identity000.obj"]
    assert set(r1.meta["missing_shapes"]) == set(ict.ict_shape_table().shape_au) - set(FEW)
    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(loose / ict.NEUTRAL_NAME, sub / ict.NEUTRAL_NAME)
    shutil.copytree(loose, sub / "expressions", ignore=shutil.ignore_patterns(ict.NEUTRAL_NAME, "identity*"))
    r2 = load_ict_rig(sub, cache=False)
    gums, tongue = rig.part_names.index("gums"), rig.part_names.index("tongue")
    for r in (r1, r2):
        assert np.array_equal(r.neutral, rig.neutral)
        assert np.array_equal(r.faces, rig.faces)
        assert r.fp == rig.fp
        # the tongue is told from the gums by jawOpen's motion: without jawOpen it stays gums
        expect = np.where(rig.face_part == tongue, gums, rig.face_part)
        assert np.array_equal(r.face_part, expect)
        for shape, target in r.meta["ict_shapes"].items():
            assert np.array_equal(r.targets[target], rig.targets[rig.meta["ict_shapes"][shape]]), shape
        assert "AU24" not in r.targets  # its shapes are missing: not built from half the recipe


@pytest.mark.slow
def test_full_loose_folder_gives_the_identical_rig(rig, ict_dir, tmp_path):
    _same(rig, load_ict_rig(_extract(ict_dir, tmp_path / "all", None), cache=False))


def _same(a, b):
    assert np.array_equal(a.neutral, b.neutral)
    assert np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.face_part, b.face_part)
    assert a.part_names == b.part_names
    assert a.fp == b.fp
    assert set(a.targets) == set(b.targets)
    for k in a.targets:
        assert np.array_equal(a.targets[k], b.targets[k]), k
    for s in ("L", "R"):
        assert np.array_equal(a.eye_vertices[s], b.eye_vertices[s])
        assert np.array_equal(a.eye_centres[s], b.eye_centres[s])
    assert np.array_equal(a.pivot, b.pivot)
    assert np.array_equal(a.skin_vertices, b.skin_vertices)


def test_cache_is_used_and_a_corrupt_cache_is_rebuilt(few_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    folder = few_dir
    first = load_ict_meshes(folder)
    files = list((tmp_path / "cache").glob("ict-meshes-*.npz"))
    assert len(files) == 1

    def no_parse(src):
        raise AssertionError("parsed although cached")

    monkeypatch.setattr(ict, "parse_sources", no_parse)
    warm = load_ict_meshes(folder)
    assert np.array_equal(warm.neutral.vertices, first.neutral.vertices)
    assert all(np.array_equal(warm.shapes[k], first.shapes[k]) for k in first.shapes)
    monkeypatch.undo()
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    files[0].write_bytes(b"not a zip file")
    again = load_ict_meshes(folder)  # rebuilt, not an error
    assert np.array_equal(again.shapes["browDown_L"], first.shapes["browDown_L"])
    assert files[0].stat().st_size > 1000


def test_bad_inputs_name_the_path(tmp_path, ict_dir):
    with pytest.raises(BankError, match="no such ICT-FaceKit folder"):
        load_ict_rig(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BankError, match=r"empty: no generic_neutral_mesh\.obj"):
        load_ict_rig(tmp_path / "empty")
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(ict_dir / ict.NEUTRAL_NAME, only / ict.NEUTRAL_NAME)
    with pytest.raises(BankError, match="only: no expression OBJs"):
        load_ict_rig(only)
    (only / ict.ARCHIVE_NAME).write_bytes(b"garbage")
    with pytest.raises(BankError, match="expressions_obj.tar.xz: cannot"):
        load_ict_rig(only, cache=False)
