"""Small glTF clips: a clip carries only the targets it moves, quantised (KHR_mesh_quantization) by default and
optionally meshopt-compressed by gltfpack (EXT_meshopt_compression); the quantised asset evaluates to the
player's meshes, a 3-second clip is at most 3 MB, and a missing gltfpack is one line before any work."""

import os

import numpy as np
import pytest
from gltf_validator import validate, validator_missing
from test_gltf import SAMPLES, TOLERANCE, face_size

from fapstream.errors import ConfigError, MissingDependency
from fapstream.gltf import meshopt
from fapstream.gltf.quantize import SHORT_MAX, MeshSpace, quantized_deltas, skin_weights, snorm, unorm_weights
from fapstream.gltf.rebuild import GltfFile
from fapstream.gltf.targets import USED_WEIGHT, TargetLayout
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.play import play

QUANTIZED = 5e-5  # of the face size: a quantised clip's frames against the float clip's (measured 3.4e-5, smile)
MAX_3S_BYTES = 3_000_000  # a 3-second clip on the built-in head, default encoding (issue 26)
THREE_SECONDS = (0, 75)  # 25 fps; the first 3 s of speech.fap are the 3-second clip of scripts/bench_gltf.py


def _valid(path, infos=()):
    """The validator's report: no error, no warning, and no info beyond ``infos`` (message codes)."""
    missing = validator_missing()
    if missing:
        pytest.skip(missing)
    report = validate(path)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    assert {m.split()[0] for m in report["messages"]} <= set(infos), report["messages"]
    return report


def _gltfpack_missing() -> str | None:
    exe = meshopt.find_gltfpack()
    if exe is None:
        return "gltfpack is not installed (npm ci)"
    return None if meshopt._why_not(exe) is None else f"gltfpack at {exe} does not run"


def _weights(g: GltfFile) -> np.ndarray:
    """(F, N) morph weights keyframes of the first animation."""
    a = g.gltf.animations[0]
    ch = next(c for c in a.channels if c.target.path == "weights")
    return g.read(a.samplers[ch.sampler].output).reshape(g.frames(), -1)


# ------------------------------------------------------------------------------------ used targets


def test_used_targets_are_those_whose_weight_leaves_zero_in_order():
    layout = TargetLayout(("a@1", "a@2", "b@1", "b@2"), np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]), "split")
    solved = np.zeros((3, 2, 2), np.float32)  # (frames, regions, entries)
    solved[1, 1, 0] = 0.25  # a@2 on one frame
    solved[2, 0, 1] = -0.5  # b@1, negative
    solved[0, 1, 1] = USED_WEIGHT / 2  # b@2 never leaves zero by more than the epsilon
    used = layout.used(solved)
    assert used.names == ("a@2", "b@1")
    assert np.array_equal(used.weights(solved), layout.weights(solved)[:, [1, 2]])
    assert len(layout.used(np.zeros_like(solved))) == 0


# ------------------------------------------------------------------------------------ the numbers


def test_the_mesh_space_is_undone_by_the_bind_matrices_about_the_root():
    root = np.array([0.5, -2.0, 1.0])
    space = MeshSpace.for_deltas(3.2, root)
    assert space.scale == 4.0
    x = np.random.default_rng(0).normal(size=(50, 3)) * 10
    m = space.positions(x)
    back = m.astype(np.float64) @ space.bind()[:3, :3].T + space.bind()[:3, 3]
    assert np.allclose(back, x, atol=1e-5)
    # the root joint's inverse bind matrix is a translation by -root: the root stays where the skin says it is
    ibm_root = np.eye(4)
    ibm_root[:3, 3] = -root
    bind = np.linalg.inv(ibm_root @ space.bind())  # what an importer takes for the root's rest (Blender)
    assert np.allclose(bind[:3, 3], root)  # its translation: the root's own; only the scale differs
    assert np.allclose(bind[:3, :3], np.eye(3) / space.scale)
    assert MeshSpace.for_deltas(0.0, root).scale == 1.0


def test_normalized_integers_follow_the_specs_equations():
    f = np.array([[-1.0, -0.5, 0.0], [1e-5, 0.5, 1.0], [2.0, -3.0, 0.25]])
    assert np.array_equal(snorm(f, 16), np.round(np.clip(f, -1, 1) * 32767).astype(np.int16))
    assert np.array_equal(snorm(f, 8), np.round(np.clip(f, -1, 1) * 127).astype(np.int8))
    w = np.random.default_rng(1).dirichlet(np.ones(4), size=1000).astype(np.float32)
    w[:10] = [1, 0, 0, 0]
    q = unorm_weights(w)
    assert (q.astype(np.int64).sum(axis=1) == 65535).all()
    assert np.abs(q / 65535.0 - w).max() < 2 / 65535
    joints = np.tile(np.array([3, 2, 1, 5], np.uint8), (1000, 1))
    j, qq = skin_weights(joints, w)
    assert (j[qq == 0] == 0).all() and (j[qq > 0] == joints[qq > 0]).all()


