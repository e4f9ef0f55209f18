"""glTF 2.0 out: the Khronos validator passes every asset, frame i rebuilt from the file alone is the player's
mesh, the skin reproduces the head and eye rotations, and bad input leaves no file."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gltf_validator import validate, validator_missing

from fapstream.bank.sources import load_bank
from fapstream.errors import ConfigError
from fapstream.face.pose import apply_pose, eye_rotation, rotation_matrix
from fapstream.gltf.rebuild import GltfFile
from fapstream.gltf.skin import NECK_LEVELS, axis_angle, quaternion, quaternion_matrix, skeleton
from fapstream.gltf.targets import SPLIT, USED_WEIGHT, WHOLE, target_layout
from fapstream.gltf.writer import Animation, write_gltf
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.play import play
from fapstream.solvers.base import region_layout

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
TOLERANCE = 1e-4  # of the face size: the rebuild must match the player's mesh this closely


def face_size(bank) -> float:
    """The face's extent (model units): the largest side of the skin's bounding box."""
    return float(np.ptp(bank.neutral[bank.skin_vertices], axis=0).max())


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fapstream", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT)


def _assert_valid(path):
    missing = validator_missing()
    if missing:
        pytest.skip(missing)
    report = validate(path)
    assert report["errors"] == 0, report["messages"]
    assert report["warnings"] == 0, report["messages"]
    return report


@pytest.fixture(scope="module")
def head(default_bank):
    return default_bank


@pytest.fixture(scope="module")
def ict(ict_dir):
    return f"ict:{ict_dir}"


def _play_both(tmp, fap, bank="default", **opts):
    """Play ``fap`` into a .glb with the player's own meshes exported beside it; (glb, meshes (F, V, 3))."""
    glb, meshes = tmp / "clip.glb", tmp / "clip.npz"
    play(fap, glb, PlayOptions(bank=bank, export_meshes=str(meshes), **opts))
    with np.load(meshes) as z:
        return glb, z["positions"]


# ------------------------------------------------------------------------------------ the rebuild


def _worst(g: GltfFile, meshes: np.ndarray, frames) -> float:
    """The largest distance of a drawn vertex from the player's (hidden parts, e.g. the cornea, are not in the file)."""
    worst = 0.0
    for i in frames:
        got = g.positions(i)
        drawn = ~np.isnan(got).any(axis=1)
        assert drawn.mean() > 0.9
        worst = max(worst, float(np.abs(got[drawn] - meshes[i][drawn]).max()))
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("sample", ["blink_turn", "smile"])
def test_every_frame_rebuilt_from_the_glb_alone_is_the_players_mesh(tmp_path, head, sample):
    glb, meshes = _play_both(tmp_path, SAMPLES / f"{sample}.fap")
    g = GltfFile(glb)
    assert g.frames() == len(meshes)
    size = face_size(head)
    worst = _worst(g, meshes, range(len(meshes)))
    assert worst <= TOLERANCE * size, f"{sample}: {worst / size:.2e} of the face size"
    if sample == "blink_turn":  # the sample turns the head and the eyes: the skin must be doing real work
        rest = GltfFile(glb).positions(None)
        assert np.nanmax(np.abs(meshes - rest)) > 0.05 * size


@pytest.mark.slow
def test_ict_facekit_frames_rebuild_from_the_glb(tmp_path, ict):
    bank = load_bank(ict)
    glb, meshes = _play_both(tmp_path, SAMPLES / "blink_turn.fap", bank=ict, frames=(0, 60))
    g = GltfFile(glb)
    assert _worst(g, meshes, range(0, len(meshes), 3)) <= TOLERANCE * face_size(bank)
    _assert_valid(glb)


@pytest.mark.slow
def test_whole_face_solutions_use_whole_entry_targets_and_rebuild(tmp_path, head):
    glb, meshes = _play_both(tmp_path, SAMPLES / "smile.fap", solver_options={"regions": "off"})
    g = GltfFile(glb)
    assert set(g.target_names()) <= set(head.labels)
    assert "@" not in "".join(g.target_names())
    assert _worst(g, meshes, range(0, len(meshes), 5)) <= TOLERANCE * face_size(head)


# ------------------------------------------------------------------------------------ the validator


