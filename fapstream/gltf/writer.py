"""Writing a bank (and optionally one animation) as a glTF 2.0 asset.

Layout of an asset (every buffer view 4-byte aligned; float32 little-endian unless said):

- node ``face``: the mesh, skinned; one primitive per visible part (skin, lips, eyes, ...) with its own
  material, its own vertices (``POSITION`` neutral, ``NORMAL``, ``JOINTS_0`` uint8, ``WEIGHTS_0``, and
  ``_VERTEX``: each vertex's number in the bank, as float32, so a frame can be laid back out in the player's
  vertex order) and ``indices`` (uint16 or uint32);
- morph targets (:mod:`.targets`), named in ``mesh.extras.targetNames``: ``POSITION`` and ``NORMAL`` deltas
  per primitive, stored *sparse* (only the rows that move; the two share one index view) where that is
  smaller, and as one zero accessor with no bytes where a target does not move a part;
- the skin (:mod:`.skin`): joint nodes ``neck_00`` (root) .. ``head``, ``eye_L``, ``eye_R``;
- an animation ``fapstream`` (clips only): input = frame times in seconds from the clip's first frame,
  channels = the face node's ``weights`` (one keyframe per frame) and each joint's ``rotation``
  (and eye ``translation`` where the eyes thrust); LINEAR or STEP;
- ``asset.extras.fapstream``: what the asset was made from (input, bank, solver, seed, fps, frames, encoding).

Encodings (:data:`fapstream.gltf.ENCODINGS`): ``float`` is the above in float32 (model units, no extension);
``quantized`` (``KHR_mesh_quantization``, :mod:`.quantize`) stores target deltas as normalized SHORT in a
scaled mesh space that the inverse bind matrices undo, normals and normal deltas as normalized BYTE, skin
weights as normalized UNSIGNED_SHORT and sparse indices as uint16; ``meshopt`` is gltfpack's quantisation and
compression of the float asset (:mod:`.meshopt`). A clip written with ``used_targets`` carries only the targets
its animation moves (:meth:`~.targets.TargetLayout.used`).

A *weights-only* clip keeps the joints and the animation, but its ``face`` mesh is a stub triangle whose
targets all point at one zero accessor: it carries the target names and order of the bank's export,
so it is a few kilobytes a second and plays on the asset ``fapplay bank export`` wrote.
"""

from __future__ import annotations

import os
import urllib.parse
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..bank.bank import Bank
from ..errors import ConfigError
from ..render.normals import VertexNormals
from ..util.atomic import atomic_path, atomic_paths, check_writable_folder
from . import ENCODINGS, FLOAT, GLTF_SUFFIXES, MESHOPT, QUANTIZED
from .quantize import EXTENSION, MeshSpace, padded, quantized_deltas, skin_weights, snorm
from .skin import Skeleton, skeleton
from .targets import SPLIT, TargetLayout, drawn_parts, target_layout

F32, UINT, USHORT, UBYTE, SHORT, BYTE = 5126, 5125, 5123, 5121, 5122, 5120
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
TRIANGLES = 4
INTERPOLATIONS = ("LINEAR", "STEP")
NORMAL_EPS = 1e-4  # normal deltas below this are left out of a target (invisible, and keeps targets sparse)
MAX_BUFFER_BYTES = 1 << 30  # an asset's buffer (a .glb's BIN chunk, a .bin): checked as it grows, before any write
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_COMPONENT = {np.dtype(np.float32): F32, np.dtype(np.uint32): UINT, np.dtype(np.uint16): USHORT,
              np.dtype(np.uint8): UBYTE, np.dtype(np.int16): SHORT, np.dtype(np.int8): BYTE}


@dataclass(frozen=True)
class Animation:
    """One clip's motion: F frames of solved weights and rigid pose."""

    weights: np.ndarray  # (F, R, K) solved bank weights per region
    head: np.ndarray  # (F, 3) pitch, yaw, roll radians
    eyes: np.ndarray  # (F, 2, 2) [L, R] x [yaw, pitch] radians
    thrust: np.ndarray  # (F, 2) eye z offsets, model units
    fps: float
    interpolation: str = "LINEAR"

    def __post_init__(self):
        F = len(self.weights)
        if F == 0:
            raise ConfigError("an animation needs at least one frame")
        if self.interpolation not in INTERPOLATIONS:
            raise ConfigError(f"interpolation {self.interpolation!r}: choose one of {', '.join(INTERPOLATIONS)}")
        for name, shape in (("head", (F, 3)), ("eyes", (F, 2, 2)), ("thrust", (F, 2))):
            if np.shape(getattr(self, name)) != shape:
                raise ConfigError(f"animation {name} must be {shape}, got {np.shape(getattr(self, name))}")


