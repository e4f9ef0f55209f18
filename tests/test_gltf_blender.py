"""If Blender is installed: its bundled glTF importer takes the clip's shape keys by name and its action spans
the clip, and it evaluates the quantised clip (KHR_mesh_quantization, its mesh space undone by the inverse bind
matrices) as it evaluates the float one (skipped where Blender is absent)."""

import json
import shutil
import subprocess

import numpy as np
import pytest
from test_gltf import SAMPLES, TOLERANCE, face_size
from test_gltf_size import QUANTIZED

from fapstream.gltf.rebuild import GltfFile
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.play import play

SCRIPT = r"""
import bpy, json, sys
try:  # Blender 3.4's importer uses np.bool, which numpy 1.24 removed (Debian 12 ships both)
    import numpy
    numpy.bool = bool
except ImportError:
    pass
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=sys.argv[-1])
mesh = next(o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys)
keys = [k.name for k in mesh.data.shape_keys.key_blocks][1:]  # the first is the basis
ranges = [list(a.frame_range) for a in bpy.data.actions]
print("FAPSTREAM" + json.dumps({"keys": keys, "ranges": ranges, "fps": bpy.context.scene.render.fps}))
"""


def test_blender_imports_shape_keys_and_the_action(tmp_path):
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed")
    glb = tmp_path / "clip.glb"
    play(SAMPLES / "blink_turn.fap", glb, PlayOptions())
    r = subprocess.run([blender, "--background", "--factory-startup", "--python-expr", SCRIPT, "--", str(glb)],
                       capture_output=True, text=True, timeout=600)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("FAPSTREAM")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    got = json.loads(line[len("FAPSTREAM"):])
    asset = GltfFile(glb)
    assert got["keys"] == asset.target_names()
    seconds = (asset.frames() - 1) / 25.0
    assert any(abs((hi - lo) - seconds * got["fps"]) <= 1.0 for lo, hi in got["ranges"]), got["ranges"]


EVALUATE = r"""
import bpy, json, sys
import numpy
numpy.bool = bool  # Blender 3.4's importer and numpy 1.24, as above
glb, frames, out = sys.argv[-3], [int(f) for f in sys.argv[-2].split(",")], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = 25  # before the import: keyframe i lands on frame i
bpy.ops.import_scene.gltf(filepath=glb)
mesh = next(o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys)
frames_out = []
for f in frames:
    bpy.context.scene.frame_set(f)
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    m = ev.to_mesh()
    co = numpy.empty(len(m.vertices) * 3)
    m.vertices.foreach_get("co", co)
    w = numpy.array(ev.matrix_world)
    frames_out.append(co.reshape(-1, 3) @ w[:3, :3].T + w[:3, 3])
    ev.to_mesh_clear()
numpy.save(out, numpy.stack(frames_out))
print("FAPSTREAM" + json.dumps({"vertices": len(frames_out[0])}))
"""


def _blender_frames(blender, glb, frames, out) -> np.ndarray:
    """(len(frames), n, 3) Blender's evaluated mesh (shape keys, armature) at ``frames``, in glTF axes (y up)."""
    r = subprocess.run([blender, "--background", "--factory-startup", "--python-expr", EVALUATE, "--", str(glb),
                        ",".join(map(str, frames)), str(out)], capture_output=True, text=True, timeout=600)
    assert any(ln.startswith("FAPSTREAM") for ln in r.stdout.splitlines()), r.stdout[-2000:] + r.stderr[-2000:]
    z = np.load(out)
    return np.stack([z[..., 0], z[..., 2], -z[..., 1]], axis=-1)  # Blender's z up back to glTF's y up


def test_blender_evaluates_the_quantised_clip_as_the_float_one(tmp_path, default_bank):
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed")
    q, f, meshes = tmp_path / "q.glb", tmp_path / "f.glb", tmp_path / "m.npz"
    play(SAMPLES / "blink_turn.fap", q, PlayOptions(export_meshes=str(meshes), frames=(0, 60)))
    play(SAMPLES / "blink_turn.fap", f, PlayOptions(gltf_encoding="float", frames=(0, 60)))
    frames = [0, 20, 49]  # rest, and two with the head turned and the eyes closing
    bq = _blender_frames(blender, q, frames, tmp_path / "q.npy")
    bf = _blender_frames(blender, f, frames, tmp_path / "f.npy")
    size = face_size(default_bank)
    worst = float(np.abs(bq - bf).max())
    print(f"Blender: quantised vs float clip {worst / size:.1e} of the face size")
    assert worst <= QUANTIZED * size
    # Blender's vertices are the primitives' in order: laid out by _VERTEX, its first frame is the player's (later
    # frames are compared file against file: Blender 3.4 holds shape-key values to its sliders' 0..1, so it shows
    # the residual step's negative weights as 0, in either encoding)
    g = GltfFile(q)
    ids = np.concatenate([np.rint(g.read(p.attributes._VERTEX)[:, 0]).astype(np.int64)
                          for p in g.gltf.meshes[0].primitives])
    with np.load(meshes) as z:
        player = z["positions"]
    assert bq.shape[1] == len(ids)
    assert np.abs(bq[0] - player[0][ids]).max() <= TOLERANCE * size