@pytest.mark.slow
def test_clip_bank_export_gltf_and_weights_only_assets_validate(tmp_path):
    r = _cli("samples/blink_turn.fap", "-o", tmp_path / "clip.glb", "-q")
    assert r.returncode == 0, r.stderr
    _assert_valid(tmp_path / "clip.glb")
    r = _cli("bank", "export", "default", "-o", tmp_path / "face.glb")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stderr + r.stdout
    _assert_valid(tmp_path / "face.glb")
    r = _cli("bank", "export", "default", "-o", tmp_path / "face.gltf", "--targets", "whole", "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "face.bin").is_file()
    _assert_valid(tmp_path / "face.gltf")
    r = _cli("samples/blink_turn.fap", "-o", tmp_path / "w.glb", "--weights-only", "--keyframes", "step", "-q")
    assert r.returncode == 0, r.stderr
    _assert_valid(tmp_path / "w.glb")


@pytest.mark.slow
def test_ict_facekit_bank_export_validates(tmp_path, ict):
    r = _cli("bank", "export", ict, "-o", tmp_path / "ict.glb", "-q")
    assert r.returncode == 0, r.stderr
    _assert_valid(tmp_path / "ict.glb")


# ------------------------------------------------------------------------------------ the asset's content


@pytest.mark.slow
def test_targets_names_materials_extras_and_keyframes(tmp_path, head):
    glb = tmp_path / "clip.glb"
    play(SAMPLES / "smile.fap", glb, PlayOptions(seed=3, keyframes="step"))
    g = GltfFile(glb).gltf
    names = g.meshes[0].extras["targetNames"]
    layout = target_layout(head.with_layout(region_layout(head, "auto")), SPLIT)  # what the default solver plays
    assert names == [n for n in layout.names if n in set(names)]  # the targets the clip moves, in the bank's order
    assert all("@" in n for n in names)
    assert "joy_high@brow_left" in layout.names and "joy_high@lower_left" in names
    assert len(g.meshes[0].primitives[0].targets) == len(names)
    assert {m.name for m in g.materials} >= {"skin", "lips", "iris", "teeth"}
    assert "cornea" not in {m.name for m in g.materials}
    extras = g.asset.extras["fapstream"]
    assert extras["solver"] == "ga"
    assert extras["seed"] == 3
    assert extras["fps"] == 25
    assert extras["input"].endswith("smile.fap")
    assert extras["bank"] == head.name
    assert g.asset.generator.startswith("fapstream ")
    samplers = g.animations[0].samplers
    assert {s.interpolation for s in samplers} == {"STEP"}
    times = GltfFile(glb).read(samplers[0].input)[:, 0]
    assert np.allclose(times, np.arange(len(times)) / 25.0)
    # sparse targets: a region-split target holds only the vertices its region moves
    skin = g.meshes[0].primitives[0]  # the first part: the skin
    sparse = [t["POSITION"] for t in skin.targets if g.accessors[t["POSITION"]].sparse]
    assert len(sparse) > len(names) // 2
    # parts hold their own vertices: together they cover every drawn vertex, the skin only its own
    counts = [g.accessors[p.attributes.POSITION].count for p in g.meshes[0].primitives]
    assert counts[0] < head.V
    assert sum(counts) >= head.V - len(np.concatenate(list(head.eye_vertices.values())))
    assert all(b.byteOffset % 4 == 0 for b in g.bufferViews)


@pytest.mark.slow
def test_weights_only_carries_every_target_and_the_clip_only_those_it_moves(tmp_path):
    full, light = tmp_path / "full.glb", tmp_path / "light.glb"
    play(SAMPLES / "blink_turn.fap", full, PlayOptions())
    play(SAMPLES / "blink_turn.fap", light, PlayOptions(weights_only=True))
    a, b = GltfFile(full), GltfFile(light)
    assert os.path.getsize(light) < os.path.getsize(full) / 10
    ca = {(a.gltf.nodes[c.target.node].name, c.target.path): a.read(a.gltf.animations[0].samplers[c.sampler].output)
          for c in a.gltf.animations[0].channels}
    cb = {(b.gltf.nodes[c.target.node].name, c.target.path): b.read(b.gltf.animations[0].samplers[c.sampler].output)
          for c in b.gltf.animations[0].channels}
    assert ca.keys() == cb.keys()
    assert all(np.array_equal(ca[k], cb[k]) for k in ca if k[1] != "weights")
    # the clip keeps the targets whose weight leaves zero, and their columns of the weights keyframes
    every, kept = b.target_names(), a.target_names()
    wb = cb[("face", "weights")].reshape(b.frames(), len(every))
    moved = np.abs(wb).max(axis=0) > USED_WEIGHT
    assert kept == [n for n, m in zip(every, moved, strict=True) if m]
    assert 0 < len(kept) < len(every)
    assert np.array_equal(ca[("face", "weights")].reshape(a.frames(), len(kept)), wb[:, moved])
    assert len(a.gltf.meshes[0].weights) == len(kept)
    assert all(len(p.targets) == len(kept) for p in a.gltf.meshes[0].primitives)
    r = _cli("bank", "export", "default", "-o", tmp_path / "face.glb", "-q")
    assert r.returncode == 0
    assert GltfFile(tmp_path / "face.glb").target_names() == every


# ------------------------------------------------------------------------------------ the skin


def test_quaternions_round_trip_rotations():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = rotation_matrix(*rng.uniform(-1.5, 1.5, 3))
        assert np.allclose(quaternion_matrix(quaternion(R)), R, atol=1e-12)
        axis, angle = axis_angle(R)
        assert np.isclose(np.linalg.norm(axis), 1.0)
        assert 0 <= angle <= np.pi
    assert np.allclose(quaternion(np.eye(3)), [0, 0, 0, 1])
    assert np.allclose(quaternion_matrix(quaternion(np.diag([1.0, -1.0, -1.0]))), np.diag([1.0, -1.0, -1.0]))


def _skinned(sk, positions, head_angles, eyes, thrust):
    """Linear blend skinning of ``positions`` with the skeleton posed (the rebuild's maths, without a file)."""
    rot, trans = sk.pose(head_angles[None], eyes[None], thrust[None])
    local = np.tile(np.eye(4), (len(sk.names), 1, 1))
    for j in range(len(sk.names)):
        local[j, :3, :3] = quaternion_matrix(rot[0, j])
        local[j, :3, 3] = trans[0, j]
    world = np.zeros_like(local)
    for j in range(len(sk.names)):
        world[j] = (world[sk.parent[j]] if sk.parent[j] >= 0 else np.eye(4)) @ local[j]
    mats = world @ sk.inverse_bind
    homo = np.c_[positions, np.ones(len(positions))]
    out = np.zeros_like(positions)
    for c in range(4):
        out += sk.weights[:, c:c + 1] * np.einsum("vij,vj->vi", mats[sk.joints[:, c]], homo)[:, :3]
    return out


def test_the_skin_reproduces_apply_pose_and_its_neck_error_falls_with_the_levels(head):
    size = face_size(head)
    angles = np.array([0.2, -0.35, 0.15])  # a large turn: more than the samples make
    eyes = np.array([[0.3, -0.2], [0.25, -0.1]])
    thrust = np.array([0.05, -0.03])
    pos = head.neutral.copy()
    for side, dz in zip("LR", thrust, strict=True):
        pos[head.eye_vertices[side], 2] += dz
    truth = apply_pose(pos, head.head_pivot, angles, eyes, head.eye_vertices, head.eye_centres, head.head_follow)
    errors = {}
    for levels in (2, 4, NECK_LEVELS):
        sk = skeleton(head, levels)
        out = _skinned(sk, head.neutral, angles, eyes, thrust)
        errors[levels] = np.abs(out - truth).max() / size
    assert errors[NECK_LEVELS] <= TOLERANCE
    # the blend of two rotations one level apart: the error falls about as 1 / levels^2
    assert errors[2] > 3 * errors[4], errors
    assert errors[4] > 8 * errors[NECK_LEVELS], errors
    sk = skeleton(head)
    eye_ids = np.concatenate([head.eye_vertices[s] for s in "LR"])
    assert np.allclose(_skinned(sk, head.neutral, angles, eyes, thrust)[eye_ids], truth[eye_ids], atol=1e-9 * size)
    assert np.allclose(sk.weights.sum(axis=1), 1.0)
    assert (sk.joints[sk.weights == 0] == 0).all()
    rest = _skinned(sk, head.neutral, np.zeros(3), np.zeros((2, 2)), np.zeros(2))
    assert np.allclose(rest, head.neutral, atol=1e-9 * size)


def test_eye_rotation_signs_follow_the_fap_table_in_the_asset(head):
    """A positive eye yaw turns the gaze toward +x in the skinned mesh (as the player's eye_rotation)."""
    sk = skeleton(head)
    eyes = np.array([[0.3, 0.0], [0.3, 0.0]])
    out = _skinned(sk, head.neutral, np.zeros(3), eyes, np.zeros(2))
    ids = head.eye_vertices["L"]
    front = ids[np.argmax(head.neutral[ids, 2])]  # the pupil's front
    assert out[front, 0] > head.neutral[front, 0]
    assert np.allclose(eye_rotation(0.3, 0.0) @ [0, 0, 1], [np.sin(0.3), 0, np.cos(0.3)])


# ------------------------------------------------------------------------------------ bad input


def _one_error_line(r, expect):
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("fapplay: error: "), r.stderr
    assert expect in lines[0], lines[0]


@pytest.mark.parametrize("case, args, expect", [
    ("no folder", ["samples/smile.fap", "-o", "{tmp}/missing/clip.glb"], "missing"),
    ("folder target", ["samples/smile.fap", "-o", "{tmp}/dir.glb"], "dir.glb"),
    ("range", ["samples/smile.fap", "-o", "{tmp}/clip.glb", "--frames", "500:600"], "frames"),
    ("rbf", ["samples/smile.fap", "-o", "{tmp}/clip.glb", "--solver", "rbf"], "rbf solver adds a displacement"),
    ("audio", ["samples/smile.fap", "-o", "{tmp}/clip.glb", "--audio", "samples/smile.fap"], "audio"),
    ("bank export folder", ["bank", "export", "default", "-o", "{tmp}/nowhere/face.glb"], "nowhere"),
    ("bank export kind", ["bank", "export", "default", "-o", "{tmp}/face.obj"], "ends in .glb or .gltf"),
    ("weights-only video", ["samples/smile.fap", "-o", "{tmp}/clip.mp4", "--weights-only"], "weights_only option"),
])
def test_bad_input_is_one_line_and_leaves_no_file(tmp_path, case, args, expect):
    (tmp_path / "dir.glb").mkdir()
    before = set(os.listdir(tmp_path))
    r = _cli(*[a.format(tmp=tmp_path) for a in args])
    _one_error_line(r, expect)
    assert set(os.listdir(tmp_path)) == before


def test_a_bank_with_no_entries_is_refused_before_any_work(tmp_path, head):
    empty = dataclasses.replace(head, labels=(), disp=np.zeros((0, head.V, 3), np.float32), select={}, recipes={})
    with pytest.raises(ConfigError, match="no entries"):
        play(SAMPLES / "smile.fap", tmp_path / "clip.glb", PlayOptions(), bank=empty)
    with pytest.raises(ConfigError, match="no entries"):
        write_gltf(tmp_path / "face.glb", empty)
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
def test_a_failed_write_leaves_nothing(tmp_path, head, monkeypatch):
    import fapstream.gltf.writer as writer

    def broken(self, fh, pad_to=1):  # the buffer is half written, then the write fails
        fh.write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(writer._Packer, "write", broken)
    with pytest.raises(OSError, match="disk full"):
        write_gltf(tmp_path / "face.glb", head)
    with pytest.raises(OSError, match="disk full"):
        write_gltf(tmp_path / "face.gltf", head)
    assert os.listdir(tmp_path) == []


def test_animation_shapes_are_checked():
    with pytest.raises(ConfigError, match="head must be"):
        Animation(np.zeros((3, 4, 5)), np.zeros((2, 3)), np.zeros((3, 2, 2)), np.zeros((3, 2)), 25.0)
    with pytest.raises(ConfigError, match="interpolation"):
        Animation(np.zeros((1, 4, 5)), np.zeros((1, 3)), np.zeros((1, 2, 2)), np.zeros((1, 2)), 25.0, "CUBIC")


def test_whole_targets_refuse_region_weights(head):
    with pytest.raises(ConfigError, match="split targets"):
        target_layout(head, WHOLE).weights(np.zeros((2, 4, head.K)))


@pytest.mark.slow
def test_the_manifest_beside_a_clip_records_it(tmp_path):
    play(SAMPLES / "smile.fap", tmp_path / "clip.glb", PlayOptions(frames=(0, 5)))
    m = json.loads((tmp_path / "clip.glb.json").read_text())
    assert m["frames"] == 5
    assert m["output"].endswith("clip.glb")
