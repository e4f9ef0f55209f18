"""glTF/VRM avatars as rigs (fapstream.importers.avatar), on held-out avatars built from ICT-FaceKit (tests/avatars.py):
every format gives the same rig, vertex numbers follow the file's primitives, names are canonical, node transforms
and the facing are honoured, and every bad input is one line naming the file and the mesh, primitive or target."""

from __future__ import annotations

import base64
import json
import logging
import re
import struct

import numpy as np
import pytest
from avatars import FORMATS, write_avatar, write_cube
from gltf_validator import validate, validator_missing

from fapstream.arkit.names import ARKIT_NAMES
from fapstream.errors import BankError
from fapstream.importers import avatar
from fapstream.importers.avatar import guess_part, load_avatar_rig

TOL = 1e-6  # metres: float32 storage at head size


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The held-out avatar of seed 0 in every format, plus a -Z glb, a second seed and the cubes: written once."""
    folder = tmp_path_factory.mktemp("avatars")
    out = {fmt: write_avatar(folder, fmt) for fmt in FORMATS}
    out["glb-z"] = write_avatar(folder, "glb", name="backwards", facing="-z")
    out["seed1"] = write_avatar(folder, "glb", seed=1)
    out["cube"] = write_cube(folder / "cube.glb")
    out["bare"] = write_cube(folder / "bare.glb", with_targets=False)
    return out


@pytest.fixture(scope="module")
def rigs(written):
    return {k: load_avatar_rig(a.path) for k, a in written.items() if k not in ("cube", "bare")}


# ----- geometry -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_loads_the_true_geometry_in_the_files_vertex_order(written, rigs, fmt):
    a, rig = written[fmt], rigs[fmt]
    assert rig.units == "m"
    assert rig.n_vertices == len(a.neutral)
    assert np.abs(rig.neutral - a.neutral).max() < TOL
    for name, truth in a.targets.items():
        assert np.abs(rig.targets[name] - truth).max() < TOL, name
    # vertex numbers: the primitives in order, each primitive's own vertices, the face's first
    prims = rig.meta["primitives"]
    assert [p["count"] for p in prims] == a.prim_counts
    assert [p["first"] for p in prims] == list(np.cumsum([0] + a.prim_counts[:-1]))
    assert {p["mesh"] for p in prims[:a.n_face_prims]} == {rig.meta["face_mesh"]}
    assert [p["primitive"] for p in prims[:a.n_face_prims]] == [0, 1, 2]
    # the same rig from every format (up to each file's own transform, which the rig undoes)
    assert np.abs(rig.neutral - rigs["glb"].neutral).max() < TOL
    assert np.array_equal(rig.faces, rigs["glb"].faces)


def test_a_second_seed_is_another_face_with_another_vertex_order(written, rigs):
    a, b = written["glb"], written["seed1"]
    assert a.prim_counts == b.prim_counts  # same pieces ...
    assert not np.allclose(a.neutral, b.neutral)  # ... other order and proportions
    es = [np.linalg.norm(x.fp["3.5"] - x.fp["3.6"]) for x in (a, b)]
    assert abs(es[0] - es[1]) > 1e-4
    assert np.abs(rigs["seed1"].neutral - b.neutral).max() < TOL


@pytest.mark.parametrize("fmt", FORMATS)
def test_node_transforms_put_the_head_at_standing_height_in_mpeg4_axes(written, rigs, fmt):
    a, rig = written[fmt], rigs[fmt]
    eyes = rig.eye_centres
    assert 1.55 < eyes["L"][1] < 1.65 and 1.55 < eyes["R"][1] < 1.65  # metres, as the file puts it
    assert eyes["L"][0] > 0.02 and eyes["R"][0] < -0.02  # the face's own left at +x
    nose = rig.neutral[a.fp_vertex["9.3"]]
    assert nose[2] > eyes["L"][2] + 0.01  # the nose in front of the eyes (+z out of the face)
    for s in "LR":
        assert np.linalg.norm(eyes[s] - a.eye_centres[s]) < 1e-5
    assert len(rig.eye_vertices["L"]) == sum(a.prim_counts[3:7]) and len(rig.eye_vertices["R"]) == \
        sum(a.prim_counts[7:11])
    assert np.linalg.norm(rig.pivot - a.head) < 1e-6  # the head bone
    bones = rig.meta["bones"]
    assert {k: bones[k]["node"] for k in ("head", "leftEye", "rightEye")} == \
        {k: a.nodes[k] for k in ("head", "leftEye", "rightEye")}
    assert bones["head"]["from"] == {"vrm0": "VRM humanoid", "vrm1": "VRMC_vrm humanoid"}.get(fmt, "node name")
    # back to the file: rig_to_file takes rig coordinates to the file's world
    to_file = np.array(rig.meta["rig_to_file"])
    assert np.allclose(to_file, a.to_file)
    world_eye = to_file[:3, :3] @ eyes["L"]
    assert (world_eye[0] < 0) == (fmt == "vrm0")  # VRM 0.x faces -Z: its left is at -x in the file


def test_vrm0_faces_minus_z_and_a_plain_glb_that_does_is_turned_by_its_geometry(written, rigs, caplog):
    assert rigs["vrm0"].meta["facing"]["axis"] == "-z"
    assert rigs["vrm0"].meta["facing"]["convention"] == "-z"
    rig = rigs["glb-z"]
    assert rig.meta["facing"]["axis"] == "-z" and rig.meta["facing"]["convention"] == "+z"
    assert np.abs(rig.neutral - written["glb-z"].neutral).max() < TOL
    assert np.abs(rig.neutral - rigs["glb"].neutral).max() < TOL
    with caplog.at_level(logging.WARNING, logger="fapstream.importers.avatar"):
        load_avatar_rig(written["glb-z"].path)
    assert "looks along -z, not +z as glTF files do" in caplog.text
    for fmt in FORMATS:
        assert rigs[fmt].meta["facing"]["how"].startswith("geometry")


def test_the_skinned_face_is_placed_by_its_joints_and_its_node_transform_is_ignored(written, rigs):
    import pygltflib

    g = pygltflib.GLTF2().load_binary(str(written["vrm1"].path))
    face_node = g.nodes[written["vrm1"].nodes["Face"]]
    assert face_node.skin == 0 and face_node.translation != [0, 0, 0]  # a transform a reader must not apply
    assert np.abs(rigs["vrm1"].neutral - written["vrm1"].neutral).max() < TOL
    assert "ignored" in rigs["vrm1"].meta["skinning"]


# ----- names, parts, targets ----------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_targets_carry_the_files_names_and_the_canonical_arkit_names(written, rigs, fmt):
    a, rig = written[fmt], rigs[fmt]
    assert set(ARKIT_NAMES) <= set(rig.targets)
    assert rig.meta["arkit"] == {c: a.file_names[c] for c in ARKIT_NAMES}
    for c in ARKIT_NAMES:
        assert rig.targets[a.file_names[c]] is rig.targets[c]  # one array under both names
    assert set(rig.targets) == set(ARKIT_NAMES) | set(a.file_names.values())
    gaze = {c for c in ARKIT_NAMES if c.startswith("eyeLook")}
    assert set(rig.rig_bank) == set(ARKIT_NAMES) - gaze  # the player turns the eyeballs
    sources = {t["from"] for t in rig.meta["targets"]}
    assert sources == ({"VRM 0.x"} if fmt == "vrm0" else {"extras"})
    if fmt in ("gltf", "vrm0"):
        assert a.file_names["eyeBlinkLeft"] == "EyeBlinkLeft"


def test_vrm0_names_prefer_the_arkit_clip_and_skip_combinations(written, rigs):
    rig = rigs["vrm0"]
    # "JawOpen" and the preset "A" both bind jawOpen's target alone; "Blink" binds two targets and names none
    assert rig.meta["arkit"]["jawOpen"] == "JawOpen"
    assert "A" not in rig.targets and "Blink" not in rig.targets


def test_other_meshes_ride_along_with_their_parts_and_same_named_targets(written, rigs):
    a, rig = written["glb"], rigs["glb"]
    parts = [p["part"] for p in rig.meta["primitives"]]
    eye = ["sclera", "cornea", "iris", "pupil"]
    assert parts == ["skin", "mouth", "lashes"] + eye * 2 + ["teeth", "gums", "tongue"]
    assert set(rig.part_names) == set(parts)
    teeth = slice(sum(a.prim_counts[:-3]), sum(a.prim_counts[:-2]))
    jaw = np.linalg.norm(rig.targets["jawOpen"][teeth], axis=1)
    assert jaw.max() > 0.02  # the lower teeth drop with the jaw (metres)
    table = {t["canonical"]: t for t in rig.meta["targets"]}
    face_mesh, teeth_mesh = rig.meta["face_mesh"], rig.meta["primitives"][-1]["mesh"]
    for c in ARKIT_NAMES:  # the teeth carry the targets that move them
        moves_teeth = bool(np.any(a.targets[c][sum(a.prim_counts[:-3]):]))  # teeth, gums and tongue
        assert table[c]["meshes"] == [face_mesh] + [teeth_mesh] * moves_teeth, c
    assert sum(len(t["meshes"]) == 1 for t in table.values()) > 5
    assert rig.skin_vertices is not None and len(rig.skin_vertices) == a.prim_counts[0]


@pytest.mark.parametrize("names, part", [
    (["F00_000_00_EyeIris_00_EYE", "Face"], ("iris", True)), (["EyeWhite"], ("sclera", True)),
    (["Eyelash"], ("lashes", False)), (["FaceBrow"], ("brows", False)), (["Teeth_mat", "Head"], ("teeth", False)),
    (["Material.001", "Tongue"], ("tongue", False)), ([None, "Body", "Hair_01"], ("hair", False)),
    (["Std_Eye_Occlusion_L"], ("cornea", False)), (["upper eyelid"], ("skin", False)), (["Body"], ("skin", False)),
])
def test_parts_are_guessed_from_material_mesh_and_node_names(names, part):
    assert guess_part(names) == part


# ----- FP maps ------------------------------------------------------------------------------------------


def test_without_fp_map_the_fps_are_found_and_say_where_from(written, rigs):
    from fapstream.face.fpfind import PLACEABLE

    rig = rigs["glb"]
    assert set(rig.fp) == set(PLACEABLE)
    assert all(how.startswith("found: ") for how in rig.meta["fp_from"].values())
    assert "mouthSmileLeft" in rig.meta["fp_from"]["8.3"]
    assert set(rig.meta["fp_missing"]) == {"2.11", "2.12", "2.13", "2.14", "9.8", "9.9", "10.5", "10.6", "10.7",
                                           "10.8", "10.9", "10.10", "11.1", "11.2", "11.3"}
    assert load_avatar_rig(written["glb"].path, find_fps=False).fp == {}  # no finder: no FPs, none required


def test_an_fp_map_dict_or_yaml_is_used_and_checked(written, tmp_path):
    a = written["glb"]
    rig = load_avatar_rig(a.path, fp_map=a.fp_vertex)
    assert rig.fp == a.fp_vertex
    assert all(np.allclose(rig.neutral[v], a.fp[k]) for k, v in rig.fp.items())
    assert rig.meta["fp_problems"] == []
    y = tmp_path / "fp.yaml"
    y.write_text("fp:\n" + "".join(f'  "{k}": {v}\n' for k, v in sorted(a.fp_vertex.items())[:5]))
    rig = load_avatar_rig(a.path, fp_map=y)  # five given, the rest found
    assert rig.fp.items() >= dict(sorted(a.fp_vertex.items())[:5]).items() and len(rig.fp) > 60
    assert rig.meta["fp_map"] == str(y) and rig.meta["fp_from"]["10.10"] == "fp_map"  # given, not found
    y.write_text("fp:\n  2.10: 5\n")
    with pytest.raises(BankError, match=r"fp\.yaml:2: FP id 2\.1 was read as a number"):
        load_avatar_rig(a.path, fp_map=y)
    with pytest.raises(BankError, match=rf"FP 9\.3 -> 999999: expected a vertex index in 0\.\.{len(a.neutral) - 1}"):
        load_avatar_rig(a.path, fp_map={"9.3": 999999})
    with pytest.raises(BankError, match=r"'99\.1' is not an MPEG-4 FDP feature point id"):
        load_avatar_rig(a.path, fp_map={"99.1": 3})


def test_an_fp_finder_plugs_in_and_the_fp_map_overrides_it(written):
    from fapstream.face.fpfind import FpResult
    from fapstream.mpeg4.fapu import REQUIRED_FPS

    a = written["glb"]
    seen = []
    needed = {p: a.fp_vertex[p] for p in REQUIRED_FPS}

    def finder(rig):
        seen.append((dict(rig.fp), rig.n_vertices, "jawOpen" in rig.targets))
        return {**needed, "9.3": a.fp_vertex["9.3"], "2.1": 0}

    rig = load_avatar_rig(a.path, fp_map={"2.1": a.fp_vertex["2.1"]}, find_fps=finder)
    assert seen == [({"2.1": a.fp_vertex["2.1"]}, len(a.neutral), True)]  # the fp_map's entries: anchors
    assert rig.fp == {**needed, "9.3": a.fp_vertex["9.3"], "2.1": a.fp_vertex["2.1"]}
    assert rig.meta["fp_from"]["9.3"] == "found" and rig.meta["fp_from"]["2.1"] == "fp_map"
    # the richer form: where each came from, why the others are missing
    rig = load_avatar_rig(a.path, find_fps=lambda rig: FpResult(needed, {p: "by hand" for p in needed},
                                                                {"9.3": "no nose"}))
    assert rig.meta["fp_from"]["3.5"] == "found: by hand" and rig.meta["fp_missing"] == {"9.3": "no nose"}
    with pytest.raises(BankError, match="FPs found: FP 9.3 -> -1"):
        load_avatar_rig(a.path, find_fps=lambda rig: {"9.3": -1})


def test_an_fp_the_fapu_need_and_nobody_places_is_one_line_naming_it_why_and_how(written):
    from fapstream.face.fpfind import FpResult

    a = written["glb"]
    some = {p: v for p, v in a.fp_vertex.items() if p != "9.15"}
    msg = _refused(a.path, r"cannot place the feature point the FAPU are measured from: 9\.15 \(bottom middle edge "
                           r"of the nose\): no upper lip; give it in an FP map YAML \(fp_map\), "
                           r"e\.g\. \"9\.15\": VERTEX$",
                   find_fps=lambda rig: FpResult(some, {}, {"9.15": "no upper lip"}))
    assert "--" not in msg  # the library names no flag
    assert load_avatar_rig(a.path, fp_map=some, find_fps=False).fp == some  # no finder, nothing required


@pytest.mark.slow
def test_an_avatar_with_its_true_fp_map_builds_a_rig_bank_with_one_entry_per_target(written):
    from fapstream.bank.bank import build_bank

    a = written["vrm0"]
    bank = build_bank(load_avatar_rig(a.path, fp_map=a.fp_vertex), "rig")
    assert bank.K == 52 - 8 and set(bank.labels) <= set(ARKIT_NAMES)
    assert abs(bank.fapu.ES0 - np.linalg.norm(a.fp["3.5"] - a.fp["3.6"])) < 1e-9
    assert bank.units == "m"


# ----- validity of the test avatars ---------------------------------------------------------------------


@pytest.mark.skipif(validator_missing() is not None, reason=str(validator_missing()))
@pytest.mark.parametrize("which", list(FORMATS) + ["cube"])
def test_the_test_avatars_are_valid_gltf(written, which):
    path = written[which] if which == "cube" else written[which].path
    report = validate(path)
    assert report["errors"] == 0, report["messages"][:5]


def test_a_cube_with_targets_loads_but_looks_nowhere_and_has_no_eyes(written):
    _refused(written["cube"], r"nothing face-like to place the MPEG-4 feature points on \(no ARKit-named targets")
    rig = load_avatar_rig(written["cube"], find_fps=False)
    assert set(rig.targets) == {"grow", "lift"} and rig.meta["arkit"] == {}
    assert rig.meta["facing"]["how"].startswith("the file's convention")
    assert rig.eye_vertices == {} and rig.pivot is None and rig.fp == {}


# ----- bad input ----------------------------------------------------------------------------------------


def _tiny() -> dict:
    """A glTF document (data: URI buffer) with a named-target quad: the base every bad input is made from."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    d = np.array([[0, 0, 0.1]] * 4, np.float32)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = pos.tobytes() + d.tobytes() + idx.tobytes() + b"\0\0"
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob), "uri": uri}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48,
                                                                           "byteLength": 48},
                        {"buffer": 0, "byteOffset": 96, "byteLength": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0],
                       "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
                      {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}],
        "meshes": [{"name": "Face", "primitives": [{"attributes": {"POSITION": 0}, "indices": 2,
                                                    "targets": [{"POSITION": 1}]}],
                    "extras": {"targetNames": ["jawOpen"]}}],
        "nodes": [{"name": "Face", "mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }


def _glb(doc: dict) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * ((-len(text)) % 4)
    return struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text)) + struct.pack("<I4s", len(text), b"JSON") + text