class _Packer:
    """The asset's one buffer: arrays appended 4-byte aligned, each behind its own buffer view (a part's sparse
    target arrays share three: :class:`_Pool`)."""

    def __init__(self, gltf):
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.size = 0

    def view(self, array: np.ndarray, target: int | None = None, stride: int | None = None) -> int:
        """Append ``array`` (C order, little-endian) as a new buffer view (``stride``: its byteStride); returns its
        index."""
        from pygltflib import BufferView

        data = np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        if self.size + len(data) > MAX_BUFFER_BYTES:
            raise ConfigError(f"the glTF asset's buffer would exceed {MAX_BUFFER_BYTES / (1 << 30):g} GiB; expected "
                              "fewer or sparser morph targets (a layout with fewer regions, or whole-entry targets)")
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target,
                                                byteStride=stride))
        self.chunks.append(data)
        self.size += len(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, target: int | None = None, bounds: bool = False,
                 normalized: bool = False) -> int:
        """A new accessor over ``array`` (n,) or (n, c); ``bounds`` adds min/max (POSITION, animation input);
        ``normalized`` integers read as [-1, 1] or [0, 1]. An (n, 3) array of 1- or 2-byte integers is stored
        padded to 4-byte elements (a view stride of 4 or 8), as vertex attributes must be."""
        from pygltflib import Accessor

        a = np.asarray(array)
        comps = 1 if a.ndim == 1 else a.shape[1]
        if comps == 3 and a.dtype.itemsize < 4:
            acc = Accessor(bufferView=self.view(padded(a), target, 4 * a.dtype.itemsize),
                           componentType=_COMPONENT[a.dtype], count=len(a), type="VEC3")
        else:
            acc = Accessor(bufferView=self.view(a, target), componentType=_COMPONENT[a.dtype], count=len(a),
                           type=_TYPE[comps])
        if normalized:
            acc.normalized = True
        if bounds:
            _set_bounds(acc, a)
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        """The buffer's bytes."""
        return b"".join(self.chunks)

    def write(self, fh, pad_to: int = 1) -> None:
        """Write the buffer's bytes to the open binary file ``fh`` piece by piece, zero-padded to ``pad_to``."""
        for chunk in self.chunks:
            fh.write(chunk)
        fh.write(b"\0" * ((-self.size) % pad_to))