def test_deltas_are_quantised_at_the_clips_weights_within_half_a_step():
    rng = np.random.default_rng(2)
    space = MeshSpace.for_deltas(3.0, np.zeros(3))
    d_pos = (rng.normal(size=(2000, 3)) * np.logspace(-6, 0, 2000)[:, None]).astype(np.float32)
    d_nrm = (rng.normal(size=(2000, 3)) * 0.1).astype(np.float32)
    half = space.scale * 0.5 / SHORT_MAX
    for reach in (1.0, 0.2, 0.003):
        pos, nrm = quantized_deltas(d_pos, d_nrm, space, reach)
        top = 127 if pos.dtype == np.int8 else 32767
        assert pos.dtype == (np.int8 if reach <= 127 / 32767 else np.int16)
        stored = pos.astype(np.float64) / top * space.scale
        assert np.abs(stored - d_pos).max() * reach <= half * (1 + 1e-6), reach  # what the clip can show
        assert nrm.dtype == np.int8
        assert np.abs(nrm / 127.0 - d_nrm).max() * reach <= 0.5 / 127 * (1 + 1e-6)
    pos1, _ = quantized_deltas(d_pos, d_nrm, space, 1.0)  # at full weight: plain rounding
    assert np.array_equal(pos1, snorm(d_pos / space.scale, 16))
    big = d_nrm * 20  # components beyond [-1, 1] keep their float
    assert quantized_deltas(d_pos, big, space)[1].dtype == np.float32


# ------------------------------------------------------------------------------------ the assets


@pytest.mark.slow
def test_a_three_second_clip_is_small_quantised_and_valid(tmp_path):
    glb = tmp_path / "clip.glb"
    play(SAMPLES / "speech.fap", glb, PlayOptions(frames=THREE_SECONDS))
    size = os.path.getsize(glb)
    print(f"3-second clip (speech.fap 0:75), default encoding: {size / 1e6:.2f} MB")
    assert size <= MAX_3S_BYTES
    g = GltfFile(glb).gltf
    assert g.extensionsUsed == ["KHR_mesh_quantization"] == g.extensionsRequired
    assert g.asset.extras["fapstream"]["encoding"] == "quantized"
    prim = g.meshes[0].primitives[0]
    acc = g.accessors
    assert acc[prim.attributes.NORMAL].componentType == 5120 and acc[prim.attributes.NORMAL].normalized
    assert acc[prim.attributes.WEIGHTS_0].componentType == 5123 and acc[prim.attributes.WEIGHTS_0].normalized
    moved = [t for t in prim.targets if acc[t["POSITION"]].sparse is not None]
    assert moved and {acc[t["POSITION"]].componentType for t in moved} <= {5122, 5120}
    assert all(acc[t["POSITION"]].normalized for t in moved)
    assert all(b.byteOffset % 4 == 0 and (b.byteStride or 4) % 4 == 0 for b in g.bufferViews)
    _valid(glb)


@pytest.mark.slow
@pytest.mark.parametrize("sample", ["blink_turn", "smile"])
def test_the_quantised_clip_evaluates_to_the_players_meshes(tmp_path, default_bank, sample):
    """blink_turn turns the head and the eyes (the skin's work); smile moves the most targets (the deltas')."""
    meshes = tmp_path / "m.npz"
    q, f = tmp_path / "q.glb", tmp_path / "f.glb"
    play(SAMPLES / f"{sample}.fap", q, PlayOptions(export_meshes=str(meshes), frames=THREE_SECONDS))
    play(SAMPLES / f"{sample}.fap", f, PlayOptions(gltf_encoding="float", frames=THREE_SECONDS))
    with np.load(meshes) as z:
        player = z["positions"]
    size = face_size(default_bank)
    gq, gf = GltfFile(q), GltfFile(f)
    assert gq.target_names() == gf.target_names()
    assert np.array_equal(_weights(gq), _weights(gf))
    to_player = to_float = 0.0
    for i in range(0, len(player), 2):
        a, b = gq.positions(i), gf.positions(i)
        drawn = ~np.isnan(a).any(axis=1)
        to_player = max(to_player, float(np.abs(a[drawn] - player[i][drawn]).max()))
        to_float = max(to_float, float(np.abs(a[drawn] - b[drawn]).max()))
    print(f"{sample}: quantised vs player {to_player / size:.1e}, vs float {to_float / size:.1e} of the face size; "
          f"{os.path.getsize(q) / 1e6:.2f} MB against {os.path.getsize(f) / 1e6:.2f} MB")
    assert to_player <= TOLERANCE * size
    assert to_float <= QUANTIZED * size
    assert os.path.getsize(q) < os.path.getsize(f) / 2
    assert not GltfFile(f).gltf.extensionsUsed
    _valid(f)


