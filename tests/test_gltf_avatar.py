"""A stream played on an avatar bank, written as the avatar itself (fapstream.gltf.avatar), on the held-out
avatars of tests/avatars.py (glb, gltf + bin, VRM 0.x, VRM 1.0): every original object kept, one animation of the
file's own targets and its head and eye bones, validator-clean; its weights on the file's own targets rebuild
``--export-meshes`` (now in the file's world); the bones turn by the asked FAP angles; a weights-only clip plays
on the user's file; three.js (Chromium) and Blender's importer play it; a moved or edited avatar is one line.

The avatars' banks are built from their true FP vertices (a YAML FP map), not from an FP finder. The file is
evaluated here by this module's own numpy code (node transforms, morph targets, linear blend skinning), with the
importer's accessor decoder."""

from __future__ import annotations

import dataclasses
import json
import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from avatars import write_avatar
from gltf_validator import validate, validator_missing
from scipy.spatial.transform import Rotation

from fapstream.bank.bank import Bank, build_bank
from fapstream.errors import ConfigError
from fapstream.face.pose import head_angles
from fapstream.gltf.writer import Animation, write_gltf
from fapstream.importers.avatar import GltfDocument, load_avatar_rig
from fapstream.mpeg4.fapfile import FapFrame, read_fap, write_fap
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.play import play

ROOT = Path(__file__).resolve().parent.parent
SMILE = ROOT / "samples" / "smile.fap"
SMILE_FRAMES = "10:18"  # the smile growing: every keyframe another mesh
FORMATS = ("glb", "gltf", "vrm0", "vrm1")
REBUILD = 1e-5  # of the face size: the goal is 1e-3; float32 storage leaves about 5e-7
AU = 1e-5  # radians per angle unit (FAPs 23-26, 48-50)
TURN = {48: 2000, 49: -3000, 50: 1500, 23: 4000, 24: 3000, 25: -2000, 26: -1500, 27: 20, 28: 10}  # per frame
APPENDED = ("animations", "buffers", "bufferViews", "accessors", "asset")


@dataclass
class Case:
    avatar: object  # tests/avatars.py TestAvatar
    bank: Bank
    bank_path: Path

    @property
    def meta(self) -> dict:
        return self.bank.meta["rig_meta"]

    @property
    def size(self) -> float:
        n = sum(p["count"] for p in self.meta["primitives"] if p["mesh"] == self.meta["face_mesh"])
        return float(np.linalg.norm(np.ptp(self.bank.neutral[:n], axis=0)))


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> dict[str, Case]:
    """Each format's held-out avatar (seed 0) and its rig bank, built from a YAML map of the true FP vertices."""
    folder = tmp_path_factory.mktemp("avatar_clips")
    out = {}
    for fmt in FORMATS:
        a = write_avatar(folder, fmt)
        fp = folder / f"{fmt}_fp.yaml"
        fp.write_text("fp:\n" + "".join(f'  "{k}": {v}\n' for k, v in sorted(a.fp_vertex.items())))
        bank = build_bank(load_avatar_rig(a.path, fp_map=fp), "rig")
        bank.save(folder / f"{fmt}.npz")
        out[fmt] = Case(a, bank, folder / f"{fmt}.npz")
    return out


@pytest.fixture(scope="module")
def turn_fap(tmp_path_factory) -> Path:
    """Six frames turning the head (pitch, yaw, roll), both eyes (yaw, pitch) and thrusting them, more each frame."""
    path = tmp_path_factory.mktemp("turn") / "turn.fap"
    write_fap(path, [FapFrame.from_values(i, {n: v * i for n, v in TURN.items()}) for i in range(6)], 25.0)
    return path


# ----- the file, evaluated here -------------------------------------------------------------------------


def local_matrix(node: dict, pose: dict | None = None) -> np.ndarray:
    pose = pose or {}
    if node.get("matrix") is not None and not pose:
        return np.asarray(node["matrix"], float).reshape(4, 4).T
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(pose.get("rotation", node.get("rotation", [0, 0, 0, 1]))).as_matrix() * \
        np.asarray(pose.get("scale", node.get("scale", [1, 1, 1])), float)
    m[:3, 3] = pose.get("translation", node.get("translation", [0, 0, 0]))
    return m