def _write_glb(path: str, g, packer: _Packer) -> None:
    """A binary glTF (header, JSON chunk, BIN chunk) written straight from the packer: no copy of the buffer."""
    import struct

    from pygltflib import Buffer

    g.buffers = [Buffer(byteLength=packer.size)]
    doc = g.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")
    doc += b" " * ((-len(doc)) % 4)  # the BIN chunk's data starts 4-byte aligned
    binary = packer.size + (-packer.size) % 4
    with open(path, "wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(doc) + 8 + binary))
        fh.write(struct.pack("<I4s", len(doc), b"JSON") + doc)
        fh.write(struct.pack("<I4s", binary, b"BIN\0"))
        packer.write(fh, 4)


def _set_bounds(acc, a: np.ndarray) -> None:
    """min/max per component: in the accessor's own type (quantised integers stay integers, as the spec says)."""
    flat = a.reshape(len(a), -1)
    cast = float if flat.dtype.kind == "f" else int
    acc.min = [cast(v) for v in flat.min(axis=0)]
    acc.max = [cast(v) for v in flat.max(axis=0)]


def vertex_normals(bank: Bank, positions: np.ndarray, normals: VertexNormals | None = None) -> np.ndarray:
    """(V, 3) float32 unit normals of ``positions`` on the bank's topology (vertices no triangle uses: +z);
    ``normals``: the topology's :class:`VertexNormals`, when several meshes share it."""
    normals = normals or VertexNormals(bank.faces, bank.V)
    n = np.asarray(normals(np.asarray(positions, np.float32)), np.float32)
    bad = ~(np.abs(np.linalg.norm(n, axis=1) - 1.0) < 1e-3)
    n[bad] = (0.0, 0.0, 1.0)
    return n


class TargetDeltas:
    """The position and normal deltas of an asset's targets, made one target and one part at a time: the bank's
    own fields (K, V, 3) are all that is held, never the (targets, V, 3) arrays a many-region layout would need."""

    def __init__(self, bank: Bank, layout: TargetLayout, n0: np.ndarray):
        self.layout = layout
        self.disp = np.asarray(bank.disp, np.float32)
        self.normals = np.empty_like(self.disp)  # (K, V, 3) per-entry normal deltas
        topology = VertexNormals(bank.faces, bank.V)
        for k in np.unique(layout.entry):  # the entries the targets use
            self.normals[k] = vertex_normals(bank, bank.neutral + bank.disp[k], topology) - n0
        self.rho = np.asarray(bank.regions, np.float32)

    def __len__(self) -> int:
        return len(self.layout)

    def __call__(self, t: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) float32 position and normal deltas of target ``t`` at vertices ``rows`` (normal deltas below
        NORMAL_EPS zeroed)."""
        d_pos = self.layout.delta(t, self.disp, self.rho, rows)
        d_nrm = self.layout.delta(t, self.normals, self.rho, rows)
        d_nrm[np.abs(d_nrm).max(axis=1) < NORMAL_EPS] = 0.0
        return d_pos, d_nrm


class _Pool:
    """Sparse index and value arrays gathered into one buffer view each (a primitive's targets share three views,
    not three per target), every array at a 4-byte aligned offset; :meth:`flush` writes the view."""

    def __init__(self, packer: _Packer):
        self.packer = packer
        self.chunks: list[bytes] = []
        self.size = 0
        self.holders: list = []

    def add(self, array: np.ndarray, holder) -> None:
        """Put ``array`` in the view; ``holder`` (sparse indices or values) gets its byteOffset now, its
        bufferView at :meth:`flush`."""
        data = np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        pad = (-self.size) % 4
        self.chunks.append(b"\0" * pad + data)
        self.size += pad + len(data)
        holder.byteOffset = self.size - len(data)
        self.holders.append(holder)

    def flush(self) -> None:
        if self.holders:
            view = self.packer.view(np.frombuffer(b"".join(self.chunks), np.uint8))
            for h in self.holders:
                h.bufferView = view


def _targets(packer: _Packer, deltas: TargetDeltas, ids: np.ndarray, space: MeshSpace | None,
             reach: np.ndarray | None) -> list[dict]:
    """One primitive's targets as accessors, from the deltas at its vertices ``ids``: per target {"POSITION",
    "NORMAL"}, sparse where smaller; a target that does not move this primitive points at one shared zero
    accessor. ``space``: the quantised asset's mesh space (None: float32 in model units, every delta exact);
    ``reach``: the largest |weight| the clip gives each target (None: 1, the asset plays any weights)."""
    from pygltflib import Accessor

    g = packer.gltf
    n = len(ids)
    index_type = np.uint16 if space is not None and n <= 1 << 16 else np.uint32
    pools = {"indices": _Pool(packer), "POSITION": _Pool(packer), "NORMAL": _Pool(packer)}
    zero = None
    out = []
    for t in range(len(deltas)):
        d_pos, d_nrm = deltas(t, ids)
        if space is not None:  # what the file holds: rows that round to zero are left out with the rest
            d_pos, d_nrm = quantized_deltas(d_pos, d_nrm, space, 1.0 if reach is None else float(reach[t]))
        rows = np.flatnonzero(np.any(d_pos != 0, axis=1) | np.any(d_nrm != 0, axis=1))
        if not len(rows):
            if zero is None:  # no buffer view: a zero-initialised accessor costs no bytes
                g.accessors.append(Accessor(byteOffset=None, componentType=F32, count=n, type="VEC3",
                                            min=[0.0] * 3, max=[0.0] * 3))
                zero = len(g.accessors) - 1
            out.append({"POSITION": zero, "NORMAL": zero})
            continue
        packed = 3 * (d_pos.dtype.itemsize + d_nrm.dtype.itemsize)  # a sparse row's values; dense rows are padded
        dense = sum(4 * a.dtype.itemsize if a.dtype.itemsize < 4 else 3 * a.dtype.itemsize for a in (d_pos, d_nrm))
        if len(rows) * (np.dtype(index_type).itemsize + packed) < n * dense:
            out.append(_sparse_pair(g, pools, n, rows.astype(index_type), d_pos, d_nrm))
        else:
            out.append({"POSITION": packer.accessor(d_pos, ARRAY_BUFFER, bounds=True,
                                                    normalized=d_pos.dtype != np.float32),
                        "NORMAL": packer.accessor(d_nrm, ARRAY_BUFFER, normalized=d_nrm.dtype != np.float32)})
    for pool in pools.values():
        pool.flush()
    return out


def _sparse_pair(g, pools: dict, n: int, rows: np.ndarray, d_pos: np.ndarray, d_nrm: np.ndarray) -> dict:
    """A target's POSITION and NORMAL as sparse accessors over ``n`` zero rows, sharing one index array."""
    from pygltflib import Accessor, AccessorSparseIndices, AccessorSparseValues, Sparse

    indices = AccessorSparseIndices(componentType=_COMPONENT[rows.dtype])
    pools["indices"].add(rows, indices)
    pair = {}
    for name, d in (("POSITION", d_pos), ("NORMAL", d_nrm)):
        values = AccessorSparseValues()
        pools[name].add(d[rows], values)
        acc = Accessor(byteOffset=None, componentType=_COMPONENT[d.dtype], count=n, type="VEC3",
                       sparse=Sparse(count=len(rows), indices=indices, values=values))
        if d.dtype != np.float32:
            acc.normalized = True
        if name == "POSITION":
            _set_bounds(acc, d)
        g.accessors.append(acc)
        pair[name] = len(g.accessors) - 1
    return pair