@pytest.mark.slow
def test_a_quantised_gltf_pair_and_a_quantised_bank_export_validate(tmp_path, default_bank):
    from fapstream.gltf.writer import write_gltf

    play(SAMPLES / "blink_turn.fap", tmp_path / "clip.gltf", PlayOptions(frames=(0, 25)))
    assert (tmp_path / "clip.bin").is_file()
    _valid(tmp_path / "clip.gltf")
    size = write_gltf(tmp_path / "bank.glb", default_bank, encoding="quantized")  # every target, any weight
    g = GltfFile(tmp_path / "bank.glb")
    assert size < write_gltf(tmp_path / "float.glb", default_bank) / 2
    assert g.target_names() == GltfFile(tmp_path / "float.glb").target_names()
    rest = g.positions(None)
    drawn = ~np.isnan(rest).any(axis=1)
    assert np.abs(rest[drawn] - default_bank.neutral[drawn]).max() <= 1e-6 * face_size(default_bank)
    _valid(tmp_path / "bank.glb")


@pytest.mark.slow
def test_a_meshopt_clip_validates_and_keeps_the_float_weights(tmp_path):
    missing = _gltfpack_missing()
    if missing:
        pytest.skip(missing)
    m, q = tmp_path / "clip.glb", tmp_path / "q.glb"
    play(SAMPLES / "speech.fap", m, PlayOptions(gltf_encoding="meshopt", frames=THREE_SECONDS))
    play(SAMPLES / "speech.fap", q, PlayOptions(frames=THREE_SECONDS))
    print(f"3-second clip, meshopt: {os.path.getsize(m) / 1e6:.2f} MB")
    assert os.path.getsize(m) < os.path.getsize(q) * 0.7
    _valid(m, infos={"UNSUPPORTED_EXTENSION"})  # the validator cannot look inside meshopt buffers
    gm, gq = GltfFile(m), GltfFile(q)
    doc = gm.gltf
    assert set(doc.extensionsRequired) == {"KHR_mesh_quantization", "EXT_meshopt_compression"}
    assert gm.target_names() == gq.target_names()
    assert gm.frames() == gq.frames()
    face = next(n for n in doc.nodes if n.name == "face")
    assert face.mesh is not None and face.skin is not None
    assert all(n.name for n in doc.nodes)  # gltfpack's unnamed mesh node is folded back
    a = doc.animations[0]
    ch = next(c for c in a.channels if c.target.path == "weights")
    acc = doc.accessors[a.samplers[ch.sampler].output]
    assert acc.componentType == 5126 and not acc.normalized  # float, negative weights included
    assert doc.bufferViews[acc.bufferView].extensions in (None, {})  # not compressed: read it as is
    assert np.array_equal(gm.read(a.samplers[ch.sampler].output).reshape(gm.frames(), -1), _weights(gq))
    assert (_weights(gq) < 0).any()  # the clip has negative weights, which gltfpack's 8 bits would clip


@pytest.mark.slow
def test_a_clip_that_moves_no_target_has_none_and_validates(tmp_path, default_bank):
    from fapstream.gltf.writer import Animation, write_gltf
    from fapstream.solvers.base import region_layout

    bank = default_bank.with_layout(region_layout(default_bank, "auto"))
    F = 5
    head = np.zeros((F, 3))
    head[:, 1] = np.linspace(0.0, 0.3, F)  # the head turns; no expression
    anim = Animation(np.zeros((F, bank.regions.shape[1], bank.K)), head, np.zeros((F, 2, 2)), np.zeros((F, 2)), 25.0)
    write_gltf(tmp_path / "still.glb", bank, anim, encoding="quantized", used_targets=True)
    g = GltfFile(tmp_path / "still.glb")
    assert g.target_names() == []
    assert not g.gltf.meshes[0].weights and not any(p.targets for p in g.gltf.meshes[0].primitives)
    assert {c.target.path for c in g.gltf.animations[0].channels} == {"rotation"}
    assert g.frames() == F
    _valid(tmp_path / "still.glb")