def _write(tmp_path, doc, name="bad.gltf"):
    p = tmp_path / name
    p.write_bytes(_glb(doc) if name.endswith((".glb", ".vrm")) else json.dumps(doc).encode())
    return p


def _refused(path, pattern, **kw) -> str:
    with pytest.raises(BankError) as e:
        load_avatar_rig(path, **kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(path)), msg
    assert re.search(pattern, msg), msg
    return msg


def test_the_tiny_base_loads(tmp_path):
    rig = load_avatar_rig(_write(tmp_path, _tiny()), find_fps=False)  # a quad: nothing to find FPs on
    assert rig.n_vertices == 4 and set(rig.targets) == {"jawOpen"}


def test_not_gltf(tmp_path):
    p = tmp_path / "x.glb"
    p.write_text("hello, I am text")
    _refused(p, "not a glTF file")
    p.write_text('{"meshes": []}')
    _refused(p, r"not a glTF 2\.0 file \(asset\.version is None")
    p.write_bytes(struct.pack("<4sII", b"glTF", 1, 20) + b"\0" * 8)
    _refused(p, "binary glTF version 1, expected 2")
    _refused(tmp_path / "none.vrm", "no such avatar file")


def test_no_meshes_and_no_targets(tmp_path):
    doc = _tiny()
    doc["meshes"], doc["nodes"] = [], [{"name": "empty"}]
    _refused(_write(tmp_path, doc), "no meshes")
    doc = _tiny()
    del doc["meshes"][0]["primitives"][0]["targets"]
    _refused(_write(tmp_path, doc), "no morph targets in any mesh")