def sample(g: GltfDocument, f: int) -> dict[int, dict]:
    """node -> {path: value at keyframe f} of the animation named fapstream."""
    anim = next(a for a in g.doc["animations"] if a.get("name") == "fapstream")
    out: dict[int, dict] = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        n = len(g.read(s["input"], "input"))
        out.setdefault(ch["target"]["node"], {})[ch["target"]["path"]] = g.read(s["output"], "output").reshape(n, -1)[f]
    return out


def world(g: GltfDocument, pose: dict) -> dict[int, np.ndarray]:
    nodes = g.doc["nodes"]
    parent = {c: k for k, n in enumerate(nodes) for c in n.get("children", [])}
    out: dict[int, np.ndarray] = {}

    def at(k):
        if k not in out:
            p = parent.get(k)
            out[k] = (at(p) if p is not None else np.eye(4)) @ local_matrix(nodes[k], pose.get(k))
        return out[k]

    for k in range(len(nodes)):
        at(k)
    return out


def evaluate(g: GltfDocument, primitives: list[dict], pose: dict) -> np.ndarray:
    """(V, 3) the rig's vertices (primitives in the bank's order) where the file puts them in ``pose``: node
    transforms, morph weights (animated, else the node's or mesh's), then skinning or the node's world matrix."""
    W = world(g, pose)
    out = []
    for p in primitives:
        node, mesh = g.doc["nodes"][p["node"]], g.doc["meshes"][p["mesh"]]
        prim = mesh["primitives"][p["primitive"]]
        pos = g.read(prim["attributes"]["POSITION"], "POSITION")
        targets = prim.get("targets") or []
        weights = pose.get(p["node"], {}).get("weights", node.get("weights", mesh.get("weights", [0] * len(targets))))
        for t, w in zip(targets, weights, strict=True):
            if w:
                pos = pos + w * g.read(t["POSITION"], "target")
        if node.get("skin") is None:
            m = W[p["node"]]
            pos = pos @ m[:3, :3].T + m[:3, 3]
        else:
            skin = g.doc["skins"][node["skin"]]
            ibm = g.read(skin["inverseBindMatrices"], "ibm").reshape(-1, 4, 4).transpose(0, 2, 1)
            joints = np.stack([W[j] @ ibm[i] for i, j in enumerate(skin["joints"])])
            J = g.read(prim["attributes"]["JOINTS_0"], "joints", integer=True)
            w = g.read(prim["attributes"]["WEIGHTS_0"], "weights")
            M = np.einsum("nc,ncij->nij", w, joints[J]) / w.sum(1)[:, None, None]
            pos = np.einsum("nij,nj->ni", M[:, :3, :3], pos) + M[:, :3, 3]
        out.append(pos)
    return np.concatenate(out)


def face_meshes(case: Case, clip: Path, f: int) -> tuple[np.ndarray, np.ndarray]:
    """(the file's evaluation of keyframe f, the exported mesh f) of a played clip and its .npz beside it."""
    g = GltfDocument(clip)
    with np.load(clip.with_suffix(".npz")) as z:
        exported = z["positions"][f].astype(np.float64)
    return evaluate(g, case.meta["primitives"], sample(g, f)), exported


def played(case: Case, fap: Path, out: Path, frames: str | None = None, **options) -> Path:
    play(fap, out, PlayOptions(bank=str(case.bank_path), export_meshes=str(out.with_suffix(".npz")), frames=frames,
                               **options))
    return out


# ----- the avatar, kept --------------------------------------------------------------------------------