def _stub_targets(packer: _Packer, layout: TargetLayout, at: np.ndarray) -> tuple[int, list[dict]]:
    """A weights-only file's mesh: one small triangle at ``at`` whose every target is one zero accessor."""
    tri = np.asarray(at, np.float32) + np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0]], np.float32)
    pos = packer.accessor(tri, ARRAY_BUFFER, bounds=True)
    zero = packer.accessor(np.zeros((3, 3), np.float32), ARRAY_BUFFER, bounds=True)
    return pos, [{"POSITION": zero} for _ in range(len(layout))]


def _joint_nodes(g, sk: Skeleton, first_node: int) -> None:
    """Append the joints as nodes, from index ``first_node``, with their rest translations and children."""
    from pygltflib import Node

    for j, name in enumerate(sk.names):
        children = [first_node + int(c) for c in np.flatnonzero(sk.parent == j)]
        g.nodes.append(Node(name=name, translation=[float(v) for v in sk.rest[j]], children=children))


def _skin(packer: _Packer, sk: Skeleton, first_node: int, space: MeshSpace | None) -> int:
    """The skin over the joint nodes at ``first_node``..; returns the skin's index. ``space``: a quantised asset's
    mesh space, which the inverse bind matrices map back to model units."""
    from pygltflib import Skin

    g = packer.gltf
    ibm = sk.inverse_bind if space is None else sk.inverse_bind @ space.bind()
    ibm = np.ascontiguousarray(np.transpose(ibm, (0, 2, 1)).reshape(-1, 16), np.float32)  # column-major
    g.skins.append(Skin(name="face", joints=list(range(first_node, first_node + len(sk.names))),
                        skeleton=first_node, inverseBindMatrices=packer.accessor(ibm)))
    return len(g.skins) - 1


def _animation(packer: _Packer, anim: Animation, layout: TargetLayout, sk: Skeleton, face_node: int,
               first_joint: int) -> None:
    from pygltflib import Animation as GAnimation
    from pygltflib import AnimationChannel, AnimationChannelTarget, AnimationSampler

    F = len(anim.weights)
    times = packer.accessor(np.arange(F, dtype=np.float64).astype(np.float32) / np.float32(anim.fps), bounds=True)
    samplers, channels = [], []

    def channel(node: int, path: str, values: np.ndarray) -> None:
        samplers.append(AnimationSampler(input=times, output=packer.accessor(np.ascontiguousarray(values, np.float32)),
                                         interpolation=anim.interpolation))
        channels.append(AnimationChannel(sampler=len(samplers) - 1,
                                         target=AnimationChannelTarget(node=node, path=path)))

    if len(layout):  # a clip that moves no target has no weights to animate
        channel(face_node, "weights", layout.weights(anim.weights).reshape(-1))
    rot, trans = sk.pose(anim.head, anim.eyes, anim.thrust)
    for j in range(1, len(sk.names)):  # the root never turns
        channel(first_joint + j, "rotation", rot[:, j])
    if np.any(anim.thrust):
        for j in sk.eye_joint.values():
            channel(first_joint + j, "translation", trans[:, j])
    packer.gltf.animations.append(GAnimation(name="fapstream", samplers=samplers, channels=channels))


