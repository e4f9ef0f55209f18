"""glTF 2.0 and VRM avatars as rigs: :func:`load_avatar_rig` reads ``.glb``, ``.gltf`` (buffers beside the file or
in ``data:`` URIs) and ``.vrm`` (a binary glTF with the VRM 0.x ``VRM`` or VRM 1.0 ``VRMC_vrm`` extension).

What becomes what:

- the face is the mesh with the most *named* morph targets. Names come from ``mesh.extras.targetNames``, else
  from VRM expressions that bind one target of the mesh (VRM 0.x ``blendShapeMaster`` groups, VRM 1.0
  ``expressions``), else ``target_N``. A target is kept under its file name and, where
  :func:`fapstream.arkit.names.canonical` knows it (from the file name or a VRM expression's name), under its
  canonical ARKit name too (one array, two keys; ``meta["arkit"]``: canonical -> file name; one side of a shape
  ICT-FaceKit splits, ``browInnerUp_L``, gets no alias). ``rig_bank`` (one entry per target) names each target
  once, canonically where it can, and leaves out ``eyeLook*`` when the rig has eyeballs the player turns;
- vertices: the face's primitives in primitive order, each primitive's own vertices in its own order, then every
  other mesh node of the scene (eyes, teeth, hair, body) in node order, so vertex ``meta["primitives"][i]["first"] +
  k`` is vertex ``k`` of that primitive in the file. Other meshes' targets with the same name (or canonical name)
  as a face target join that target; other targets of theirs are left out (``meta["ignored_targets"]``);
- parts: guessed per primitive from its material, mesh and node names (eye -> sclera/iris, teeth, tongue,
  hair, lashes, brows ...; unknown -> skin). Eyes: the eyeball primitives on each side, centred by a sphere fit,
  else by the eye bone;
- bones: VRM humanoid ``head``/``leftEye``/``rightEye``, else nodes named like Head/LeftEye/RightEye, recorded
  in ``meta["bones"]`` (node index, name, position); the head bone is the rig's pivot;
- coordinates: every node's world matrix (TRS or matrix, through its parents) applied. A skinned mesh is placed
  as a viewer shows it at rest: linear blend skinning with the joints' rest world matrices and the skin's inverse
  bind matrices, its own node transform ignored (the glTF rule); targets through the same linear maps. Then
  rotated into MPEG-4 axes (x the face's own left, y up, z out of the face): glTF characters face +Z (x their
  left), VRM 0.x ones -Z; the facing is taken from the geometry where it is clear (see :func:`facing`), else
  from that convention. ``meta["rig_to_file"]`` is the 4x4 matrix taking rig coordinates to the file's world;
  units are the file's metres (``units = "m"``). A mirroring transform reverses a primitive's winding, as glTF says;
- FPs: ``fp_map`` (a YAML file with an ``fp:`` mapping like a mesh folder's ``fp.yaml``, or a dict FDP id ->
  vertex index), over what ``find_fps(rig)`` returns: by default :func:`fapstream.face.fpfind.find_fps` (from the
  rig's geometry, ARKit-named targets, parts and eyes), which is not run when the ``fp_map`` gives every FP a
  low-level FAP moves. ``meta["fp_from"]`` says where each FP came from (``fp_map``, or ``found: HOW``),
  ``meta["fp_missing"]`` why the others are missing. An FP the FAPU are measured between that neither places is
  an error naming it, why it could not be placed and how to give it; a face with nothing face-like is refused.

The JSON is read as plain data and checked field by field (pygltflib's decoder makes a primitive's attributes an
object or a dict depending on their names, and fills in a missing ``asset``); pygltflib writes glTF elsewhere.
Every problem is one :class:`BankError` line naming the file and the mesh, primitive or target. Input is
bounded: :data:`MAX_FILE_BYTES` for the file and its buffers together, :data:`MAX_JSON_BYTES` of JSON,
:data:`MAX_VERTICES` vertices, :data:`MAX_ACCESSOR_VALUES` numbers in an accessor, :data:`MAX_TARGET_VALUES` target
rows (vertices x targets).
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import os
import struct
import urllib.parse
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from ..errors import BankError
from ..face.fpcheck import check_fp_map
from ..face.fpfind import FAP_FPS, FpResult
from ..face.rig import PART_NAMES, Rig
from ..mpeg4.fapu import REQUIRED_FPS
from ..mpeg4.fdp import FP_IDS, feature_point
from ..util.text import has_control, one_line, short_repr

log = logging.getLogger(__name__)

MAX_FILE_BYTES = 512 << 20  # the .glb/.gltf/.vrm and the buffers it names, together
MAX_JSON_BYTES = 64 << 20
MAX_VERTICES = 2_000_000  # all the scene's meshes together
MAX_ACCESSOR_VALUES = 24_000_000  # numbers in one accessor (count x components), data in the file or not (sparse)
MAX_TARGET_VALUES = 20_000_000  # rig vertices x face targets: 240 MB of float32 deltas
MAX_NAME_CHARS = 200
FACING_MIN = 0.02  # a geometric facing cue counts when its horizontal size is this fraction of the face's extent
EYE_PARTS = ("sclera", "iris", "pupil", "cornea")
SKIN_PARTS = ("skin", "lips", "brows")

_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942
_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_MODES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES", 5: "TRIANGLE_STRIP",
          6: "TRIANGLE_FAN"}
# name keyword -> (part, is an eyeball), tried in order on the lower-cased letters of a material, mesh or node name
_PART_WORDS = (("lash", "lashes", False), ("eyeline", "lashes", False), ("brow", "brows", False),
               ("lid", "skin", False), ("tear", "cornea", False), ("lacrimal", "cornea", False),
               ("occlusion", "cornea", False),  # thin see-through overlays: drawn hidden, like the cornea
               ("iris", "iris", True), ("pupil", "pupil", True), ("cornea", "cornea", True),
               ("highlight", "cornea", True), ("sclera", "sclera", True), ("eyewhite", "sclera", True),
               ("eyeball", "sclera", True), ("eye", "sclera", True), ("teeth", "teeth", False),
               ("tooth", "teeth", False), ("gum", "gums", False), ("tongue", "tongue", False),
               ("mouth", "mouth", False), ("lip", "lips", False), ("hair", "hair", False))
_FACINGS = {"+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0), "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0)}

FpFinder = Callable[[Rig], "Mapping[str, int] | FpResult"]


# ----------------------------------------------------------------------------------------------------------
# the container: JSON, buffers, accessors


def _read_file(path: str, what: str, budget: list[int]) -> bytes:
    """A file's bytes, counted against ``budget`` (bytes left of :data:`MAX_FILE_BYTES`)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(budget[0] + 1)
    except FileNotFoundError:
        raise BankError(f"{path}: no such {what}") from None
    except OSError as e:
        raise BankError(f"{path}: cannot read the {what} ({one_line(e.strerror or e)})") from None
    if len(data) > budget[0]:
        raise BankError(f"{path}: the avatar and its buffers exceed {_size(MAX_FILE_BYTES)}; expected a smaller file")
    budget[0] -= len(data)
    return data