def _meshopt_decoded(src, dst) -> GltfFile:
    """``src`` decoded by three.js's MeshoptDecoder (tests/js/meshopt_decode.mjs) into a plain .glb at ``dst``."""
    import subprocess

    from gltf_validator import ROOT

    r = subprocess.run(["node", str(ROOT / "tests" / "js" / "meshopt_decode.mjs"), str(src), str(dst)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return GltfFile(dst)


@pytest.mark.slow
def test_the_decoded_meshopt_clip_is_valid_and_evaluates_to_the_players_meshes(tmp_path, default_bank):
    """What MeshoptDecoder hands three.js: the validator sees all of it, and its frames are the player's (vertices
    matched by rest position part by part: gltfpack reorders them and drops _VERTEX)."""
    from scipy.spatial import cKDTree

    missing = _gltfpack_missing() or validator_missing()
    if missing:
        pytest.skip(missing)
    m, q, meshes = tmp_path / "m.glb", tmp_path / "q.glb", tmp_path / "m.npz"
    play(SAMPLES / "blink_turn.fap", m, PlayOptions(gltf_encoding="meshopt", frames=THREE_SECONDS))
    play(SAMPLES / "blink_turn.fap", q, PlayOptions(export_meshes=str(meshes), frames=THREE_SECONDS))
    d, gq = _meshopt_decoded(m, tmp_path / "d.glb"), GltfFile(q)
    _valid(tmp_path / "d.glb")
    with np.load(meshes) as z:
        player = z["positions"]
    g = d.gltf
    node = d.mesh_node()
    skin = g.skins[g.nodes[node].skin]
    ibm = d.read(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)

    def skinning(anim):
        world = d._world(anim)
        return np.stack([world[j] @ ibm[k] for k, j in enumerate(skin.joints)])

    size = face_size(default_bank)
    ours = {gq.gltf.materials[p.material].name: p for p in gq.gltf.meshes[0].primitives}
    rest, still = gq.positions(None), skinning({})
    parts = []
    for p in g.meshes[0].primitives:
        ids = np.rint(gq.read(ours[g.materials[p.material].name].attributes._VERTEX)[:, 0]).astype(np.int64)
        gap, nearest = cKDTree(rest[ids]).query(d._posed(p, np.zeros(len(p.targets or [])), still))
        assert gap.max() <= 1e-4 * size  # gltfpack's 16-bit positions
        parts.append((p, ids[nearest]))
    worst = 0.0
    for i in range(0, len(player), 3):
        anim = d._animated(i)
        mats = skinning(anim)
        for p, ids in parts:
            worst = max(worst, float(np.abs(d._posed(p, anim[(node, "weights")], mats) - player[i][ids]).max()))
    print(f"meshopt (decoded) vs player: {worst / size:.1e} of the face size")
    assert worst <= TOLERANCE * size


# ------------------------------------------------------------------------------------ what is refused


def _one_line(r, expect):
    lines = [ln for ln in r.err.strip().splitlines() if ln]
    assert r.code == 2, r.err
    assert len(lines) == 1 and lines[0].startswith("fapplay: error: "), r.err
    assert expect in lines[0], lines[0]


def test_a_missing_gltfpack_is_one_line_before_any_work(tmp_path, monkeypatch, fapplay):
    import fapstream.gltf.writer as writer

    monkeypatch.delenv(meshopt.ENV, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setattr(meshopt, "CHECKOUT", tmp_path / "no" / "gltfpack")

    def built(*a, **k):
        raise AssertionError("the asset was built before gltfpack was found")

    monkeypatch.setattr(writer, "_build", built)
    out = tmp_path / "out"
    out.mkdir()
    r = fapplay(SAMPLES / "smile.fap", "-o", out / "clip.glb", "--gltf-encoding", "meshopt")
    _one_line(r, "gltfpack, which is not installed: `npm install -g gltfpack`")
    assert os.listdir(out) == []
    with pytest.raises(MissingDependency, match="FAPSTREAM_GLTFPACK"):
        play(SAMPLES / "smile.fap", out / "clip.glb", PlayOptions(gltf_encoding="meshopt"))
    broken = tmp_path / "gltfpack"
    broken.write_text("#!/bin/sh\nexit 3\n")
    broken.chmod(0o755)
    monkeypatch.setenv(meshopt.ENV, str(broken))
    r = fapplay(SAMPLES / "smile.fap", "-o", out / "clip.glb", "--gltf-encoding", "meshopt")
    _one_line(r, f"{broken} does not run")
    assert os.listdir(out) == []


@pytest.mark.parametrize("name, opts, expect", [
    ("clip.gltf", {}, "the meshopt encoding writes a .glb"),
    ("clip.glb", {"weights_only": True}, "a weights-only clip has no mesh"),
])
def test_meshopt_outputs_it_cannot_make_are_refused(tmp_path, name, opts, expect):
    with pytest.raises(ConfigError, match=expect):
        play(SAMPLES / "smile.fap", tmp_path / name, PlayOptions(gltf_encoding="meshopt", **opts))
    assert os.listdir(tmp_path) == []


def test_an_avatar_clip_keeps_the_avatars_encoding():
    with pytest.raises(ConfigError, match="the avatar's own encoding"):
        meshopt.check("clip.glb", weights_only=False, avatar=True)
