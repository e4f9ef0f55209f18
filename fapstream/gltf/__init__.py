"""glTF 2.0 out: a bank as morph targets and joints, a solved stream as one animation over them.

- :mod:`.targets`: which morph targets an asset carries (bank entry x solving region, or whole entries)
  and the target weights of a solved frame;
- :mod:`.skin`: the joints (neck levels, head, eyeballs) and per-vertex skin weights that reproduce
  :func:`fapstream.face.pose.apply_pose` by linear blend skinning, and their per-frame rotations;
- :mod:`.writer`: the asset itself (pygltflib for the structure, one packed buffer with sparse targets), written
  atomically as ``.glb`` or ``.gltf`` + ``.bin``, in one of :data:`ENCODINGS`;
- :mod:`.quantize`: the integer numbers of a quantised asset (``KHR_mesh_quantization``) and its mesh space;
- :mod:`.meshopt`: meshopt compression (``EXT_meshopt_compression``) by meshoptimizer's ``gltfpack``;
- :mod:`.rebuild`: frame i's mesh computed from a written file alone (morphs, then skinning), for tests
  and for anyone checking what an engine will show;
- :mod:`.avatar`: a clip on a bank built from a glTF/VRM avatar, written as that avatar file plus the animation
  of its own morph targets and head and eye bones.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`,
:mod:`fapstream.bank`, :mod:`fapstream.render` (materials and vertex normals only, no GL), :mod:`fapstream.arkit`,
:mod:`fapstream.importers` (the avatar reader, to read an avatar file again).
"""

__all__ = ["ENCODINGS", "FLOAT", "GLTF_SUFFIXES", "MESHOPT", "QUANTIZED"]

GLTF_SUFFIXES = (".glb", ".gltf")  # binary container; JSON with a side buffer NAME.bin
# how an asset stores its mesh: plain float32 (glTF 2.0 with no extension), quantised (KHR_mesh_quantization),
# or quantised and meshopt-compressed by gltfpack (EXT_meshopt_compression, a .glb)
QUANTIZED, FLOAT, MESHOPT = "quantized", "float", "meshopt"
ENCODINGS = (QUANTIZED, FLOAT, MESHOPT)