def _size(n: int) -> str:
    return f"{n / (1 << 20):g} MiB" if n >= 1 << 20 else f"{n} bytes"


def _split_glb(data: bytes, where: str) -> tuple[bytes, bytes | None]:
    """(JSON chunk, BIN chunk or None) of a binary glTF."""
    if len(data) < 20:
        raise BankError(f"{where}: a binary glTF shorter than its header ({len(data)} bytes)")
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise BankError(f"{where}: binary glTF version {version}, expected 2")
    if length > len(data):
        raise BankError(f"{where}: truncated binary glTF: the header says {length} bytes, the file has {len(data)}")
    chunks, pos = [], 12
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        if pos + 8 + size > length:
            raise BankError(f"{where}: truncated binary glTF: a chunk of {size} bytes at byte {pos} runs past the end")
        chunks.append((kind, data[pos + 8:pos + 8 + size]))
        pos += 8 + size  # chunk lengths include their padding
    if not chunks or chunks[0][0] != _JSON_CHUNK:
        raise BankError(f"{where}: a binary glTF must start with a JSON chunk")
    return chunks[0][1], next((c for k, c in chunks[1:] if k == _BIN_CHUNK), None)


def _parse_json(text: bytes, where: str) -> dict:
    if len(text) > MAX_JSON_BYTES:
        raise BankError(f"{where}: {_size(len(text))} of glTF JSON, expected at most {_size(MAX_JSON_BYTES)}")
    try:
        doc = json.loads(text.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise BankError(f"{where}: not a glTF file (expected a binary glTF or glTF JSON: {one_line(e, 100)})") from None
    asset = doc.get("asset") if isinstance(doc, dict) else None
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or not version.startswith("2."):
        raise BankError(f"{where}: not a glTF 2.0 file (asset.version is {short_repr(version)}, expected '2.0')")
    return doc


def _items(doc: dict, key: str, where: str) -> list[dict]:
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise BankError(f"{where}: '{key}' must be a list of objects")
    return value


def _index(value, n: int, where: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < n:
        raise BankError(f"{where}: {what} {short_repr(value)} is not an index in 0..{n - 1}")
    return value


class GltfDocument:
    """A glTF file's JSON with its buffers (read when first needed) and accessors decoded to numpy."""

    def __init__(self, path: str):
        self.path = path
        self.budget = [MAX_FILE_BYTES]
        data = _read_file(path, "avatar file", self.budget)
        if data[:4] == _GLB_MAGIC:
            text, self.bin = _split_glb(data, path)
        else:
            text, self.bin = data, None
        self.doc = _parse_json(text, path)
        self.meshes = _items(self.doc, "meshes", path)
        self.nodes = _items(self.doc, "nodes", path)
        self.accessors = _items(self.doc, "accessors", path)
        self.views = _items(self.doc, "bufferViews", path)
        self.buffer_specs = _items(self.doc, "buffers", path)
        self.materials = _items(self.doc, "materials", path)
        self.skins = _items(self.doc, "skins", path)
        ext = self.doc.get("extensions")
        self.extensions = ext if isinstance(ext, dict) else {}
        self._buffers: dict[int, bytes] = {}

    def buffer(self, i: int, where: str) -> bytes:
        """Buffer ``i``'s bytes: the BIN chunk, a ``data:`` URI, or a file relative to the glTF file."""
        if i in self._buffers:
            return self._buffers[i]
        spec = self.buffer_specs[_index(i, len(self.buffer_specs), where, "buffer")]
        uri = spec.get("uri")
        if uri is None:
            if i != 0 or self.bin is None:
                raise BankError(f"{self.path}: buffer {i} has no uri and the file has no binary chunk")
            data = self.bin
        elif not isinstance(uri, str):
            raise BankError(f"{self.path}: buffer {i}: uri {short_repr(uri)} is not text")
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            try:
                data = base64.b64decode(payload, validate=True) if head.endswith(";base64") \
                    else urllib.parse.unquote_to_bytes(payload)
            except (binascii.Error, ValueError):
                raise BankError(f"{self.path}: buffer {i}: its data: URI is not valid base64") from None
        else:
            parsed = urllib.parse.urlsplit(uri)
            if parsed.scheme or parsed.netloc or os.path.isabs(urllib.parse.unquote(parsed.path)):
                raise BankError(f"{self.path}: buffer {i}: uri {short_repr(uri)}: expected a relative file path or a "
                                "data: URI")
            file = os.path.join(os.path.dirname(self.path), urllib.parse.unquote(parsed.path))
            if not os.path.isfile(file):
                raise BankError(f"{self.path}: buffer {i}: its file {short_repr(uri)} is missing (looked for {file})")
            data = _read_file(file, f"buffer {i} of {self.path}", self.budget)
        length = spec.get("byteLength")
        if not isinstance(length, int) or length > len(data):
            raise BankError(f"{self.path}: buffer {i} holds {len(data)} bytes, its byteLength says "
                            f"{short_repr(length)}")
        self._buffers[i] = data
        return data

    def _view(self, v: int, offset: int, dtype, width: int, count: int, where: str, packed: bool = False) -> np.ndarray:
        """(count, width) elements of buffer view ``v`` from byte ``offset`` (copied, native byte order)."""
        bv = self.views[_index(v, len(self.views), where, "bufferView")]
        data = self.buffer(bv.get("buffer"), where)
        start, length = bv.get("byteOffset", 0), bv.get("byteLength")
        if not all(isinstance(x, int) and x >= 0 for x in (start, length, offset)) or start + length > len(data):
            raise BankError(f"{where}: bufferView {v} (offset {short_repr(start)}, length {short_repr(length)}) lies "
                            f"outside its buffer of {len(data)} bytes")
        item = np.dtype(dtype).itemsize
        stride = item * width if packed else bv.get("byteStride") or item * width
        if not isinstance(stride, int) or stride < item * width:
            raise BankError(f"{where}: bufferView {v}: byteStride {short_repr(stride)} is smaller than an element")
        if count and offset + stride * (count - 1) + item * width > length:
            raise BankError(f"{where}: {count} elements from byte {offset} run past the end of bufferView {v} "
                            f"({length} bytes)")
        if not count:
            return np.zeros((0, width), dtype)
        arr = np.ndarray((count, width), np.dtype(dtype).newbyteorder("<"), data, start + offset, (stride, item))
        return arr.astype(dtype)

    def read(self, i, where: str, integer: bool = False) -> np.ndarray:
        """Accessor ``i`` as a dense (count, width) array: float64 (normalized integers scaled to [-1, 1] or
        [0, 1]), or int64 with ``integer``; sparse substitutions applied."""
        acc = self.accessors[_index(i, len(self.accessors), where, "accessor")]
        where = f"{where}: accessor {i}"
        dtype, width, count = _COMPONENTS.get(acc.get("componentType")), _WIDTH.get(acc.get("type")), acc.get("count")
        if dtype is None or width is None:
            raise BankError(f"{where}: component type {short_repr(acc.get('componentType'))} / type "
                            f"{short_repr(acc.get('type'))} is not one of the glTF vertex formats")
        if not isinstance(count, int) or not 0 <= count * width <= MAX_ACCESSOR_VALUES:
            raise BankError(f"{where}: count {short_repr(count)}: expected 0..{MAX_ACCESSOR_VALUES // width:,} "
                            f"{acc['type']} values")
        if acc.get("bufferView") is not None:
            out = self._view(acc["bufferView"], acc.get("byteOffset", 0), dtype, width, count, where)
        else:
            out = np.zeros((count, width), dtype)
        sparse = acc.get("sparse")
        if sparse is not None:
            out = self._sparse(sparse, out, dtype, width, where)
        if integer:
            if dtype == np.float32:
                raise BankError(f"{where}: float components where integer indices are expected")
            return out.astype(np.int64)
        out = out.astype(np.float64)
        if acc.get("normalized") and acc["componentType"] in _NORMALIZE:
            out = np.maximum(out / _NORMALIZE[acc["componentType"]], -1.0)
        return out

    def _sparse(self, sparse, out: np.ndarray, dtype, width: int, where: str) -> np.ndarray:
        n = sparse.get("count") if isinstance(sparse, dict) else None
        idx, val = (sparse.get("indices"), sparse.get("values")) if isinstance(sparse, dict) else (None, None)
        if not isinstance(n, int) or not 0 < n <= len(out) or not isinstance(idx, dict) or not isinstance(val, dict):
            raise BankError(f"{where}: sparse: expected count (1..{len(out)}), indices and values")
        itype = _COMPONENTS.get(idx.get("componentType"))
        if itype not in (np.uint8, np.uint16, np.uint32):
            raise BankError(f"{where}: sparse indices must be unsigned bytes, shorts or ints")
        rows = self._view(idx.get("bufferView"), idx.get("byteOffset", 0), itype, 1, n, where, packed=True)[:, 0]
        if rows.size and int(rows.max()) >= len(out):
            raise BankError(f"{where}: sparse index {int(rows.max())} outside 0..{len(out) - 1}")
        out = out.copy()
        out[rows.astype(np.int64)] = self._view(val.get("bufferView"), val.get("byteOffset", 0), dtype, width, n,
                                                where, packed=True)
        return out


# ----------------------------------------------------------------------------------------------------------
# nodes: world matrices, scene order, skinning


def _numbers(value, n: int, where: str, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=object).ravel() if isinstance(value, list) else None
    if a is None or len(a) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in a):
        raise BankError(f"{where}: {what} must be {n} numbers, got {short_repr(value)}")
    out = a.astype(np.float64)
    if not np.isfinite(out).all():
        raise BankError(f"{where}: {what} holds NaN or infinite numbers")
    return out


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w), normalised first."""
    x, y, z, w = np.asarray(q, float) / (np.linalg.norm(q) or 1.0)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _local(node: dict, where: str) -> np.ndarray:
    m = np.eye(4)
    if node.get("matrix") is not None:
        return _numbers(node["matrix"], 16, where, "matrix").reshape(4, 4).T  # column-major in the file
    t = _numbers(node.get("translation", [0, 0, 0]), 3, where, "translation")
    r = _numbers(node.get("rotation", [0, 0, 0, 1]), 4, where, "rotation")
    s = _numbers(node.get("scale", [1, 1, 1]), 3, where, "scale")
    m[:3, :3] = quaternion_matrix(r) * s
    m[:3, 3] = t
    return m


def _scene_nodes(g: GltfDocument) -> tuple[list[int], dict[int, np.ndarray]]:
    """(the scene's nodes depth first, world matrix of every node reachable from a root)."""
    n = len(g.nodes)
    children = {k: node.get("children", []) for k, node in enumerate(g.nodes)}
    parent: dict[int, int] = {}
    for k, kids in children.items():
        if not isinstance(kids, list):
            raise BankError(f"{g.path}: node {k}: children must be a list of node indices")
        for c in kids:
            c = _index(c, n, f"{g.path}: node {k}", "child")
            if c in parent or c == k:
                raise BankError(f"{g.path}: node {c} has two parents or is its own child (the nodes must form trees)")
            parent[c] = k
    roots = [k for k in range(n) if k not in parent]
    scenes = _items(g.doc, "scenes", g.path)
    if scenes:
        s = g.doc.get("scene", 0)
        scene = scenes[_index(s, len(scenes), g.path, "scene")]
        roots = [_index(k, n, f"{g.path}: scene {s}", "node") for k in _list(scene.get("nodes"))]
    world: dict[int, np.ndarray] = {}
    order: list[int] = []
    stack = [(k, np.eye(4), True) for k in reversed(roots)] + \
        [(k, np.eye(4), False) for k in range(n) if k not in parent and k not in roots]
    while stack:
        k, above, in_scene = stack.pop()
        if k in world:
            raise BankError(f"{g.path}: node {k} is reached twice (the node graph has a cycle)")
        world[k] = above @ _local(g.nodes[k], f"{g.path}: node {k}")
        if in_scene:
            order.append(k)
        stack.extend((int(c), world[k], in_scene) for c in reversed(children[k]))
    for k in range(n):  # nodes in a cycle hang off no root
        if k not in world:
            raise BankError(f"{g.path}: node {k} is reached from no root (the node graph has a cycle)")
    return order, world


def _blend_matrices(g: GltfDocument, node: dict, prim: dict, world: dict, n: int, where: str) -> tuple | None:
    """((n, 4, 4) rest-pose skinning matrix of each vertex, (n, J) joint nodes, (n, J) weights summing to 1) of a
    skinned primitive (None: not skinned)."""
    if node.get("skin") is None:
        return None
    skin = g.skins[_index(node["skin"], len(g.skins), where, "skin")]
    joints = [_index(j, len(g.nodes), where, "joint") for j in skin.get("joints", [])]
    if not joints:
        raise BankError(f"{where}: skin {node['skin']} has no joints")
    if skin.get("inverseBindMatrices") is not None:
        ibm = g.read(skin["inverseBindMatrices"], where).reshape(-1, 4, 4).transpose(0, 2, 1)
        if len(ibm) != len(joints):
            raise BankError(f"{where}: skin {node['skin']} has {len(joints)} joints but {len(ibm)} inverse bind "
                            "matrices")
    else:
        ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
    mats = np.stack([world[j] @ ibm[k] for k, j in enumerate(joints)])
    attrs = prim["attributes"]
    blend = np.zeros((n, 4, 4))
    total = np.zeros(n)
    nodes, weights = [], []
    for s in range(8):
        if f"JOINTS_{s}" not in attrs or f"WEIGHTS_{s}" not in attrs:
            break
        j = g.read(attrs[f"JOINTS_{s}"], f"{where}: JOINTS_{s}", integer=True)
        w = g.read(attrs[f"WEIGHTS_{s}"], f"{where}: WEIGHTS_{s}")
        if j.shape != (n, 4) or w.shape != (n, 4):
            raise BankError(f"{where}: JOINTS_{s}/WEIGHTS_{s} must be {n} VEC4 values, like POSITION")
        if j.size and (j.min() < 0 or j.max() >= len(joints)):
            raise BankError(f"{where}: JOINTS_{s} names joint {int(j.max())}, the skin has {len(joints)}")
        for c in range(4):
            blend += w[:, c, None, None] * mats[j[:, c]]
            total += w[:, c]
        nodes.append(np.asarray(joints)[j])
        weights.append(w)
    if not total.any():
        raise BankError(f"{where}: a skinned primitive without JOINTS_0/WEIGHTS_0 (or with all its weights zero)")
    unweighted = total <= 0
    blend[unweighted] = np.eye(4)  # no influence: left in mesh space
    blend[~unweighted] /= total[~unweighted, None, None]
    share = np.concatenate(weights, axis=1) / np.where(unweighted, 1.0, total)[:, None]
    return blend, np.concatenate(nodes, axis=1), share


# ----------------------------------------------------------------------------------------------------------
# target names


def _text_name(value, where: str) -> str | None:
    if not isinstance(value, str) or not value:
        return None
    if has_control(value) or len(value) > MAX_NAME_CHARS:
        raise BankError(f"{where}: target name {short_repr(value)}: expected printable text of at most "
                        f"{MAX_NAME_CHARS} characters")
    return value


def _vrm_names(g: GltfDocument) -> tuple[dict[tuple[int, int], list[str]], str | None]:
    """((mesh, target) -> names of the VRM expressions that bind that one target of the mesh, custom ones
    first; the VRM version, "0.x" / "1.0" / None)."""
    binds: list[tuple[str, list]] = []
    if isinstance(g.extensions.get("VRMC_vrm"), dict):
        version = "1.0"
        exprs = _dict(g.extensions["VRMC_vrm"].get("expressions"))
        for group in ("custom", "preset"):
            for name, e in _dict(exprs.get(group)).items():
                pairs = []
                for b in _list(_dict(e).get("morphTargetBinds")):
                    node = _dict(b).get("node")
                    if isinstance(node, int) and 0 <= node < len(g.nodes):
                        pairs.append((g.nodes[node].get("mesh"), b.get("index")))
                binds.append((name, pairs))
    elif isinstance(g.extensions.get("VRM"), dict):
        version = "0.x"
        for grp in _list(_dict(g.extensions["VRM"].get("blendShapeMaster")).get("blendShapeGroups")):
            grp = _dict(grp)
            pairs = [(_dict(b).get("mesh"), _dict(b).get("index")) for b in _list(grp.get("binds"))]
            binds.append((grp.get("name") or grp.get("presetName"), pairs))
    else:
        return {}, None
    out: dict[tuple[int, int], list[str]] = {}
    for name, pairs in binds:
        name = _text_name(name, f"{g.path}: VRM expression")
        meshes = [m for m, _ in pairs]
        for m, t in pairs:
            if name and isinstance(m, int) and isinstance(t, int) and meshes.count(m) == 1:
                out.setdefault((m, t), []).append(name)
    if not binds or not any(pairs for _, pairs in binds):
        log.warning("%s: a VRM %s file without expressions binding morph targets: using the meshes' target names",
                    g.path, version)
    return out, version


def _dict(value) -> dict:
    return value if isinstance(value, dict) else {}


def _list(value) -> list:
    return value if isinstance(value, list) else []


def _canonical(name: str) -> str | None:
    """The canonical ARKit name ``name`` spells; None for other names and for one side of a shape ICT-FaceKit splits
    (``browInnerUp_L`` is half of ``browInnerUp``, not the whole)."""
    from ..arkit.names import canonical, split_side

    return None if split_side(name) else canonical(name)


@dataclass
class _Names:
    """A mesh's target names: file names (``target_N`` where the file has none), where each came from, and
    canonical ARKit names (None where unknown)."""

    names: list[str]
    sources: list[str]
    canonical: list[str | None]

    @property
    def named(self) -> int:
        return sum(s != "index" for s in self.sources)


def _mesh_names(g: GltfDocument, m: int, n_targets: int, vrm: dict, vrm_version: str | None) -> _Names:
    mesh = g.meshes[m]
    where = f"{g.path}: mesh {m} {short_repr(mesh.get('name', ''))}"
    listed = _dict(mesh.get("extras")).get("targetNames")
    if listed is None:  # some exporters put them on the first primitive
        first = _list(mesh.get("primitives"))[:1]
        listed = _dict(_dict(first[0] if first else None).get("extras")).get("targetNames")
    if listed is not None and not isinstance(listed, list):
        log.warning("%s: extras.targetNames is not a list; ignored", where)
        listed = None
    if listed is not None and len(listed) != n_targets:
        log.warning("%s: extras.targetNames lists %d names for %d targets", where, len(listed), n_targets)
    names, sources, canon = [], [], []
    for t in range(n_targets):
        own = _text_name(listed[t], f"{where} target {t}") if listed is not None and t < len(listed) else None
        bound = vrm.get((m, t), [])
        name = own or (bound[0] if bound else None)
        source = "extras" if own else f"VRM {vrm_version}" if bound else "index"
        c = next((c for c in map(_canonical, ([own] if own else []) + bound) if c), None)
        if own is None and bound:  # among the expressions naming it, an ARKit one names it best
            name = next((b for b in bound if _canonical(b)), name)
        names.append(name or f"target_{t}")
        sources.append(source)
        canon.append(c)
    return _Names(names, sources, canon)


# ----------------------------------------------------------------------------------------------------------
# primitives


@dataclass
class _Prim:
    """One primitive of one mesh node, in the file's world coordinates."""

    mesh: int
    index: int
    node: int
    where: str
    positions: np.ndarray  # (n, 3)
    triangles: np.ndarray  # (t, 3) local indices
    linear: np.ndarray  # (n, 3, 3) or (3, 3): how a target delta maps into world coordinates
    target_ids: list  # accessor of each target's POSITION (None: no POSITION)
    part: str = "skin"
    eyeball: bool = False
    first: int = 0
    skin: tuple | None = None  # (joint nodes (n, J), weights (n, J) summing to 1) of a skinned primitive


def _primitive(g: GltfDocument, k: int, m: int, p: int, world: dict) -> _Prim:
    node, mesh = g.nodes[k], g.meshes[m]
    prim = mesh["primitives"][p]
    where = f"{g.path}: mesh {m} {short_repr(mesh.get('name', ''))} primitive {p}"
    if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
        raise BankError(f"{where}: expected an object with attributes")
    mode = prim.get("mode", 4)
    if mode != 4:
        raise BankError(f"{where}: mode {short_repr(mode)} ({_MODES.get(mode, 'unknown')}) is not supported; "
                        "expected TRIANGLES (4)")
    if "POSITION" not in prim["attributes"]:
        raise BankError(f"{where}: no POSITION attribute")
    pos = g.read(prim["attributes"]["POSITION"], f"{where}: POSITION")
    if pos.shape[1] != 3:
        raise BankError(f"{where}: POSITION must be VEC3")
    if not np.isfinite(pos).all():
        raise BankError(f"{where}: POSITION holds NaN or infinite values")
    n = len(pos)
    if prim.get("indices") is not None:
        idx = g.read(prim["indices"], f"{where}: indices", integer=True).ravel()
    else:
        idx = np.arange(n)
    if len(idx) % 3 or (idx.size and (idx.min() < 0 or idx.max() >= n)):
        raise BankError(f"{where}: {len(idx)} indices: expected a multiple of 3, each in 0..{n - 1}")
    targets = prim.get("targets") or []
    if not isinstance(targets, list) or not all(isinstance(t, dict) for t in targets):
        raise BankError(f"{where}: targets must be a list of objects")
    skinned = _blend_matrices(g, node, prim, world, n, where)
    blend = None if skinned is None else skinned[0]
    if blend is None:
        w = world[k]
        positions, linear = pos @ w[:3, :3].T + w[:3, 3], w[:3, :3]
    else:
        positions = np.einsum("nij,nj->ni", blend[:, :3, :3], pos) + blend[:, :3, 3]
        linear = blend[:, :3, :3]
    det = np.linalg.det(linear)
    tris = idx.reshape(-1, 3)
    if np.mean(det) < 0:  # a mirroring transform: glTF reverses the winding, and so do we (outward normals)
        tris = tris[:, [0, 2, 1]]
    mat = prim.get("material")
    material = g.materials[mat].get("name") if isinstance(mat, int) and 0 <= mat < len(g.materials) else None
    part, eyeball = guess_part([material, mesh.get("name"), node.get("name")])
    return _Prim(m, p, k, where, positions, tris, linear, [t.get("POSITION") for t in targets], part, eyeball,
                 skin=None if skinned is None else skinned[1:])


def _target(g: GltfDocument, prim: _Prim, t: int, name: str) -> np.ndarray:
    """(n, 3) world-space POSITION delta of target ``t`` of a primitive (zeros where the file has none)."""
    n = len(prim.positions)
    if prim.target_ids[t] is None:
        return np.zeros((n, 3))
    where = f"{prim.where} target {t} {short_repr(name)}"
    d = g.read(prim.target_ids[t], where)
    if d.shape != (n, 3):
        raise BankError(f"{where}: {len(d)} x {d.shape[1]} values, expected {n} VEC3 deltas (one per vertex of "
                        "POSITION)")
    if not np.isfinite(d).all():
        raise BankError(f"{where}: NaN or infinite deltas")
    return d @ prim.linear.T if prim.linear.ndim == 2 else np.einsum("nij,nj->ni", prim.linear, d)


def guess_part(names) -> tuple[str, bool]:
    """(part, is an eyeball) from names tried in order (material, mesh, node): the first keyword found in a
    name's lower-cased letters decides; none -> ("skin", False)."""
    for name in names:
        if not isinstance(name, str):
            continue
        letters = "".join(ch for ch in name.lower() if ch.isalpha())
        for word, part, eyeball in _PART_WORDS:
            if word in letters:
                return part, eyeball
    return "skin", False


# ----------------------------------------------------------------------------------------------------------
# facing, eyes, bones


def facing(positions: np.ndarray, triangles: np.ndarray, motion: np.ndarray) -> tuple[str | None, dict]:
    """The axis (``"+z"``, ``"-z"``, ``"+x"``, ``"-x"``) a face looks along, from two cues, or None if unclear.

    ``motion`` (n,): how far each vertex moves over all targets. (a) the motion-weighted sum of the surface's
    area normals (lips, lids and brows face forward); (b) the offset of the moving vertices' centroid from the
    centroid of the mesh within three times their spread (the static skull behind them). Each cue's horizontal
    part must be at least :data:`FACING_MIN` of the face's extent (a: of its area) and both must name one axis.
    """
    info: dict = {}
    if not motion.any() or not len(triangles):
        return None, {"reason": "no target moves a vertex"}
    extent = float(np.linalg.norm(np.ptp(positions, axis=0))) or 1.0
    a, b, c = (positions[triangles[:, i]] for i in range(3))
    area_normals = 0.5 * np.cross(b - a, c - a)
    tri_motion = motion[triangles].mean(axis=1)
    normal = (tri_motion[:, None] * area_normals).sum(0) / max(float((tri_motion * np.linalg.norm(
        area_normals, axis=1)).sum()), 1e-30)
    w = motion / motion.sum()
    centre = w @ positions
    spread = float(np.sqrt(w @ ((positions - centre) ** 2).sum(1)))
    near = np.linalg.norm(positions - centre, axis=1) < 3 * spread
    offset = (centre - positions[near].mean(0)) / extent
    votes = []
    for cue, v in (("normals", normal), ("centroid", offset)):
        h = np.array([v[0], 0.0, v[2]])
        axis = max(_FACINGS, key=lambda k: float(h @ _FACINGS[k]))
        info[cue] = {"axis": axis, "size": round(float(h @ _FACINGS[axis]), 4)}
        votes.append(axis if h @ _FACINGS[axis] >= FACING_MIN else None)
    if votes[0] is None or votes[0] != votes[1]:
        return None, info
    return votes[0], info


def _rig_to_file(axis: str) -> np.ndarray:
    """4x4 rotation taking MPEG-4 rig axes to the file's world, for a face looking along ``axis`` (y up)."""
    fwd = np.array(_FACINGS[axis])
    up = np.array([0.0, 1.0, 0.0])
    m = np.eye(4)
    m[:3, :3] = np.c_[np.cross(up, fwd), up, fwd]  # columns: the face's left, up, forward
    return m


def _humanoid(g: GltfDocument) -> tuple[dict[str, int], str]:
    """VRM humanoid bones head/leftEye/rightEye -> node, and where they came from."""
    out: dict[str, int] = {}
    vrm1, vrm0 = g.extensions.get("VRMC_vrm"), g.extensions.get("VRM")
    if isinstance(vrm1, dict):
        bones = _dict(_dict(vrm1.get("humanoid")).get("humanBones"))
        for role in ("head", "leftEye", "rightEye"):
            node = _dict(bones.get(role)).get("node")
            if isinstance(node, int) and 0 <= node < len(g.nodes):
                out[role] = node
        return out, "VRMC_vrm humanoid"
    if isinstance(vrm0, dict):
        for b in _list(_dict(vrm0.get("humanoid")).get("humanBones")):
            node = _dict(b).get("node")
            role = _dict(b).get("bone")
            if role in ("head", "leftEye", "rightEye") and isinstance(node, int) and 0 <= node < len(g.nodes):
                out[role] = node
        return out, "VRM humanoid"
    return out, ""


def _tokens(name: str) -> list[str]:
    """Words of a node name: split at non-letters and lower-to-upper case changes, lower-cased."""
    words, cur = [], ""
    for i, ch in enumerate(name):
        if not ch.isalpha():
            words, cur = words + [cur] if cur else words, ""
            continue
        if cur and ch.isupper() and name[i - 1].islower():
            words, cur = words + [cur], ""
        cur += ch
    return [w.lower() for w in words + ([cur] if cur else [])]


def _named_bone(name, role: str) -> bool:
    """Whether a node name looks like the head or an eye bone (``Head``, ``J_Bip_C_Head``, ``LeftEye``, ``Eye_L``)."""
    if not isinstance(name, str):
        return False
    words = _tokens(name)
    if role == "head":
        return bool(words) and words[-1] == "head"
    side = ("l", "left") if role == "leftEye" else ("r", "right")
    return "eye" in words and any(s in words for s in side) and not {"lash", "brow", "lid", "highlight"} & set(words)


def _head_follow(g: GltfDocument, prims: list[_Prim], bones: dict) -> np.ndarray | None:
    """(V,) share of a head turn each vertex follows in the file: a skinned vertex its weights on the head bone and
    the joints below it, an unskinned one 1 under the head bone and 0 elsewhere; None without a head bone."""
    if "head" not in bones:
        return None
    below, stack = set(), [bones["head"]["node"]]
    while stack:
        k = stack.pop()
        if k not in below:
            below.add(k)
            stack.extend(int(c) for c in g.nodes[k].get("children", []) or [])
    parts = []
    for p in prims:
        if p.skin is None:
            parts.append(np.full(len(p.positions), 1.0 if p.node in below else 0.0))
        else:
            nodes, weights = p.skin
            parts.append((weights * np.isin(nodes, list(below))).sum(axis=1).clip(0.0, 1.0))
    return np.concatenate(parts)


def _bones(g: GltfDocument, world: dict, to_rig: np.ndarray) -> dict[str, dict]:
    found, source = _humanoid(g)
    out = {}
    for role in ("head", "leftEye", "rightEye"):
        node, src = found.get(role), source
        if node is None:  # by name: a node without a mesh first (bones), in index order
            cands = [k for k, n in enumerate(g.nodes) if _named_bone(n.get("name"), role)]
            cands.sort(key=lambda k: g.nodes[k].get("mesh") is not None)
            node, src = (cands[0], "node name") if cands else (None, "")
        if node is not None and node in world:
            pos = to_rig[:3, :3] @ world[node][:3, 3]
            out[role] = {"node": node, "name": one_line(g.nodes[node].get("name", ""), 80), "from": src,
                         "position": [round(float(v), 9) for v in pos]}
    return out


def _eyes(neutral: np.ndarray, prims: list[_Prim], midline: float, bones: dict) -> tuple[dict, dict, dict]:
    """(eye vertices, eye centres, how) per side L/R: eyeball primitives' vertices split at the midline, centred
    by a sphere fit (of the sclera's vertices where there are any) where it is a plausible eyeball (residual
    under a quarter of the radius, radius under 0.4 of the eyes' distance), else at the eye bone."""
    from .ict_anatomy import fit_sphere  # with it PyYAML and scipy: only when an avatar is loaded

    ids = np.concatenate([np.arange(p.first, p.first + len(p.positions)) for p in prims if p.eyeball] or
                         [np.zeros(0, np.int64)])
    sclera = np.concatenate([np.arange(p.first, p.first + len(p.positions)) for p in prims
                             if p.eyeball and p.part == "sclera"] or [np.zeros(0, np.int64)])
    sides = {"L": ids[neutral[ids, 0] > midline], "R": ids[neutral[ids, 0] <= midline]}
    fits = {}
    for s, v in sides.items():
        shell = np.intersect1d(v, sclera)
        v = shell if len(shell) >= 8 else v  # the white's shell is the sphere; an iris inside it is not
        if len(v) >= 8:
            c, r = fit_sphere(neutral[v])
            resid = float(np.sqrt(np.mean((np.linalg.norm(neutral[v] - c, axis=1) - r) ** 2)))
            fits[s] = (c, r, resid)
    verts, centres, how = {}, {}, {}
    apart = np.linalg.norm(fits["L"][0] - fits["R"][0]) if len(fits) == 2 else 0.0
    for s, role in (("L", "leftEye"), ("R", "rightEye")):
        if not len(sides[s]):
            continue
        fit = fits.get(s)
        if fit is not None and fit[2] < 0.25 * fit[1] and fit[1] < 0.4 * apart:
            centres[s], how[s] = fit[0], f"sphere fit (radius {fit[1]:.4g}, residual {fit[2]:.2g})"
        elif role in bones:
            centres[s], how[s] = np.array(bones[role]["position"]), f"{role} bone"
        else:
            how[s] = "no plausible sphere and no eye bone: left out"
            continue
        verts[s] = sides[s]
    return verts, centres, how


# ----------------------------------------------------------------------------------------------------------
# FP map


def _fp_entries(spec, label: str):
    """(the FDP id -> vertex mapping, the label messages name) of an FP map given as a YAML path or a dict."""
    if isinstance(spec, (str, os.PathLike)):
        from ..errors import ConfigError
        from ..util.yamlio import load_yaml, read_text

        label = os.fspath(spec)
        try:
            doc = load_yaml(label, text=read_text(label))
        except ConfigError as e:
            raise BankError(str(e)) from None
    else:
        doc = spec
    if isinstance(doc, Mapping) and "fp" in doc:
        doc = doc["fp"]
    if not isinstance(doc, Mapping):
        raise BankError(f"{label}: expected an FP map (FDP id -> vertex index, or an 'fp:' mapping of them)")
    return doc, label


def parse_fp_map(spec, n_vertices: int, label: str = "fp_map") -> dict[str, int]:
    """FDP id -> vertex index from a YAML path (``fp:`` section or a plain mapping) or a dict; ids quoted text."""
    doc, label = _fp_entries(spec, label)
    out = {}
    for key, v in doc.items():
        line = getattr(doc, "line_of", None)
        where = f"{label}:{line(key)}" if line and line(key) else label
        if isinstance(key, (int, float)) and not isinstance(key, bool):
            raise BankError(f"{where}: FP id {key!r} was read as a number; write it as quoted text (\"{key}\"), "
                            "since unquoted 2.10 reads as 2.1, a different point")
        pid = str(key).strip()
        if pid not in FP_IDS:
            raise BankError(f"{where}: {short_repr(pid)} is not an MPEG-4 FDP feature point id (e.g. \"9.3\")")
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v < n_vertices:
            raise BankError(f"{where}: FP {pid} -> {short_repr(v)}: expected a vertex index in 0..{n_vertices - 1}")
        out[pid] = int(v)
    return out


# ----------------------------------------------------------------------------------------------------------
# the rig


@dataclass
class _Face:
    """The pieces of the rig before it is one: prims in rig order and the face's target names."""

    prims: list[_Prim]
    names: _Names
    n_face: int  # prims[:n_face] are the face mesh's
    notes: dict = field(default_factory=dict)


def _collect(g: GltfDocument) -> tuple[_Face, dict]:
    if not g.meshes:
        raise BankError(f"{g.path}: no meshes")
    order, world = _scene_nodes(g)
    instances = [(k, g.nodes[k]["mesh"]) for k in order if g.nodes[k].get("mesh") is not None]
    for k, m in instances:
        _index(m, len(g.meshes), f"{g.path}: node {k}", "mesh")
        if not isinstance(g.meshes[m].get("primitives"), list) or not g.meshes[m]["primitives"]:
            raise BankError(f"{g.path}: mesh {m} {short_repr(g.meshes[m].get('name', ''))}: no primitives")
    if not instances:
        raise BankError(f"{g.path}: no node of the scene shows a mesh")
    vrm, vrm_version = _vrm_names(g)
    counts = {}
    for m in dict.fromkeys(m for _, m in instances):
        prims = g.meshes[m]["primitives"]
        n = [len(p.get("targets") or []) if isinstance(p, dict) else 0 for p in prims]
        if len(set(n)) > 1:
            raise BankError(f"{g.path}: mesh {m} {short_repr(g.meshes[m].get('name', ''))}: its primitives have "
                            f"{', '.join(map(str, n))} targets; glTF requires the same number in every primitive")
        counts[m] = n[0]
    if not any(counts.values()):
        raise BankError(f"{g.path}: no morph targets in any mesh; expected a face mesh with named targets")
    names = {m: _mesh_names(g, m, c, vrm, vrm_version) for m, c in counts.items() if c}
    face_k, face_m = max(((k, m) for k, m in instances if m in names), key=lambda km: names[km[1]].named)
    if not names[face_m].named:
        raise BankError(f"{g.path}: mesh {face_m} {short_repr(g.meshes[face_m].get('name', ''))} has {counts[face_m]} "
                        "morph targets but no names (expected mesh.extras.targetNames or VRM expressions)")
    rest = [(k, m) for k, m in instances if (k, m) != (face_k, face_m)]
    V = 0
    for _, m in instances:  # bounded before anything is read
        for p in g.meshes[m]["primitives"]:
            acc = _dict(_dict(p).get("attributes")).get("POSITION")
            count = g.accessors[acc].get("count") if isinstance(acc, int) and 0 <= acc < len(g.accessors) else 0
            V += count if isinstance(count, int) and count > 0 else 0  # a bad count is refused when read
    if V > MAX_VERTICES:
        raise BankError(f"{g.path}: {V:,} vertices in the scene's meshes, expected at most {MAX_VERTICES:,}")
    if V * counts[face_m] > MAX_TARGET_VALUES:
        raise BankError(f"{g.path}: {counts[face_m]} targets over {V:,} vertices exceed {MAX_TARGET_VALUES:,} target "
                        "rows (vertices x targets)")
    prims = []
    for k, m in [(face_k, face_m)] + rest:
        prims += [_primitive(g, k, m, p, world) for p in range(len(g.meshes[m]["primitives"]))]
    n_face = len(g.meshes[face_m]["primitives"])
    first = 0
    for p in prims:
        p.first, first = first, first + len(p.positions)
    face = _Face(prims, names[face_m], n_face, {"vrm": vrm_version, "other_names": names})
    return face, world


def _targets(g: GltfDocument, face: _Face, V: int) -> tuple[list[np.ndarray], dict[str, list[int]], dict]:
    """(V, 3) world delta of each face target (joined by same-named targets of other meshes), the meshes that
    carry each, and the other meshes' targets left out."""
    own = face.names
    keys = [{own.names[t]} | ({own.canonical[t]} if own.canonical[t] else set()) for t in range(len(own.names))]
    arrays = [np.zeros((V, 3), np.float32) for _ in own.names]
    carried: dict[str, list[int]] = {n: [] for n in own.names}
    ignored: dict[str, list[str]] = {}
    for i, p in enumerate(face.prims):
        if i < face.n_face:
            pairs = [(t, t) for t in range(len(own.names))]
        else:
            other = face.notes["other_names"].get(p.mesh)
            pairs = []
            for s in range(len(p.target_ids)):
                ks = {other.names[s]} | ({other.canonical[s]} if other.canonical[s] else set())
                t = next((t for t, k in enumerate(keys) if k & ks), None)
                if t is None:
                    ignored.setdefault(str(p.mesh), []).append(other.names[s])
                else:
                    pairs.append((s, t))
        for s, t in pairs:
            arrays[t][p.first:p.first + len(p.positions)] = _target(g, p, s, own.names[t])
            if p.mesh not in carried[own.names[t]]:
                carried[own.names[t]].append(p.mesh)
    return arrays, carried, {k: sorted(set(v)) for k, v in ignored.items()}


def _keyed_targets(path: str, names: _Names, deltas: list[np.ndarray], R: np.ndarray
                   ) -> tuple[dict[str, np.ndarray], dict[int, str]]:
    """(rig targets: each face target under its file name, and under its canonical name where that is free;
    target index -> the key a rig bank uses: the canonical name where it holds the target, else the file name).
    File names come first: a canonical alias never hides another target's own name."""
    targets: dict[str, np.ndarray] = {}
    keys: dict[int, str] = {}
    for t, name in enumerate(names.names):
        if name in targets:
            log.warning("%s: two face targets are named %s; the second (target %d) is left out", path,
                        short_repr(name), t)
            deltas[t] = None
            continue
        targets[name] = (deltas[t] @ R.T).astype(np.float32)
        deltas[t] = None  # the world-space copy is no longer needed
        keys[t] = name
    for t, name in list(keys.items()):
        c = names.canonical[t]
        if c and c != name and c in targets:
            log.warning("%s: target %s is ARKit's %s, but another target has that name; kept under %s only", path,
                        short_repr(name), c, short_repr(name))
        elif c:
            targets[c] = targets[name]
            keys[t] = c
    return targets, keys


def load_avatar_rig(path: str | os.PathLike, fp_map: str | os.PathLike | Mapping | None = None,
                    find_fps: FpFinder | bool | None = None) -> Rig:
    """The avatar at ``path`` (.glb, .gltf or .vrm) as a Rig (see the module docstring).

    ``find_fps(rig)`` places FPs on the rig as loaded, whose ``fp`` holds the ``fp_map``'s entries (anchors it may
    use), returning ``{FDP id: vertex}`` or an :class:`~fapstream.face.fpfind.FpResult`; the ``fp_map``'s entries
    replace any it returns. None: the default finder; False: no finder and no FPs required (the ``fp_map``'s
    entries only)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise BankError(f"{path}: no such avatar file")
    g = GltfDocument(path)
    face, world = _collect(g)
    prims, names = face.prims, face.names
    V = prims[-1].first + len(prims[-1].positions)
    world_pos = np.concatenate([p.positions for p in prims])
    deltas, carried, ignored = _targets(g, face, V)
    # facing: from the face mesh's own geometry and motion, else the file's convention
    n_face = prims[face.n_face - 1].first + len(prims[face.n_face - 1].positions)
    tris_face = np.concatenate([p.triangles + p.first for p in prims[:face.n_face]])
    motion = sum(np.linalg.norm(d[:n_face], axis=1) for d in deltas)
    convention = "-z" if face.notes["vrm"] == "0.x" else "+z"
    axis, cues = facing(world_pos[:n_face], tris_face, motion)
    if axis is None:
        axis, how = convention, "the file's convention (the geometry is not clear)"
    else:
        how = "geometry (motion of the face's targets)"
        if axis != convention:
            log.warning("%s: the face looks along %s, not %s as %s files do; rotated to face +z", path, axis,
                        convention, "VRM 0.x" if convention == "-z" else "glTF")
    to_file = _rig_to_file(axis)
    to_rig = to_file.T
    R = to_rig[:3, :3]
    neutral = world_pos @ R.T
    faces = np.concatenate([p.triangles + p.first for p in prims]).astype(np.int32)
    part_names = tuple(["skin"] + [n for n in PART_NAMES if n != "skin" and any(p.part == n for p in prims)])
    face_part = np.concatenate([np.full(len(p.triangles), part_names.index(p.part), np.int16) for p in prims])
    bones = _bones(g, world, to_rig)
    follow = _head_follow(g, prims, bones)
    face_x = neutral[:n_face, 0]
    eye_vertices, eye_centres, eye_how = _eyes(neutral, prims, 0.5 * (face_x.min() + face_x.max()), bones)
    skin = np.concatenate([np.arange(p.first, p.first + len(p.positions)) for p in prims[:face.n_face]
                           if p.part in SKIN_PARTS] or [np.zeros(0, np.int64)])
    targets, keys = _keyed_targets(path, names, deltas, R)
    rig_bank, kinds, arkit, table = [], {}, {}, []
    for t, key in keys.items():
        name, c = names.names[t], names.canonical[t] if key == names.canonical[t] else None
        if c:
            arkit[c] = name
        kinds[key] = "gaze" if (c or "").startswith("eyeLook") else "face"
        if kinds[key] == "face" or not eye_vertices:  # eyes the player turns need no gaze shapes
            rig_bank.append(key)
        table.append({"index": t, "name": name, "canonical": c, "from": names.sources[t], "meshes": carried[name]})
    rig = Rig(
        name=os.path.splitext(os.path.basename(path))[0] or "avatar",
        neutral=neutral,
        faces=faces,
        targets=targets,
        fp={},
        face_part=face_part,
        part_names=part_names,
        eye_vertices=eye_vertices,
        eye_centres=eye_centres,
        pivot=np.array(bones["head"]["position"]) if "head" in bones else None,
        head_follow=follow,
        skin_vertices=skin if skin.size else None,
        units="m",
        rig_bank=tuple(rig_bank),
        meta={
            "source": path,
            "format": {".vrm": "vrm"}.get(os.path.splitext(path)[1].lower(), "gltf"),
            "vrm": face.notes["vrm"],
            "face_mesh": prims[0].mesh,
            "face_node": prims[0].node,
            "primitives": [{"mesh": p.mesh, "primitive": p.index, "node": p.node, "first": p.first,
                            "count": len(p.positions), "part": p.part} for p in prims],
            "targets": table,
            "arkit": arkit,
            "shape_kinds": kinds,
            "ignored_targets": ignored,
            "bones": bones,
            "eyes": eye_how,
            "facing": {"axis": axis, "how": how, "convention": convention, "cues": cues},
            "rig_to_file": [[round(float(v), 12) for v in row] for row in to_file],
            "skinning": "rest pose: joints' world matrices x inverse bind matrices; a skinned node's own "
                        "transform ignored",
            "pivot_method": "the head bone's position" if "head" in bones else "none (no head bone)",
        },
    )
    given = parse_fp_map(fp_map, V) if fp_map is not None else {}
    rig.fp = dict(given)
    rig.check()
    found, how, missing = _found_fps(rig, path, V, given, find_fps)
    rig.fp = {**found, **given}
    if rig.fp:
        if isinstance(fp_map, (str, os.PathLike)):
            rig.meta["fp_map"] = os.fspath(fp_map)
        rig.meta["fp_from"] = {k: "fp_map" if k in given else f"found: {how[k]}" if k in how else "found"
                               for k in FP_IDS if k in rig.fp}
        rig.meta["fp_missing"] = {k: why for k, why in missing.items() if k not in rig.fp}
        problems = check_fp_map(rig.fp_positions(), symmetric=False)
        for msg in problems:
            log.warning("%s: FP map: %s", path, msg)
        rig.meta["fp_problems"] = problems
    if find_fps is not False:
        _require_fapu_fps(rig, path, missing)
    return rig.check()


def _found_fps(rig: Rig, path: str, V: int, given: dict[str, int], finder
               ) -> tuple[dict[str, int], dict[str, str], dict[str, str]]:
    """(FDP id -> vertex, how, why missing) from the finder; nothing when it is off or the fp_map is complete."""
    if finder is False or (finder is None and set(FAP_FPS) <= set(given)):
        return {}, {}, {}
    if finder is None:
        from ..face import fpfind

        finder = fpfind.find_fps
    result = finder(rig)
    if isinstance(result, FpResult):
        fp, how, missing = result.fp, result.how, result.missing
    else:
        fp, how, missing = dict(result), {}, {}
    return parse_fp_map(dict(fp), V, f"{path}: FPs found"), dict(how), dict(missing)


def _require_fapu_fps(rig: Rig, path: str, missing: dict[str, str]) -> None:
    """One line naming the FPs the FAPU need that the rig lacks: why, and how to give them."""
    lacking = [p for p in REQUIRED_FPS if p not in rig.fp]
    if not lacking:
        return
    why = "; ".join(f"{p} ({feature_point(p).description}): {missing.get(p, 'not found')}" for p in lacking)
    raise BankError(f"{path}: cannot place the feature point{'s' * (len(lacking) > 1)} the FAPU are measured "
                    f"from: {why}; give {'them' if len(lacking) > 1 else 'it'} in an FP map YAML (fp_map), e.g. "
                    f"\"{lacking[0]}\": VERTEX")