def test_smile_on_the_avatar_via_the_cli_writes_the_avatar_whose_weights_rebuild_the_exported_meshes(
        cases, tmp_path, fapplay):
    case = cases["glb"]
    out = tmp_path / "out.glb"
    code, _, err = fapplay(SMILE, "--bank", case.bank_path, "-o", out, "--export-meshes", tmp_path / "out.npz",
                           "--frames", SMILE_FRAMES, "-q")
    assert code == 0, err
    g = GltfDocument(out)
    face = g.doc["meshes"][case.meta["face_mesh"]]
    assert face == GltfDocument(case.avatar.path).doc["meshes"][case.meta["face_mesh"]]  # its own targets and names
    with np.load(tmp_path / "out.npz") as z:
        assert np.allclose(z["rig_to_file"], case.avatar.to_file)
        n = len(z["positions"])
    assert n == 8
    worst = moved = 0.0
    for f in range(n):
        ours, exported = face_meshes(case, out, f)
        worst = max(worst, np.abs(ours - exported).max() / case.size)
        moved = max(moved, np.abs(exported - case.avatar.neutral @ case.avatar.to_file[:3, :3].T).max() / case.size)
    print(f"glb: rebuilt from the file's own targets within {worst:.2g} of the face size (motion {moved:.3g})")
    assert moved > 3e-3  # the smile moves the face
    assert worst < REBUILD
    weights = sample(g, n - 1)[case.meta["face_node"]]["weights"]
    names = face["extras"]["targetNames"]
    assert weights[names.index("mouthSmileLeft")] > 0.05


def _json_diff(before: dict, after: dict) -> list[str]:
    """What differs between two glTF JSON documents, besides what a clip appends."""
    problems = [f"top-level {k}" for k in set(before) ^ set(after) if k not in APPENDED]
    for key in set(before) & set(after):
        if key in APPENDED:
            n = len(before[key]) if isinstance(before[key], list) else 0
            if key in ("animations", "accessors") and after[key][:n] != before[key]:
                problems.append(f"{key} changed")
        elif before[key] != after[key]:
            problems.append(f"{key} changed")
    return problems


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_original_object_is_kept_and_one_animation_appended(cases, tmp_path, fmt):
    case = cases[fmt]
    out = played(case, SMILE, tmp_path / "out.glb", SMILE_FRAMES)
    src, dst = GltfDocument(case.avatar.path), GltfDocument(out)
    assert not _json_diff(src.doc, dst.doc), _json_diff(src.doc, dst.doc)
    assert [a["name"] for a in dst.doc["animations"]] == [a["name"] for a in src.doc.get("animations", [])] + \
        ["fapstream"]
    assert {k: v for k, v in dst.doc["asset"].items() if k != "extras"} == src.doc["asset"]
    extras = dst.doc["asset"]["extras"]["fapstream"]
    assert extras["bank"] == case.bank.name and extras["weights_only"] is False and extras["frames"] == [10, 18]
    # the buffers' bytes: every original view holds what it held (one buffer now, the new data after it)
    assert len(dst.doc["buffers"]) == 1
    for i, (a, b) in enumerate(zip(src.doc["bufferViews"], dst.doc["bufferViews"], strict=False)):
        old = src.buffer(a["buffer"], "src")[a.get("byteOffset", 0):][:a["byteLength"]]
        new = dst.buffer(b["buffer"], "dst")[b.get("byteOffset", 0):][:b["byteLength"]]
        assert old == new, f"bufferView {i}"
        assert {k: v for k, v in a.items() if k not in ("buffer", "byteOffset")} == \
            {k: v for k, v in b.items() if k not in ("buffer", "byteOffset")}
    if fmt.startswith("vrm"):
        key = "VRM" if fmt == "vrm0" else "VRMC_vrm"
        assert dst.doc["extensions"][key] == src.doc["extensions"][key] and key in dst.doc["extensionsUsed"]
    # the weights channels: every node showing a mesh the rig's targets move, in that mesh's own target count
    anim = dst.doc["animations"][-1]
    weighted = {ch["target"]["node"] for ch in anim["channels"] if ch["target"]["path"] == "weights"}
    face_nodes = {k for k, n in enumerate(dst.doc["nodes"]) if n.get("mesh") == case.meta["face_mesh"]}
    assert face_nodes <= weighted
    assert case.avatar.nodes["Teeth"] in weighted  # its jawOpen joins the face's
    worst = max(np.abs(np.subtract(*face_meshes(case, out, f))).max() for f in range(8)) / case.size
    print(f"{fmt}: rebuilt within {worst:.2g} of the face size")
    assert worst < REBUILD