def build_gltf(bank: Bank, animation: Animation | None = None, layout: str = SPLIT, weights_only: bool = False,
               extras: dict | None = None, materials=None, cull_back_faces: bool = True, encoding: str = FLOAT,
               used_targets: bool = False):
    """The asset as (pygltflib.GLTF2 without its buffer, buffer bytes) in the ``float`` or ``quantized`` encoding;
    see the module docstring."""
    if encoding == MESHOPT:
        raise ConfigError("a meshopt asset is made by gltfpack from a file: use write_gltf")
    g, packer = _build(bank, animation, layout, weights_only, extras, materials, cull_back_faces, encoding,
                       used_targets)
    return g, packer.blob()


def _mesh_space(bank: Bank, tl: TargetLayout, parts, sk: Skeleton) -> MeshSpace:
    """The quantised mesh space of the targets ``tl`` on the drawn ``parts``: their largest delta fits [-1, 1]."""
    drawn = np.unique(np.concatenate([tris.reshape(-1) for _, _, _, tris in parts]))
    largest = max((float(np.abs(bank.disp[k][drawn]).max()) for k in np.unique(tl.entry)), default=0.0)
    return MeshSpace.for_deltas(largest, sk.rest[0])


def _build(bank: Bank, animation: Animation | None, layout: str, weights_only: bool, extras: dict | None, materials,
           cull_back_faces: bool, encoding: str = FLOAT, used_targets: bool = False):
    """(pygltflib.GLTF2 without its buffer, the :class:`_Packer` holding the buffer's pieces) in the ``float`` or
    ``quantized`` encoding; ``used_targets``: only the targets the animation moves (not for a weights-only clip,
    which keeps the bank export's)."""
    from pygltflib import GLTF2, Asset, Attributes, Material, Mesh, Node, PbrMetallicRoughness, Primitive, Scene

    if encoding not in (FLOAT, QUANTIZED):
        raise ConfigError(f"glTF encoding {encoding!r}: choose one of {', '.join(ENCODINGS)}")
    if weights_only and animation is None:
        raise ConfigError("a weights-only asset needs an animation")
    tl = target_layout(bank, layout)  # bounds the targets, and refuses a bank with nothing to draw
    parts = drawn_parts(bank, materials)
    if animation is not None:
        tl.weights(animation.weights[:1])  # a layout that cannot play these weights fails before any work
        if used_targets and not weights_only:
            tl = tl.used(animation.weights)
    sk = skeleton(bank)
    quantized = encoding == QUANTIZED and not weights_only  # a weights-only clip has no mesh to quantise
    g = GLTF2(asset=Asset(generator=f"fapstream {__version__}", version="2.0",
                          extras={"fapstream": dict(extras or {}, bank=bank.name, targets=tl.layout,
                                                    weights_only=weights_only,
                                                    encoding=QUANTIZED if quantized else FLOAT)}))
    packer = _Packer(g)
    face_node, first_joint = 0, 1
    space = None
    if weights_only:
        pos, targets = _stub_targets(packer, tl, bank.head_pivot)
        prims = [Primitive(attributes=Attributes(POSITION=pos), targets=targets, mode=TRIANGLES)]
        g.nodes.append(Node(name="face", mesh=0))
    else:
        if quantized:
            space = _mesh_space(bank, tl, parts, sk)
            g.extensionsUsed, g.extensionsRequired = [EXTENSION], [EXTENSION]
        n0 = vertex_normals(bank, bank.neutral)
        deltas = TargetDeltas(bank, tl, n0)
        reach = None  # the clip's largest weight per target: its targets are stored to the precision it needs
        if animation is not None and used_targets:
            reach = np.abs(tl.weights(animation.weights)).max(axis=0, initial=0.0)
        prims = []
        for _, name, m, tris in parts:
            # each part holds only its own vertices (and their rows of every target): viewers such as three.js
            # build per-primitive morph textures, and a shared vertex set would be copied once per part
            ids, local = np.unique(tris.reshape(-1), return_inverse=True)
            rest = np.asarray(bank.neutral[ids], np.float32) if space is None else space.positions(bank.neutral[ids])
            joints, weights = (sk.joints[ids], sk.weights[ids]) if space is None else \
                skin_weights(sk.joints[ids], sk.weights[ids])
            attrs = Attributes(POSITION=packer.accessor(rest, ARRAY_BUFFER, bounds=True),
                               NORMAL=packer.accessor(n0[ids] if space is None else snorm(n0[ids], 8), ARRAY_BUFFER,
                                                      normalized=space is not None),
                               JOINTS_0=packer.accessor(joints, ARRAY_BUFFER),
                               WEIGHTS_0=packer.accessor(weights, ARRAY_BUFFER, normalized=space is not None))
            attrs._VERTEX = packer.accessor(ids.astype(np.float32), ARRAY_BUFFER)  # the bank's vertex numbers
            g.materials.append(Material(name=name, doubleSided=not cull_back_faces,
                                        pbrMetallicRoughness=PbrMetallicRoughness(
                                            baseColorFactor=list(m.linear_rgba()), metallicFactor=m.metallic,
                                            roughnessFactor=m.roughness)))
            index_type = np.uint16 if len(ids) <= 65535 else np.uint32
            prims.append(Primitive(attributes=attrs, indices=packer.accessor(local.astype(index_type),
                                                                             ELEMENT_ARRAY_BUFFER),
                                   material=len(g.materials) - 1,
                                   targets=_targets(packer, deltas, ids, space, reach) or None, mode=TRIANGLES))
        g.nodes.append(Node(name="face", mesh=0, skin=0))
    g.meshes.append(Mesh(name="face", primitives=prims, weights=[0.0] * len(tl) or None,
                         extras={"targetNames": list(tl.names), "vertexCount": bank.V}))
    _joint_nodes(g, sk, first_joint)  # a weights-only file keeps them as plain nodes: they carry the pose
    if not weights_only:
        _skin(packer, sk, first_joint, space)
    g.scenes.append(Scene(name="fapstream", nodes=[face_node, first_joint]))
    g.scene = 0
    if animation is not None:
        _animation(packer, animation, tl, sk, face_node, first_joint)
    return g, packer


