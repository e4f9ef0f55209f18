"""If Blender is installed: its bundled glTF importer takes the clip's shape keys by name and its action spans
the clip (skipped where Blender is absent; CI does not install it)."""

import json
import shutil
import subprocess

import pytest
from test_gltf import SAMPLES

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