@pytest.mark.slow
@pytest.mark.parametrize("fmt", FORMATS)
def test_the_validator_finds_no_errors_and_nothing_the_avatar_had_not(cases, tmp_path, fmt, turn_fap):
    missing = validator_missing()
    if missing:
        pytest.skip(missing)
    case = cases[fmt]
    before = validate(case.avatar.path)
    codes = {m.split()[0] for m in before["messages"]}
    for out in (played(case, turn_fap, tmp_path / "turn.glb"), played(case, SMILE, tmp_path / "smile.gltf", "10:14"),
                played(case, turn_fap, tmp_path / "weights.glb", weights_only=True)):
        report = validate(out)
        print(f"{fmt} {out.name}: {report['errors']} errors, {report['warnings']} warnings "
              f"(the avatar: {before['warnings']})")
        assert report["errors"] == 0, report["messages"]
        assert {m.split()[0] for m in report["messages"]} <= codes, (report["messages"], before["messages"])


def test_a_gltf_output_is_json_and_one_bin_beside_it(cases, tmp_path):
    case = cases["gltf"]  # a .bin and a data: URI buffer in, one .bin out
    out = played(case, SMILE, tmp_path / "clip.gltf", "10:14")
    doc = json.loads(out.read_text())
    assert [b.get("uri") for b in doc["buffers"]] == ["clip.bin"]
    assert (tmp_path / "clip.bin").stat().st_size == doc["buffers"][0]["byteLength"]
    assert max(np.abs(np.subtract(*face_meshes(case, out, f))).max() for f in range(4)) / case.size < REBUILD


# ----- head and eye bones ------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["glb", "vrm0", "vrm1"])
def test_head_and_eye_bones_turn_by_the_asked_fap_angles(cases, tmp_path, turn_fap, fmt):
    case = cases[fmt]
    out = played(case, turn_fap, tmp_path / "turn.glb")
    g = GltfDocument(out)
    A = case.avatar.to_file[:3, :3]
    bones = {r: case.meta["bones"][r]["node"] for r in ("head", "leftEye", "rightEye")}
    rest = world(g, {})
    for f in (1, 5):
        posed = world(g, sample(g, f))

        turn = {k: A.T @ posed[k][:3, :3] @ np.linalg.inv(rest[k][:3, :3]) @ A for k in bones.values()}  # rig axes
        head = turn[bones["head"]]
        assert np.allclose(head_angles(head), np.array([TURN[48], TURN[49], TURN[50]]) * f * AU, atol=1e-6)
        for role, yaw, pitch in (("leftEye", 23, 25), ("rightEye", 24, 26)):
            eye = head.T @ turn[bones[role]]  # the eye's own turn, under the head's
            assert np.allclose(head_angles(eye), np.array([TURN[pitch], TURN[yaw], 0.0]) * f * AU, atol=1e-6), role
        # where the player turns a vertex fully (the face, not the easing neck), the file puts it there too
        ours, exported = face_meshes(case, out, f)
        err = np.linalg.norm(ours - exported, axis=1) / case.size
        eyes = np.concatenate([case.bank.eye_vertices[s] for s in "LR"])
        assert err[eyes].max() < REBUILD  # eyes, thrust included: a rigid child of its bone in every format
        full = case.bank.head_follow >= 1
        assert err[full].max() < REBUILD, err[full].max()  # vrm1 is skinned: the head whole to Head
        # the neck too: an avatar bank's player follows the file's own skin on its head bone (head_follow), blended
        # as linear blend skinning blends it (turning by the share of the angle was 1.8e-3 of the face size off)
        assert err.max() < REBUILD, err.max()
        print(f"{fmt} frame {f}: file vs exported mesh, fully turned vertices {err[full].max():.2g}, eyes "
              f"{err[eyes].max():.2g}, all {err.max():.3g} of the face size")
    paths = {(ch["target"]["node"], ch["target"]["path"]) for ch in g.doc["animations"][-1]["channels"]}
    assert {(bones[r], "rotation") for r in bones} <= paths