def test_targets_without_names(tmp_path):
    doc = _tiny()
    del doc["meshes"][0]["extras"]
    _refused(_write(tmp_path, doc), r"mesh 0 'Face' has 1 morph targets but no names \(expected mesh\.extras")


def test_a_target_with_the_wrong_vertex_count(tmp_path):
    doc = _tiny()
    doc["accessors"][1]["count"] = 3
    _refused(_write(tmp_path, doc), r"mesh 0 'Face' primitive 0 target 0 'jawOpen': 3 x 3 values, expected 4 VEC3")


def test_nan_positions(tmp_path):
    doc = _tiny()
    blob = bytearray(base64.b64decode(doc["buffers"][0]["uri"].split(",")[1]))
    blob[0:4] = struct.pack("<f", float("nan"))
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(bytes(blob)).decode()
    _refused(_write(tmp_path, doc), "mesh 0 'Face' primitive 0: POSITION holds NaN or infinite values")


def test_unsupported_mode_and_missing_buffer_file(tmp_path):
    doc = _tiny()
    doc["meshes"][0]["primitives"][0]["mode"] = 1
    _refused(_write(tmp_path, doc), r"mesh 0 'Face' primitive 0: mode 1 \(LINES\) is not supported; expected TRIANGLES")
    doc = _tiny()
    doc["buffers"][0]["uri"] = "face%20data.bin"
    _refused(_write(tmp_path, doc), r"buffer 0: its file 'face%20data.bin' is missing \(looked for .*face data\.bin\)")


