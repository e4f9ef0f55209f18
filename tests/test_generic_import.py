"""Generic mesh-folder import (tests/data/tinyrig) and the OBJ/PLY reader: each error names its file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fapstream.errors import BankError
from fapstream.face.fpcheck import check_fp_map
from fapstream.importers.meshdir import load_mesh_dir
from fapstream.importers.meshio import read_mesh, read_obj, write_obj
from fapstream.mpeg4.fapu import fapu_from_points

TINY = Path(__file__).resolve().parent / "data" / "tinyrig"


@pytest.fixture
def tiny(tmp_path) -> Path:
    """A writable copy of the tiny rig folder."""
    d = tmp_path / "tinyrig"
    shutil.copytree(TINY, d, ignore=shutil.ignore_patterns("*.py"))
    return d


def _edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, count))


# ----- the tiny rig ------------------------------------------------------------------------------------


def test_tiny_rig_imports():
    rig = load_mesh_dir(TINY)
    assert rig.name == "tinyrig"
    assert rig.n_vertices == 301
    assert len(rig.faces) == 528
    assert sorted(rig.targets) == ["AU12_L", "AU12_R", "AU26"]  # file stems; AU26 came from a PLY
    assert check_fp_map(rig.fp_positions()) == []
    f = fapu_from_points(rig.fp_positions())
    assert f.ES0 == pytest.approx(6.6)
    assert f.MW0 == pytest.approx(5.0)
    x = rig.neutral[:, 0]
    d = np.linalg.norm(rig.targets["AU12_L"], axis=1)
    assert d[x > 0].sum() > 10 * d[x < 0].sum()  # the left target moves the face's left (+x)
    assert rig.part_names == ("skin", "lips", "sclera")
    assert np.bincount(rig.face_part).tolist() == [464, 48, 16]
    assert set(rig.eye_vertices) == {"L", "R"}
    assert np.allclose(rig.eye_centres["L"], rig.neutral[289:295].mean(0))  # sphere fit of an octahedron
    assert rig.pivot.tolist() == [0.0, -2.0, 0.0]
    assert len(rig.skin_vertices) == 289
    assert rig.meta["fp_problems"] == []


def test_fp_map_elsewhere_and_another_neutral_name(tiny, tmp_path):
    fp = tmp_path / "map.yaml"
    (tiny / "fp.yaml").rename(fp)
    (tiny / "neutral.obj").rename(tiny / "rest.obj")
    _edit(fp, "neutral: neutral", "neutral: rest")
    rig = load_mesh_dir(tiny, fp_map=fp)
    assert sorted(rig.targets) == ["AU12_L", "AU12_R", "AU26"]
    assert rig.meta["fp_map"] == str(fp)


def test_ignore_and_usemtl_parts(tiny):
    shutil.copy(tiny / "AU12_L.obj", tiny / "draft_smile.obj")
    text = (tiny / "fp.yaml").read_text()
    text = text[:text.index("parts:")] + "ignore: [draft_*]\n"  # no parts section: materials decide
    (tiny / "fp.yaml").write_text(text)
    V, F = read_obj(tiny / "neutral.obj").vertices, read_obj(tiny / "neutral.obj").faces
    lines = [f"v {x} {y} {z}" for x, y, z in V] + ["usemtl Skin"]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[:-16]] + ["usemtl sclera"]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[-16:]]
    (tiny / "neutral.obj").write_text("\n".join(lines) + "\n")
    rig = load_mesh_dir(tiny)
    assert "draft_smile" not in rig.targets
    assert rig.part_names == ("skin", "sclera")
    assert np.bincount(rig.face_part).tolist() == [512, 16]


@pytest.mark.slow
def test_ict_meshes_exported_as_a_folder(ict_dir, tmp_path):
    from fapstream.importers.ict import load_ict_rig

    ict = load_ict_rig(ict_dir)
    folder = tmp_path / "ictset"
    folder.mkdir()
    write_obj(folder / "neutral.obj", ict.neutral, ict.faces)
    for name in ("AU12_L", "AU26", "eyeBlink_x"):
        key = name if name in ict.targets else "AU43_L"
        write_obj(folder / f"{name}.obj", ict.neutral + ict.targets[key], ict.faces)
    (folder / "fp.yaml").write_text("fp:\n" + "".join(f'  "{k}": {v}\n' for k, v in ict.fp.items()))
    rig = load_mesh_dir(folder)
    assert rig.n_vertices == 26719
    assert np.array_equal(rig.faces, ict.faces)
    assert np.allclose(rig.neutral, ict.neutral, atol=1e-6)
    assert np.allclose(rig.targets["AU12_L"], ict.targets["AU12_L"], atol=1e-5)
    assert np.allclose(rig.targets["eyeBlink_x"], ict.targets["AU43_L"], atol=1e-5)
    assert fapu_from_points(rig.fp_positions()) == pytest.approx(fapu_from_points(ict.fp_positions()))
    assert check_fp_map(rig.fp_positions()) == []


# ----- errors: each names the file ---------------------------------------------------------------------


def test_empty_folder(tmp_path):
    (tmp_path / "fp.yaml").write_text('fp: {"2.1": 0}\n')
    with pytest.raises(BankError, match=f"{tmp_path}: no meshes"):
        load_mesh_dir(tmp_path)


def test_missing_folder_and_missing_fp_map(tmp_path, tiny):
    with pytest.raises(BankError, match="nowhere: no such folder"):
        load_mesh_dir(tmp_path / "nowhere")
    (tiny / "fp.yaml").unlink()
    with pytest.raises(BankError, match=r"fp\.yaml: no FP map"):
        load_mesh_dir(tiny)


def test_missing_neutral(tiny):
    (tiny / "neutral.obj").unlink()
    with pytest.raises(BankError, match="no neutral mesh neutral.obj/.ply"):
        load_mesh_dir(tiny)


def test_vertex_count_mismatch_names_file_and_both_counts(tiny):
    V, F = read_obj(tiny / "AU12_R.obj").vertices, read_obj(tiny / "AU12_R.obj").faces
    write_obj(tiny / "AU12_R.obj", np.vstack([V, [[0, 0, 0]]]), F)
    with pytest.raises(BankError, match=r"AU12_R\.obj: 302 vertices, but the neutral mesh .*neutral\.obj has 301"):
        load_mesh_dir(tiny)


def test_face_mismatch(tiny):
    m = read_obj(tiny / "AU12_R.obj")
    F = m.faces.copy()
    F[5] = F[5][::-1]
    write_obj(tiny / "AU12_R.obj", m.vertices, F)
    with pytest.raises(BankError, match=r"AU12_R\.obj: triangle 5 .*neutral"):
        load_mesh_dir(tiny)
    write_obj(tiny / "AU12_R.obj", m.vertices, F[:-1])
    with pytest.raises(BankError, match=r"AU12_R\.obj: 527 triangles, but the neutral mesh .* has 528"):
        load_mesh_dir(tiny)


def test_missing_fapu_points_are_named(tiny):
    _edit(tiny / "fp.yaml", '  "3.5": 216\n', "")
    _edit(tiny / "fp.yaml", '  "9.15": 144\n', "")
    with pytest.raises(BankError, match=r"fp\.yaml: the FP map lacks 3\.5, 9\.15, needed to measure the FAPU"):
        load_mesh_dir(tiny)


def test_fp_vertex_out_of_range(tiny):
    _edit(tiny / "fp.yaml", '"9.3": 161', '"9.3": 9999')
    with pytest.raises(BankError, match=r"fp\.yaml:\d+: FP 9\.3 -> vertex 9999, outside 0\.\.300 \(.*neutral\.obj"):
        load_mesh_dir(tiny)


def test_unquoted_fp_id_is_refused(tiny):
    _edit(tiny / "fp.yaml", '"11.1": 263', "11.10: 263")
    with pytest.raises(BankError, match=r"fp\.yaml:\d+: FP id 11\.1 was read by YAML as a number; .*quoted"):
        load_mesh_dir(tiny)


def test_unknown_fp_id_and_bad_yaml(tiny):
    _edit(tiny / "fp.yaml", '"11.1": 263', '"12.1": 263')
    with pytest.raises(BankError, match=r"fp\.yaml:\d+: '12\.1' is not an MPEG-4 FDP"):
        load_mesh_dir(tiny)
    (tiny / "fp.yaml").write_text("fp: {\n")
    with pytest.raises(BankError, match=r"fp\.yaml"):
        load_mesh_dir(tiny)


def test_nan_coordinate_names_file_and_line(tiny):
    _edit(tiny / "AU12_L.obj", "\nv ", "\nv nan ", 3)
    text = (tiny / "AU12_L.obj").read_text().splitlines()
    line = next(i for i, t in enumerate(text, 1) if t.startswith("v nan"))
    with pytest.raises(BankError, match=rf"AU12_L\.obj:{line}: .*non-finite"):
        load_mesh_dir(tiny)


def test_malformed_and_unreadable_files(tiny):
    _edit(tiny / "AU12_L.obj", "\nv ", "\nv 1.0 oops\nv ")
    with pytest.raises(BankError, match=r"AU12_L\.obj:2: malformed vertex line 'v 1\.0 oops'"):
        load_mesh_dir(tiny)
    shutil.copy(TINY / "AU12_L.obj", tiny / "AU12_L.obj")
    (tiny / "AU26.ply").write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(BankError, match=r"AU26\.ply: cannot read PLY mesh"):
        load_mesh_dir(tiny)
    (tiny / "AU26.ply").unlink()
    (tiny / "AU26.obj").write_bytes(b"\xff\xfe not a mesh")
    with pytest.raises(BankError, match=r"AU26\.obj: no vertices"):
        load_mesh_dir(tiny)


def test_duplicate_stems_and_unknown_part(tiny):
    shutil.copy(tiny / "AU12_L.obj", tiny / "AU26.obj")
    with pytest.raises(BankError, match=r"AU26\.(obj|ply): two meshes are named 'AU26'"):
        load_mesh_dir(tiny)
    (tiny / "AU26.obj").unlink()
    _edit(tiny / "fp.yaml", "  sclera:", "  scales:")
    with pytest.raises(BankError, match=r"fp\.yaml:\d+: unknown part 'scales'"):
        load_mesh_dir(tiny)


# ----- the OBJ reader ---------------------------------------------------------------------------------


def test_obj_keeps_v_order_fans_polygons_and_resolves_relative_indices(tmp_path):
    p = tmp_path / "poly.obj"
    p.write_text(
        "# a quad with UVs and normals, then a pentagon with relative indices\n"
        "mtllib x.mtl\no thing\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "usemtl A\ns off\n"
        "f 1/1/1 2/2/1 3/3/1 4/4/1\n"
        "v 2 0 0\nv 3 0 0\nv 3 1 0\nv 2.5 2 0\nv 2 1 0\n"
        "usemtl B\ng part\n"
        "f -5//1 -4//1 -3//1 -2//1 -1//1\n"
        "l 1 2\n"
    )
    m = read_obj(p)
    assert m.vertices.shape == (9, 3)
    assert m.vertices[4].tolist() == [2, 0, 0]
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [4, 7, 8]]
    assert m.face_poly.tolist() == [0, 0, 1, 1, 1]
    assert m.n_polygons == 2
    assert [m.materials[i] for i in m.face_material] == ["A", "A", "B", "B", "B"]


def test_obj_errors_name_file_and_line(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    with pytest.raises(BankError, match=r"bad\.obj:4: face refers to vertex 4, outside 1\.\.3"):
        read_obj(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n")
    with pytest.raises(BankError, match=r"bad\.obj:4: malformed face line"):
        read_obj(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n")
    with pytest.raises(BankError, match=r"bad\.obj:4: face refers to vertex -4"):
        read_obj(p)
    p.write_text("v 0 0 0\nv 1 inf 0\n")
    with pytest.raises(BankError, match=r"bad\.obj:2: vertex has a non-finite coordinate"):
        read_obj(p)
    with pytest.raises(BankError, match=r"missing\.obj: cannot read"):
        read_obj(tmp_path / "missing.obj")
    with pytest.raises(BankError, match=r"\.stl: unsupported mesh format"):
        read_mesh(tmp_path / "x.stl")


def test_obj_extra_vertex_columns_and_round_trip(tmp_path):
    p = tmp_path / "c.obj"
    p.write_text("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1  # coloured\nf 1 2 3\n")
    m = read_obj(p)
    assert m.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    V = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32).astype(float)
    F = np.array([[0, 1, 2], [2, 3, 4]])
    write_obj(tmp_path / "r.obj", V, F, header="round trip")
    r = read_obj(tmp_path / "r.obj")
    assert np.array_equal(r.vertices, V)
    assert np.array_equal(r.faces, F)