def _edited(src: Path, dst: Path, edit) -> Path:
    """A copy of a .glb with its JSON changed by ``edit(doc)`` (the BIN chunk as it was)."""
    data = src.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    edit(doc)
    text = json.dumps(doc).encode()
    text += b" " * ((-len(text)) % 4)
    rest = data[20 + n:]
    dst.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + len(rest)) +
                    struct.pack("<I4s", len(text), b"JSON") + text + rest)
    return dst


def _bank_of(path: Path, case: Case) -> Case:
    """The rig bank of an edited copy of ``case``'s avatar (same vertices, so the same true FPs), saved beside it."""
    fp = {k: int(v) for k, v in case.avatar.fp_vertex.items()}
    bank = build_bank(load_avatar_rig(path, fp_map=fp), "rig")
    bank.save(path.with_suffix(".npz"))
    return Case(case.avatar, bank, path.with_suffix(".npz"))


def _bank_on(path: Path, case: Case) -> Case:
    """``case``'s bank as if built from a copy of its avatar at ``path`` (the same file: its rig is the same)."""
    bank = dataclasses.replace(case.bank, meta={**case.bank.meta, "rig_meta": {**case.meta, "source": str(path)}})
    bank.save(path.with_suffix(".npz"))
    return Case(case.avatar, bank, path.with_suffix(".npz"))


@pytest.mark.slow
def test_without_a_head_bone_the_top_level_nodes_turn_and_eye_mesh_nodes_carry_the_eyes(cases, tmp_path, turn_fap):
    case = cases["glb"]
    renamed = {"Head": "Skull", "LeftEye": "OrbitL", "RightEye": "OrbitR"}

    def rename(doc):
        for node in doc["nodes"]:
            node["name"] = renamed.get(node.get("name"), node.get("name"))

    bare = _bank_of(_edited(case.avatar.path, tmp_path / "bare.glb", rename), case)
    assert "head" not in bare.meta["bones"]
    eye_nodes = {bare.meta["bones"][r]["node"] for r in ("leftEye", "rightEye")}
    doc = GltfDocument(case.avatar.path).doc
    assert {doc["nodes"][k]["name"] for k in eye_nodes} == {"Eye_L", "Eye_R"}  # the eyes' mesh nodes, off-centre
    out = played(bare, turn_fap, tmp_path / "turn.glb")
    g = GltfDocument(out)
    channels = {(ch["target"]["node"], ch["target"]["path"]) for ch in g.doc["animations"][-1]["channels"]}
    movers = sorted({p["node"] for p in bare.meta["primitives"]})  # Face, Eye_L, Eye_R, Teeth: none under another
    assert {(k, "rotation") for k in movers} | {(k, "translation") for k in movers} <= channels
    for f in (1, 5):
        ours, exported = face_meshes(bare, out, f)
        err = np.linalg.norm(ours - exported, axis=1) / bare.size
        assert err[bare.bank.head_follow >= 1].max() < REBUILD  # about the rig's pivot, as the player turns it
        for s in "LR":
            assert err[bare.bank.eye_vertices[s]].max() < REBUILD


def test_a_head_bone_given_as_a_matrix_is_written_as_its_trs(cases, tmp_path, turn_fap):
    case = cases["glb"]
    head = case.meta["bones"]["head"]["node"]

    def as_matrix(doc):
        node = doc["nodes"][head]
        node["matrix"] = [float(v) for v in local_matrix(node).T.ravel()]
        for key in ("translation", "rotation", "scale"):
            node.pop(key, None)

    src = _edited(case.avatar.path, tmp_path / "matrix.glb", as_matrix)
    mat = _bank_on(src, case)  # the same nodes' world: the same rig
    out = played(mat, turn_fap, tmp_path / "turn.glb")
    node = GltfDocument(out).doc["nodes"][head]
    assert "matrix" not in node
    assert np.allclose(local_matrix(node), local_matrix(GltfDocument(src).doc["nodes"][head]), atol=1e-7)
    ours, exported = face_meshes(mat, out, 5)
    assert (np.linalg.norm(ours - exported, axis=1)[mat.bank.head_follow >= 1]).max() / mat.size < REBUILD