def test_a_vrm_without_expressions_warns_and_uses_the_target_names(tmp_path, caplog):
    doc = _tiny()
    doc["extensionsUsed"] = ["VRM"]
    doc["extensions"] = {"VRM": {"specVersion": "0.0", "blendShapeMaster": {"blendShapeGroups": []}}}
    with caplog.at_level(logging.WARNING, logger="fapstream.importers.avatar"):
        rig = load_avatar_rig(_write(tmp_path, doc, "noexpr.vrm"), find_fps=False)
    assert "a VRM 0.x file without expressions binding morph targets: using the meshes' target names" in caplog.text
    assert set(rig.targets) == {"jawOpen"} and rig.meta["vrm"] == "0.x"


def test_files_over_the_size_limit_are_refused(tmp_path, monkeypatch):
    p = _write(tmp_path, _tiny())
    monkeypatch.setattr(avatar, "MAX_FILE_BYTES", 100)
    _refused(p, r"the avatar and its buffers exceed 100 bytes; expected a smaller file")


def test_control_characters_in_names_and_bad_indices_are_refused(tmp_path):
    doc = _tiny()
    doc["meshes"][0]["extras"]["targetNames"] = ["jaw\x1b[2JOpen"]
    _refused(_write(tmp_path, doc), r"target 0: target name 'jaw\\x1b\[2JOpen': expected printable text")
    doc = _tiny()
    doc["meshes"][0]["primitives"][0]["indices"] = 7
    _refused(_write(tmp_path, doc), r"primitive 0: indices: accessor 7 is not an index in 0\.\.2")
    doc = _tiny()
    doc["bufferViews"][0]["byteLength"] = 4000
    _refused(_write(tmp_path, doc), r"POSITION: accessor 0: bufferView 0 .* lies outside its buffer of 110 bytes")