def write_gltf(path: str | os.PathLike, bank: Bank, animation: Animation | None = None, **kw) -> int:
    """Write the asset of :func:`build_gltf` to ``path`` (.glb, or .gltf + NAME.bin), atomically; returns bytes.
    Keywords: those of :func:`build_gltf`; ``encoding`` may also be ``meshopt`` (a .glb, :mod:`.meshopt`).

    A ``.gltf`` and its ``.bin`` are one output: both are written to temporaries, then both replaced, so a
    failed write leaves an existing pair exactly as it was. The buffer's URI is the ``.bin``'s name,
    percent-encoded (a name with spaces, ``#`` or ``%`` is a valid relative URI). A clip on a bank built from an
    avatar file is that file plus the animation (:mod:`.avatar`): its encoding is the avatar's own."""
    from pygltflib import Buffer

    from . import meshopt
    from .avatar import avatar_meta, write_avatar_clip

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in GLTF_SUFFIXES:
        raise ConfigError(f"output {path}: a glTF asset ends in {' or '.join(GLTF_SUFFIXES)}")
    check_writable_folder(path)
    args = {"layout": SPLIT, "weights_only": False, "extras": None, "materials": None, "cull_back_faces": True,
            "encoding": FLOAT, "used_targets": False, **kw}
    avatar = animation is not None and avatar_meta(bank) is not None
    if args["encoding"] == MESHOPT:
        exe = meshopt.check(path, args["weights_only"], avatar)  # before any work: gltfpack is there to finish it
    if avatar:
        return write_avatar_clip(path, bank, animation, args["weights_only"], args["extras"])
    if args["encoding"] == MESHOPT:
        g, packer = _build(bank, animation, **dict(args, encoding=FLOAT))
        return meshopt.compress(path, exe, lambda tmp: _write_glb(tmp, g, packer))
    g, packer = _build(bank, animation, **args)
    if ext == ".glb":
        with atomic_path(path) as tmp:
            _write_glb(tmp, g, packer)
        return os.path.getsize(path)
    bin_path = os.path.splitext(path)[0] + ".bin"
    g.buffers = [Buffer(byteLength=packer.size, uri=buffer_uri(bin_path))]
    with atomic_paths(bin_path, path) as (tmp_bin, tmp_json):  # the .gltf replaced last: it names the buffer
        with open(tmp_bin, "wb") as f:
            packer.write(f)
        with open(tmp_json, "w", encoding="utf-8") as f:
            f.write(g.gltf_to_json())
    return os.path.getsize(path) + packer.size


def buffer_uri(bin_path: str) -> str:
    """The relative URI a ``.gltf`` names its buffer ``bin_path`` by: the file name, percent-encoded (RFC 3986)."""
    return urllib.parse.quote(os.path.basename(bin_path), safe="")