# ----- weights only ------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["glb", "vrm0", "vrm1"])
def test_a_weights_only_clip_is_the_animation_alone_and_plays_on_the_users_file(cases, tmp_path, turn_fap, fmt):
    case = cases[fmt]
    full = GltfDocument(played(case, turn_fap, tmp_path / "full.glb"))
    only_path = played(case, turn_fap, tmp_path / "only.glb", weights_only=True)
    only, original = GltfDocument(only_path), GltfDocument(case.avatar.path)
    assert only_path.stat().st_size < 20_000 < case.avatar.path.stat().st_size / 100
    for key in ("skins", "materials", "images", "textures", "extensions", "extensionsUsed"):
        assert key not in only.doc, key
    assert [n.get("name") for n in only.doc["nodes"]] == [n.get("name") for n in original.doc["nodes"]]
    assert [len(m["primitives"]) for m in only.doc["meshes"]] == [len(m["primitives"]) for m in original.doc["meshes"]]
    assert [[len(p.get("targets", [])) for p in m["primitives"]] for m in only.doc["meshes"]] == \
        [[len(p.get("targets", [])) for p in m["primitives"]] for m in original.doc["meshes"]]
    assert only.doc["asset"]["extras"]["fapstream"]["weights_only"] is True
    for f in (1, 5):
        on_theirs = evaluate(original, case.meta["primitives"], sample(only, f))
        assert np.abs(on_theirs - evaluate(full, case.meta["primitives"], sample(full, f))).max() == 0.0


# ----- three.js and Blender ----------------------------------------------------------------------------


def three_js_pose(glb: Path, time_s: float, clip: Path | None = None) -> dict:
    """tests/web/pose.js on ``glb`` at ``time_s`` (playing ``clip``'s animation on it when given)."""
    from urllib.parse import urlencode

    from browser import THREE, WEB, StaticServer, get_browser

    folders = {glb.parent} | ({clip.parent} if clip else set())
    assert len(folders) == 1
    with StaticServer({"/three/": THREE, "/web/": WEB, "/assets/": glb.parent}) as server:
        query = {"glb": f"/assets/{glb.name}", "t": repr(time_s)} | ({"clip": f"/assets/{clip.name}"} if clip else {})
        context = get_browser().new_context()
        try:
            page = context.new_page()
            log = []
            page.on("console", lambda m: log.append(m.text))
            page.goto(f"{server.url}/web/pose.html?{urlencode(query, safe='/')}", timeout=120_000)
            page.wait_for_function("window.__poseReady === true || !!window.__poseError", timeout=120_000)
            error = page.evaluate("window.__poseError")
            assert not error, f"{error}: {log[-5:]}"
            return page.evaluate("window.__pose")
        finally:
            context.close()