def test_vertex_limits_targets_per_primitive_and_node_cycles(tmp_path, monkeypatch):
    doc = _tiny()
    doc["meshes"][0]["primitives"].append({"attributes": {"POSITION": 0}, "indices": 2})
    _refused(_write(tmp_path, doc), r"mesh 0 'Face': its primitives have 1, 0 targets; glTF requires the same number")
    doc = _tiny()
    doc["nodes"] = [{"children": [1]}, {"mesh": 0, "children": [0]}]
    _refused(_write(tmp_path, doc), "the node graph has a cycle")
    doc = _tiny()
    doc["accessors"][1]["count"] = 10 ** 9
    _refused(_write(tmp_path, doc), r"target 0 'jawOpen': accessor 1: count 1000000000: expected 0\.\.8,000,000 VEC3")
    p = _write(tmp_path, _tiny())
    monkeypatch.setattr(avatar, "MAX_VERTICES", 3)
    _refused(p, "4 vertices in the scene's meshes, expected at most 3")


def test_the_face_is_the_mesh_with_the_most_named_targets(tmp_path):
    doc = _tiny()
    doc["meshes"].insert(0, {"name": "Body", "primitives": [{"attributes": {"POSITION": 0}, "indices": 2,
                                                             "targets": [{"POSITION": 1}] * 3}]})
    doc["meshes"][1]["primitives"][0]["targets"] *= 2
    doc["meshes"][1]["extras"]["targetNames"] = ["jawOpen", "smile"]
    doc["nodes"] = [{"name": "Body", "mesh": 0}, {"name": "Head", "mesh": 1}]
    doc["scenes"] = [{"nodes": [0, 1]}]
    rig = load_avatar_rig(_write(tmp_path, doc), find_fps=False)
    assert rig.meta["face_mesh"] == 1 and set(rig.targets) == {"jawOpen", "smile"}
    assert [p["mesh"] for p in rig.meta["primitives"]] == [1, 0]  # the face's vertices first
    assert rig.meta["ignored_targets"] == {"0": ["target_0", "target_1", "target_2"]}