def _check_three_js(pose: dict, g: GltfDocument, f: int) -> float:
    """Largest difference between three.js's morph influences, bone rotations and translations (per unit of the
    largest) and the file's keyframe f."""
    want = sample(g, f)
    scale = max([np.abs(v["translation"]).max() for v in want.values() if "translation" in v] + [1e-30])
    assert not pose["unbound"], pose["unbound"]
    worst, seen = 0.0, set()
    for obj in pose["objects"]:
        k = obj["node"]
        if obj["influences"] is not None and "weights" in want.get(k, {}):
            worst = max(worst, np.abs(np.array(obj["influences"]) - want[k]["weights"]).max())
            seen.add((k, "weights"))
        if obj["own"] and "rotation" in want.get(k, {}):
            q, r = np.array(obj["q"]), want[k]["rotation"]
            worst = max(worst, min(np.abs(q - r).max(), np.abs(q + r).max()))
            seen.add((k, "rotation"))
        if obj["own"] and "translation" in want.get(k, {}):
            worst = max(worst, np.abs(np.array(obj["p"]) - want[k]["translation"]).max() / scale)
            seen.add((k, "translation"))
    assert seen == {(k, p) for k, paths in want.items() for p in paths}, seen
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["glb", "vrm1"])
def test_three_js_plays_the_animated_avatar_and_the_weights_only_clip_on_it(cases, tmp_path, turn_fap, fmt):
    from browser import browser_missing

    missing = browser_missing()
    if missing:
        pytest.skip(missing)
    case = cases[fmt]
    folder = tmp_path / "site"
    folder.mkdir()
    full = played(case, turn_fap, folder / "full.glb")
    only = played(case, turn_fap, folder / "only.glb", weights_only=True)
    avatar = folder / case.avatar.path.name
    shutil.copy(case.avatar.path, avatar)
    g = GltfDocument(full)
    for f in (2, 5):
        pose = three_js_pose(full, f / 25.0)
        err = _check_three_js(pose, g, f)
        err_only = _check_three_js(three_js_pose(avatar, f / 25.0, only), g, f)
        print(f"{fmt} frame {f}: three.js vs the file: {err:.2g} (the clip), {err_only:.2g} (weights only on the "
              f"avatar); {pose['tracks']} tracks")
        assert err < 1e-5 and err_only < 1e-5


BLENDER = r"""
import bpy, json, sys
try:  # Blender 3.4's importer uses np.bool, which numpy 1.24 removed (Debian 12 ships both)
    import numpy
    numpy.bool = bool
except ImportError:
    pass
path, t = sys.argv[-2], float(sys.argv[-1])
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
scene = bpy.context.scene
frame = t * scene.render.fps / scene.render.fps_base
scene.frame_set(int(frame), subframe=frame - int(frame))
graph = bpy.context.evaluated_depsgraph_get()
out = {}
for o in bpy.data.objects:
    if o.type == "MESH":
        ev = o.evaluated_get(graph)
        mesh = ev.to_mesh()
        out[o.name] = [list(ev.matrix_world @ v.co) for v in mesh.vertices]
        ev.to_mesh_clear()
print("FAPSTREAM" + json.dumps(out))
"""


def blender_meshes(glb: Path, time_s: float) -> dict[str, np.ndarray]:
    """Blender's evaluated meshes of ``glb`` at ``time_s``, by object name, in glTF axes (y up)."""
    r = subprocess.run([shutil.which("blender"), "--background", "--factory-startup", "--python-expr", BLENDER, "--",
                        str(glb), repr(time_s)], capture_output=True, text=True, timeout=600)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("FAPSTREAM")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    return {k: np.array(v).reshape(-1, 3) @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).T  # Blender: z up, y = -z
            for k, v in json.loads(line[len("FAPSTREAM"):]).items()}


@pytest.mark.slow
@pytest.mark.parametrize("fmt, clip", [("glb", "smile"), ("vrm1", "turn")])
def test_blenders_importer_evaluates_the_animated_avatar_to_the_same_mesh(cases, tmp_path, turn_fap, fmt, clip):
    if shutil.which("blender") is None:
        pytest.skip("Blender is not installed")
    case = cases[fmt]
    out = played(case, SMILE if clip == "smile" else turn_fap, tmp_path / "clip.glb",
                 SMILE_FRAMES if clip == "smile" else None)
    f = 5
    theirs = blender_meshes(out, f / 25.0)
    ours, exported = face_meshes(case, out, f)
    # the rig's meshes are the file's in node order, each mesh's primitives one Blender object in their order
    names = {m.get("name"): i for i, m in enumerate(GltfDocument(out).doc["meshes"])}  # the avatars name objects
    # by their nodes, named as their meshes (Blender adds .001 where an armature took the name)
    worst = {}
    for obj, co in theirs.items():
        m = names[obj.split(".")[0]]
        rows = np.concatenate([np.arange(p["first"], p["first"] + p["count"]) for p in case.meta["primitives"]
                               if p["mesh"] == m])
        want = exported if clip == "smile" else ours  # a turn: the file's own skinning, not the player's neck
        worst[obj] = float(np.abs(co - want[rows]).max() / case.size)
    print(f"{fmt} {clip} frame {f}: Blender vs {'exported' if clip == 'smile' else 'the file'}: {worst}")
    assert max(worst.values()) < REBUILD
    assert len(theirs) == len(names)


# ----- bad input ---------------------------------------------------------------------------------------


def _one_line_refusal(fapplay, case: Case, out: Path, *expected: str) -> None:
    code, _, err = fapplay(SMILE, "--bank", case.bank_path, "-o", out, "--frames", "10:12", "-q")
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and all(e in lines[0] for e in expected), lines
    assert not out.exists() and not list(out.parent.glob(f".{out.name}*"))


def test_a_moved_avatar_file_is_one_line_naming_it(cases, tmp_path, fapplay):
    case = cases["glb"]
    shutil.copy(case.avatar.path, tmp_path / "mine.glb")
    moved = _bank_on(tmp_path / "mine.glb", case)
    (tmp_path / "mine.glb").rename(tmp_path / "elsewhere.glb")
    _one_line_refusal(fapplay, moved, tmp_path / "out.glb", str(tmp_path / "mine.glb"), "no such avatar file")


@pytest.mark.parametrize("change", ["vertex", "target name"])
def test_an_edited_avatar_file_is_one_line_naming_it(cases, tmp_path, fapplay, change):
    case = cases["glb"]
    path = tmp_path / "mine.glb"
    shutil.copy(case.avatar.path, path)
    mine = _bank_on(path, case)
    if change == "target name":
        _edited(path, path, lambda doc: doc["meshes"][0]["extras"]["targetNames"].__setitem__(0, "Renamed"))
        why = "face targets differ"
    else:
        g = GltfDocument(path)
        acc = g.doc["accessors"][g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
        offset = 20 + struct.unpack_from("<I", path.read_bytes(), 12)[0] + 8 + \
            g.doc["bufferViews"][acc["bufferView"]].get("byteOffset", 0) + acc.get("byteOffset", 0)
        data = bytearray(path.read_bytes())
        x = struct.unpack_from("<f", data, offset)[0]
        struct.pack_into("<f", data, offset, x + 0.001)  # one vertex a millimetre over
        path.write_bytes(bytes(data))
        why = "vertices moved"
    _one_line_refusal(fapplay, mine, tmp_path / "out.glb", str(path), "changed since bank", why)


def test_region_split_weights_are_refused_on_an_avatar(cases, tmp_path):
    case = cases["glb"]
    K = case.bank.K
    anim = Animation(np.zeros((2, 2, K)), np.zeros((2, 3)), np.zeros((2, 2, 2)), np.zeros((2, 2)), 25.0)
    with pytest.raises(ConfigError, match="one weight each.*2 face regions"):
        write_gltf(tmp_path / "x.glb", case.bank, anim)
    assert not (tmp_path / "x.glb").exists()


def test_a_bank_export_of_an_avatar_bank_is_still_the_bank(cases, tmp_path):
    case = cases["glb"]
    write_gltf(tmp_path / "bank.glb", case.bank)  # no clip: the bank as morph targets and joints, as for any bank
    assert GltfDocument(tmp_path / "bank.glb").doc["meshes"][0]["name"] == "face"


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["glb", "vrm0"])
def test_meshes_exported_in_the_files_world_encode_back_to_the_played_turn(cases, tmp_path, turn_fap, fmt):
    # a VRM 0.x avatar faces -z: its exported meshes are turned 180 degrees from the bank's axes, and the encoder
    # must turn them back (else it reads a half turn of the head)
    from fapstream.bank.encode import encode_file

    case = cases[fmt]
    clip = played(case, turn_fap, tmp_path / "turn.glb")
    back = tmp_path / "back.fap"
    encode_file(str(clip.with_suffix(".npz")), case.bank, str(back))
    asked, got = read_fap(turn_fap).frames, read_fap(back).frames
    assert len(got) == len(asked)
    for a, g in zip(asked, got, strict=True):
        for n in (48, 49, 50):
            assert abs(g.values[n - 1] - a.values[n - 1]) <= 60, f"frame {a.number} FAP {n}"  # 0.6 mrad