def test_a_mirroring_node_reverses_the_winding(tmp_path):
    doc = _tiny()
    assert load_avatar_rig(_write(tmp_path, doc), find_fps=False).faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    doc["nodes"][0]["scale"] = [-1, 1, 1]
    rig = load_avatar_rig(_write(tmp_path, doc), find_fps=False)
    assert rig.faces.tolist() == [[0, 2, 1], [0, 3, 2]]  # still facing out of the quad, as glTF renders it
    assert rig.neutral[1, 0] == -1.0


@pytest.mark.slow
def test_an_avatar_bank_names_the_copy_it_was_loaded_from(written, tmp_path, monkeypatch):
    # the bank cache's key leaves out where a rig was read from (the same file elsewhere makes the same bank), so
    # a cached bank must still say which copy this one is: an avatar clip rereads that file
    import shutil

    from fapstream.bank import sources

    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    first, second = tmp_path / "a" / "mine.glb", tmp_path / "b" / "mine.glb"
    for p in (first, second):
        p.parent.mkdir()
        shutil.copy(written["glb"].path, p)
    a = sources.load_bank(str(first))
    sources._built_bank.cache_clear()  # noqa: SLF001 - a second process would start with it empty
    b = sources.load_bank(str(second))
    assert a.meta["rig_meta"]["source"] == str(first)
    assert b.meta["rig_meta"]["source"] == str(second)


def test_an_avatars_head_follow_is_its_own_skin_on_the_head_bone(written, rigs):
    # the player turns each vertex by the share the file's skin gives the head bone (and the joints below it):
    # then a head turn lands where the animated file puts it, neck included
    glb, vrm1 = rigs["glb"], rigs["vrm1"]
    assert glb.head_follow is not None and np.all(glb.head_follow == 1.0)  # the face mesh hangs off Head
    f = vrm1.head_follow
    assert f is not None and f.shape == (vrm1.n_vertices,) and 0.0 <= f.min() and f.max() == 1.0
    face = np.arange(sum(p["count"] for p in vrm1.meta["primitives"] if p["mesh"] == vrm1.meta["face_mesh"]))
    y = vrm1.neutral[face, 1]
    low, high = face[y < np.percentile(y, 3)], face[y > np.percentile(y, 50)]
    assert f[high].min() == 1.0 and f[low].max() < 0.5  # the head whole, the neck's base mostly on Neck
