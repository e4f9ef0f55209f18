"""Held-out test avatars: glTF/VRM files built from the shipped ICT-FaceKit (MIT) that differ from every face in
the repository, with the truth an importer or an FP finder is measured against.

What differs from ICT-FaceKit as shipped (all seeded, so each seed is another face):

- proportions: a smooth non-linear warp (wider jaw, longer nose, narrower eyes, face length and head size),
  targets warped consistently (``warp(neutral + delta) - warp(neutral)``); the eyeballs move rigidly with the
  warp of their centres, so they stay spheres;
- vertex order: each primitive holds a seeded permutation of its vertices and triangles (corners rotated too);
  the face is three primitives (skin, mouth and eye sockets, lashes), the eyes (white, cornea, iris, pupil) and
  the teeth (teeth, gums, tongue) are meshes of their own under their own nodes;
- placement: metres at standing height (eyes about 1.6 m up) through a node chain (an ``Armature`` rotated
  -90 degrees about x and scaled 0.01, as Z-up centimetre exports are, then seeded small rotations down to the
  head); mesh data is stored in each node's local frame;
- shapes: the 52 ARKit targets only, named from ICT's (``eyeBlink_L`` -> ``eyeBlinkLeft``; ICT's split
  ``browInnerUp_L/_R`` and ``cheekPuff_L/_R`` summed), in a seeded order; ``tongueOut``, which ICT lacks, is
  made here (the tongue pushed out between the lips, the jaw 0.4 open). Deltas under 10 microns are zeroed.

Formats (:func:`write_avatar`): ``glb`` (dense float targets, a node given as a matrix), ``gltf`` (a ``.bin``
beside it plus a ``data:`` URI buffer; sparse targets; eyes and teeth quantised to normalized shorts under
KHR_mesh_quantization), ``vrm0`` (faces -Z; names only from ``VRM.blendShapeMaster`` Perfect Sync clips,
capitalised, plus presets A and Blink; interleaved POSITION/NORMAL) and ``vrm1`` (``VRMC_vrm`` custom
expressions; the head skinned to Head, its neck easing to Neck, with a node transform a reader must ignore). Also
:func:`write_cube` (targets on nothing face-like, or no targets).

The truth (:class:`TestAvatar`) is in the rig's coordinates (metres, MPEG-4 axes: x the face's left, y up, z
out of the face) and the loader's vertex order (the face's primitives, then the eyes and teeth in node order).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ICT_SPLIT = {"browInnerUp": ("browInnerUp_L", "browInnerUp_R"), "cheekPuff": ("cheekPuff_L", "cheekPuff_R")}
NOT_ARKIT = ("cheekRaiser_L", "cheekRaiser_R", "PupilDilate_L", "PupilDilate_R")
DELTA_FLOOR_CM = 1e-3  # deltas below this (10 microns) are zeroed, so targets are local and sparse
CM = 0.01  # metres per centimetre
STANDING = np.array([0.0, 1.56, 0.0])  # where ICT's origin goes, metres: eyes at about 1.6 m
FLOAT, UINT, USHORT, SHORT, UBYTE = 5126, 5125, 5123, 5122, 5121
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
FORMATS = ("glb", "gltf", "vrm0", "vrm1")
_SUFFIX = {"glb": ".glb", "gltf": ".gltf", "vrm0": ".vrm", "vrm1": ".vrm"}

# pieces: the face's primitives (material, ICT geometries), then each eye's and the teeth's (material, ICT parts)
FACE_PRIMS = (("Skin", ("face", "head_neck")), ("Mouth", ("mouth_socket", "eye_socket_L", "eye_socket_R")),
              ("Lashes", ("eyelashes_L", "eyelashes_R")))
EYE_PRIMS = (("EyeWhite", "sclera"), ("Cornea", "cornea"), ("Iris", "iris"), ("Pupil", "pupil"))
TEETH_PRIMS = (("Teeth", "teeth"), ("Gums", "gums"), ("Tongue", "tongue"))


def apple_name(ict: str) -> str:
    """Apple's spelling of an ICT-FaceKit shape name (the test's own rule, independent of fapstream.arkit)."""
    for tag, side in (("_L", "Left"), ("_R", "Right")):
        if ict.endswith(tag):
            return ict[:-2] + side
    return ict


@lru_cache(maxsize=1)
def ict():
    """The shipped ICT-FaceKit rig and its 52 ARKit shapes (cm, ICT's own axes = MPEG-4's), unwarped."""
    from fapstream.bank.sources import load_rig

    rig = load_rig("ict")
    shapes = {s: rig.targets[t].astype(np.float64) for s, t in rig.meta["ict_shapes"].items()}
    arkit = {}
    for s, d in shapes.items():
        if s in NOT_ARKIT or any(s in sides for sides in ICT_SPLIT.values()):
            continue
        arkit[apple_name(s)] = d
    for whole, sides in ICT_SPLIT.items():
        arkit[whole] = shapes[sides[0]] + shapes[sides[1]]
    tongue = np.zeros(rig.n_vertices, bool)
    tongue[rig.faces[rig.face_part == rig.part_names.index("tongue")].ravel()] = True
    T = rig.neutral[tongue]
    z = (T[:, 2] - T[:, 2].min()) / np.ptp(T[:, 2])
    front = _smoothstep((z - 0.3) / 0.4)  # the front part slides out whole, the root stretches
    body = _smoothstep((T[:, 1] - T[:, 1].min() - 0.6) / 0.6)  # the tongue, not the floor of the mouth under it
    push = np.zeros_like(rig.neutral)
    push[tongue] = (front * body)[:, None] * np.array([0.0, 0.35, 2.6]) - np.c_[0.15 * front * T[:, 0], 0 * z, 0 * z]
    arkit["tongueOut"] = push + 0.4 * shapes["jawOpen"]
    assert len(arkit) == 52, sorted(arkit)
    return rig, arkit


# ----------------------------------------------------------------------------------------------------------
# the warp


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


@dataclass(frozen=True)
class Warp:
    """A smooth, seeded change of proportions in ICT's centimetres (x left, y up, z forward)."""

    jaw: float  # widening of the lower face (fraction of x)
    nose: float  # forward and downward growth of the nose, cm
    eyes: float  # narrowing at eye height (fraction of x)
    length: float  # stretch of the face's height about the eyes (fraction)
    size: float  # overall scale
    y_eye: float
    y_mouth: float
    y_chin: float
    nose_tip: tuple

    @classmethod
    def seeded(cls, seed: int, rig) -> "Warp":
        rng = np.random.default_rng(1000 + seed)
        p = rig.fp_positions()
        return cls(jaw=rng.uniform(0.06, 0.14), nose=rng.uniform(0.35, 0.8), eyes=rng.uniform(0.04, 0.08),
                   length=rng.uniform(-0.04, 0.07), size=rng.uniform(0.92, 1.08),
                   y_eye=float(rig.eye_centres["L"][1]), y_mouth=float(p["8.3"][1]), y_chin=float(p["2.1"][1]),
                   nose_tip=tuple(float(v) for v in p["9.3"]))

    def __call__(self, P: np.ndarray) -> np.ndarray:
        x, y, z = (P[:, i].astype(np.float64) for i in range(3))
        top = self.y_mouth + 2.0
        lower = _smoothstep((top - y) / (top - self.y_chin))
        band = np.exp(-(((y - self.y_eye) / 1.6) ** 2))
        nx, ny, nz = self.nose_tip
        bump = np.exp(-((x / 1.3) ** 2) - (((y - ny) / 1.8) ** 2)) * _smoothstep((z - nz + 3.0) / 3.0)
        x2 = x * (1 + self.jaw * lower) * (1 - self.eyes * band)
        y2 = self.y_eye + (y - self.y_eye) * (1 + self.length) - 0.4 * self.nose * bump
        z2 = z + self.nose * bump
        return self.size * np.stack([x2, y2, z2], axis=1)


# ----------------------------------------------------------------------------------------------------------
# the held-out face: warped, permuted, in pieces


@dataclass
class Piece:
    """One primitive: its ICT vertices in file order (seam vertices are in each primitive they border), its
    triangles (local indices) and material."""

    mesh: str
    material: str
    ict_ids: np.ndarray  # (n,) ICT vertex of each file vertex
    triangles: np.ndarray  # (t, 3) local


@dataclass
class Face:
    """A held-out face (cm, ICT axes, before placement): warped neutral and targets on ICT's vertex numbers."""

    seed: int
    neutral: np.ndarray  # (N, 3) cm
    targets: dict[str, np.ndarray]  # Apple name -> (N, 3) cm
    pieces: list[Piece]  # Face prims, Eye_L prims, Eye_R prims, Teeth prims: the loader's order
    order: list[str]  # target order in the files
    eye_centres: dict[str, np.ndarray]  # cm
    pivot: np.ndarray  # cm
    fp_ict: dict[str, int]  # FDP id -> ICT vertex
    warp: Warp

    def mesh_pieces(self, mesh: str) -> list[Piece]:
        return [p for p in self.pieces if p.mesh == mesh]


def _geometry_of(v: np.ndarray) -> np.ndarray:
    from fapstream.importers.ict import GEOMETRIES

    starts = np.array([g[0] for g in GEOMETRIES.values()])
    return np.array(list(GEOMETRIES))[np.searchsorted(starts, v, side="right") - 1]


@lru_cache(maxsize=4)
def held_out_face(seed: int = 0) -> Face:
    """The face of ``seed`` (memoised): ICT warped, its vertices and triangles permuted per primitive."""
    from fapstream.importers.ict import IRIS, SCLERA

    rig, arkit = ict()
    warp = Warp.seeded(seed, rig)
    rng = np.random.default_rng(seed)
    N = rig.neutral
    eye = {s: np.arange(SCLERA[s][0], IRIS[s][1] + 1) for s in ("L", "R")}
    moved = {s: warp(rig.eye_centres[s][None])[0] - rig.eye_centres[s] for s in eye}
    neutral = warp(N)
    for s, ids in eye.items():  # eyeballs: rigid, with their centres
        neutral[ids] = N[ids] + moved[s]
    targets = {}
    for name, d in arkit.items():
        w = warp(N + d) - warp(N)
        for ids in eye.values():
            w[ids] = d[ids]
        w[np.abs(w).max(axis=1) < DELTA_FLOOR_CM] = 0.0
        targets[name] = w
    tris = rig.faces
    corner = [_geometry_of(tris[:, i]) for i in range(3)]
    geo = np.where(corner[1] == corner[2], corner[1], corner[0])  # the geometry of two corners, else the first's
    part = np.array(rig.part_names)[rig.face_part]
    plan = [("Face", m, np.isin(geo, g)) for m, g in FACE_PRIMS]
    for s in ("L", "R"):
        plan += [(f"Eye_{s}", m, (part == p) & (geo == f"eyeball_{s}")) for m, p in EYE_PRIMS]
    plan += [("Teeth", m, part == p) for m, p in TEETH_PRIMS]
    assert (np.sum([sel for _, _, sel in plan], axis=0) == 1).all()  # every triangle in one primitive
    pieces, seen = [], np.zeros(len(N), bool)
    for mesh, material, sel in plan:
        t = tris[sel]
        t = t[rng.permutation(len(t))]
        t = np.roll(t, rng.integers(0, 3), axis=1)  # a cyclic corner shift keeps the winding
        ids = np.unique(t)  # a vertex on the seam of two primitives is in both, as exporters split them
        seen[ids] = True
        ids = ids[rng.permutation(len(ids))]
        local = np.empty(len(N), np.int64)
        local[ids] = np.arange(len(ids))
        pieces.append(Piece(mesh, material, ids, local[t].astype(np.int64)))
    from fapstream.importers.ict import ict_fp_map

    fp = dict(ict_fp_map())
    assert seen[list(fp.values())].all()
    # the eyes' centres: the sphere of each white (without the cornea's bulge), fitted here, moved with the eye
    white = {s: np.unique(p.ict_ids) for s in eye for p in pieces if p.mesh == f"Eye_{s}" and p.material == "EyeWhite"}
    centres = {s: _sphere_centre(neutral[white[s]]) for s in eye}
    return Face(seed, neutral, targets, pieces, list(np.array(sorted(targets))[rng.permutation(len(targets))]),
                centres, warp(rig.pivot[None])[0], fp, warp)


def _sphere_centre(P: np.ndarray) -> np.ndarray:
    """Least-squares sphere centre: |p - c|^2 = r^2 is linear in (c, r^2 - |c|^2)."""
    A = np.c_[2 * P, np.ones(len(P))]
    return np.linalg.lstsq(A, (P * P).sum(1), rcond=None)[0][:3]


# ----------------------------------------------------------------------------------------------------------
# nodes


def _trs(t=(0, 0, 0), q=(0, 0, 0, 1), s=(1, 1, 1)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix() * np.asarray(s, float)
    m[:3, 3] = t
    return m


@dataclass
class Nodes:
    """A node tree being built: names, local matrices, parents; world matrices by the test's own math."""

    names: list = field(default_factory=list)
    local: list = field(default_factory=list)
    parent: list = field(default_factory=list)
    trs: list = field(default_factory=list)  # (t, q, s) or None where the node is written as a matrix

    def add(self, name, parent=None, t=(0, 0, 0), q=(0, 0, 0, 1), s=(1, 1, 1), as_matrix=False) -> int:
        self.names.append(name)
        self.local.append(_trs(t, q, s))
        self.parent.append(parent)
        self.trs.append(None if as_matrix else (list(map(float, t)), list(map(float, q)), list(map(float, s))))
        return len(self.names) - 1

    def world(self, k) -> np.ndarray:
        return self.local[k] if self.parent[k] is None else self.world(self.parent[k]) @ self.local[k]

    def place(self, k, parent, world_pos) -> None:
        """Set node ``k``'s translation so that its world position is ``world_pos`` under ``parent``."""
        t = (np.linalg.inv(self.world(parent)) @ np.r_[world_pos, 1.0])[:3]
        self.local[k][:3, 3] = t
        if self.trs[k] is not None:
            self.trs[k] = (list(map(float, t)), self.trs[k][1], self.trs[k][2])


def _small_rotation(rng, degrees: float) -> tuple:
    axis = rng.normal(size=3)
    return tuple(Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(-degrees, degrees)))
                 .as_quat())


# ----------------------------------------------------------------------------------------------------------
# the glTF document


class Doc:
    """A glTF document being written with pygltflib: buffers of bytes, views, accessors."""

    def __init__(self):
        from pygltflib import GLTF2, Asset

        self.g = GLTF2(asset=Asset(version="2.0", generator="fapstream tests/avatars.py"))
        self.blobs = [bytearray()]

    def view(self, data: bytes, buffer: int = 0, target=None, stride=None) -> int:
        from pygltflib import BufferView

        blob = self.blobs[buffer]
        blob.extend(b"\0" * ((-len(blob)) % 4))
        self.g.bufferViews.append(BufferView(buffer=buffer, byteOffset=len(blob), byteLength=len(data), target=target,
                                             byteStride=stride))
        blob.extend(data)
        return len(self.g.bufferViews) - 1

    def accessor(self, a: np.ndarray, *, buffer=0, target=ARRAY_BUFFER, bounds=False, normalized=False,
                 sparse=False, view=None, offset=0) -> int:
        from pygltflib import Accessor, AccessorSparseIndices, AccessorSparseValues, Sparse

        a = np.asarray(a)
        width = 1 if a.ndim == 1 else a.shape[1]
        ctype = {np.float32: FLOAT, np.uint32: UINT, np.uint16: USHORT, np.int16: SHORT, np.uint8: UBYTE}[a.dtype.type]
        kind = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}[width]
        acc = Accessor(componentType=ctype, count=len(a), type=kind, normalized=normalized or None, byteOffset=None)
        if sparse:
            rows = np.flatnonzero(np.any(a.reshape(len(a), -1) != 0, axis=1))
            if len(rows):
                acc.sparse = Sparse(count=len(rows),
                                    indices=AccessorSparseIndices(bufferView=self.view(rows.astype(np.uint32).tobytes(),
                                                                                       buffer), componentType=UINT),
                                    values=AccessorSparseValues(bufferView=self.view(a[rows].tobytes(), buffer)))
        elif view is not None:
            acc.bufferView, acc.byteOffset = view, offset
        elif target == ARRAY_BUFFER and a.ndim == 2 and (a.itemsize * width) % 4:  # vertex data: 4-byte strides
            padded = np.zeros((len(a), width + 1), a.dtype)
            padded[:, :width] = a
            acc.bufferView = self.view(padded.tobytes(), buffer, target, stride=padded.itemsize * (width + 1))
        else:
            acc.bufferView = self.view(a.tobytes(), buffer, target)
        if bounds:
            flat = a.reshape(len(a), -1)
            cast = float if ctype == FLOAT else int
            acc.min = [cast(v) for v in flat.min(axis=0)] if len(a) else [0] * width
            acc.max = [cast(v) for v in flat.max(axis=0)] if len(a) else [0] * width
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1

    def save(self, path: Path, binary: bool) -> None:
        from pygltflib import Buffer

        if binary:
            self.g.buffers = [Buffer(byteLength=len(self.blobs[0]))]
            self.g.set_binary_blob(bytes(self.blobs[0]))
            self.g.save_binary(str(path))
            return
        bin_path = path.with_suffix(".bin")
        bin_path.write_bytes(bytes(self.blobs[0]))
        self.g.buffers = [Buffer(byteLength=len(self.blobs[0]), uri=bin_path.name)]
        for blob in self.blobs[1:]:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(blob)).decode("ascii")
            self.g.buffers.append(Buffer(byteLength=len(blob), uri=uri))
        self.g.save_json(str(path))


def _normals(P: np.ndarray, tris: np.ndarray) -> np.ndarray:
    from fapstream.util.geometry import vertex_normals

    n = vertex_normals(P, tris)
    bad = ~(np.abs(np.linalg.norm(n, axis=1) - 1) < 1e-3)
    n[bad] = (0.0, 0.0, 1.0)
    return n.astype(np.float32)


# ----------------------------------------------------------------------------------------------------------
# writing an avatar


@dataclass
class TestAvatar:
    """A written avatar and its truth, in rig coordinates (metres, MPEG-4 axes) and the loader's vertex order."""

    path: Path
    fmt: str
    seed: int
    neutral: np.ndarray  # (V, 3)
    targets: dict[str, np.ndarray]  # Apple name -> (V, 3)
    file_names: dict[str, str]  # Apple name -> the name the file gives it
    prim_counts: list[int]  # vertices of each primitive, loader order (the face's first)
    n_face_prims: int
    fp: dict[str, np.ndarray]  # FDP id -> (3,) true position
    fp_vertex: dict[str, int]  # FDP id -> vertex in the loader's numbering
    eye_centres: dict[str, np.ndarray]
    head: np.ndarray  # the head bone (= the pivot)
    to_file: np.ndarray  # (4, 4) rig -> file world
    nodes: dict[str, int] = field(default_factory=dict)


def _rig_coords(P_cm: np.ndarray) -> np.ndarray:
    return CM * np.asarray(P_cm, float) + STANDING


def _file_names(fmt: str, order: list[str]) -> dict[str, str]:
    if fmt in ("gltf", "vrm0"):  # Live Link / Perfect Sync style: capitalised
        return {n: n[0].upper() + n[1:] for n in order}
    return {n: n for n in order}


def write_avatar(folder: Path, fmt: str, seed: int = 0, name: str | None = None, facing: str | None = None
                 ) -> TestAvatar:
    """Write the held-out avatar of ``seed`` in format ``fmt`` (see the module docstring) into ``folder``; it
    looks along ``facing`` ("+z" or "-z"; default: -z for VRM 0.x, else +z, as those formats expect)."""
    assert fmt in FORMATS, fmt
    face = held_out_face(seed)
    rng = np.random.default_rng(100 + seed)
    path = Path(folder) / f"{name or f'heldout{seed}_{fmt}'}{_SUFFIX[fmt]}"
    facing = facing or ("-z" if fmt == "vrm0" else "+z")
    flip = np.diag([-1.0, 1.0, -1.0, 1.0]) if facing == "-z" else np.eye(4)  # rig -> file world

    def to_world(P_cm):
        return (flip[:3, :3] @ _rig_coords(P_cm).T).T

    nodes = Nodes()
    skinned = fmt == "vrm1"
    face_frame = []
    # a skinned mesh's node transform is ignored by the glTF rule: give it one a reader must not apply
    face_root = nodes.add("Face", t=(0.3, 0.0, -0.2), q=_small_rotation(rng, 30)) if skinned else None
    arm = nodes.add("Armature", q=tuple(Rotation.from_euler("x", -90, degrees=True).as_quat()), s=(CM, CM, CM))
    hips = nodes.add("Hips", arm, t=(0, 0, 100))
    spine = nodes.add("Spine", hips, t=(0, 0, 25), q=_small_rotation(rng, 8), as_matrix=fmt == "glb")
    neck = nodes.add("Neck", spine, t=(0, 0, 20), q=_small_rotation(rng, 8), as_matrix=fmt == "vrm0")
    head = nodes.add("Head", neck, q=_small_rotation(rng, 8))
    nodes.place(head, neck, to_world(face.pivot[None])[0])
    if not skinned:
        face_node = nodes.add("Face", head, t=rng.uniform(-3, 3, 3), q=_small_rotation(rng, 20))
    else:
        face_node = face_root
    eye_nodes = {}
    for s, bone in (("L", "LeftEye"), ("R", "RightEye")):
        b = nodes.add(bone, head, q=_small_rotation(rng, 5))
        nodes.place(b, head, to_world(face.eye_centres[s][None])[0])
        eye_nodes[s] = (b, nodes.add(f"Eye_{s}", b, t=rng.uniform(-0.5, 0.5, 3), q=_small_rotation(rng, 40)))
    teeth_node = nodes.add("Teeth", head, t=rng.uniform(-2, 2, 3), q=_small_rotation(rng, 10), s=(1.0, 1.0, 1.0))
    quantised = fmt == "gltf"

    doc = Doc()
    if quantised:
        doc.blobs.append(bytearray())  # the eyes' buffer, written as a data: URI
        doc.g.extensionsUsed = ["KHR_mesh_quantization"]
        doc.g.extensionsRequired = ["KHR_mesh_quantization"]
    names = _file_names(fmt, face.order)
    truth_pos, truth_tgt, counts = [], {n: [] for n in face.order}, []
    mesh_index, mesh_targets = {}, {}
    for mesh, node in [("Face", face_node), ("Eye_L", eye_nodes["L"][1]), ("Eye_R", eye_nodes["R"][1]),
                       ("Teeth", teeth_node)]:
        pieces = face.mesh_pieces(mesh)
        all_ids = np.concatenate([p.ict_ids for p in pieces])
        if mesh == "Face":
            order = face.order
        else:
            order = [n for n in face.order if np.any(face.targets[n][all_ids])]
        mesh_targets[mesh] = order
        quant = quantised and mesh != "Face"
        if skinned and mesh == "Face":  # the data's own frame, somewhere near the head
            data_frame = nodes.world(head) @ _trs(rng.uniform(-5, 5, 3), _small_rotation(rng, 25))
            face_frame = [data_frame]
        else:
            data_frame = nodes.world(node)
        if quant:  # positions stored in the node's parent frame, quantised: the node's TRS dequantises
            par = nodes.world(nodes.parent[node])
            P = np.concatenate([(np.linalg.inv(par) @ np.c_[to_world(face.neutral[p.ict_ids]),
                                                            np.ones(len(p.ict_ids))].T).T[:, :3] for p in pieces])
            D = [(np.linalg.inv(par)[:3, :3] @ (flip[:3, :3] @ (CM * face.targets[n][all_ids]).T)).T for n in order]
            lo, hi = P.min(0), P.max(0)
            o = 0.5 * (lo + hi)
            sc = 1.02 * max([0.5 * float((hi - lo).max())] + [float(np.abs(d).max()) for d in D])
            nodes.local[node] = _trs(o, (0, 0, 0, 1), (sc, sc, sc))
            nodes.trs[node] = (list(map(float, o)), [0.0, 0.0, 0.0, 1.0], [sc] * 3)
            data_frame = nodes.world(node)
        inv = np.linalg.inv(data_frame)
        prims = []
        for p in pieces:
            W = to_world(face.neutral[p.ict_ids])
            local = (inv @ np.c_[W, np.ones(len(W))].T).T[:, :3]
            deltas = {n: (inv[:3, :3] @ (flip[:3, :3] @ (CM * face.targets[n][p.ict_ids]).T)).T for n in order}
            if quant:
                q = np.round(local * 32767).astype(np.int16)
                local = q / 32767.0
                qd = {n: np.round(d * 32767).astype(np.int16) for n, d in deltas.items()}
                deltas = {n: v / 32767.0 for n, v in qd.items()}
                pos_acc = doc.accessor(q, buffer=1 if mesh.startswith("Eye") else 0, bounds=True, normalized=True)
                tgt_acc = [doc.accessor(qd[n], bounds=True, normalized=True, sparse=True) for n in order]
            else:
                local32 = local.astype(np.float32)
                local = local32.astype(np.float64)
                d32 = {n: d.astype(np.float32) for n, d in deltas.items()}
                deltas = {n: d.astype(np.float64) for n, d in d32.items()}
                if fmt == "vrm0" and mesh == "Face":  # interleaved POSITION + NORMAL
                    inter = np.c_[local32, _normals(local32, p.triangles)].astype(np.float32)
                    view = doc.view(inter.tobytes(), target=ARRAY_BUFFER, stride=24)
                    pos_acc = doc.accessor(local32, bounds=True, view=view, offset=0)
                    nrm_acc = doc.accessor(inter[:, 3:], view=view, offset=12)
                else:
                    pos_acc, nrm_acc = doc.accessor(local32, bounds=True), None
                dense = fmt == "glb" and mesh == "Face"
                tgt_acc = [doc.accessor(d32[n], bounds=True, sparse=not dense) for n in order]
            # the truth: what the file encodes, through the same transforms, in rig coordinates
            world = (data_frame @ np.c_[local, np.ones(len(local))].T).T[:, :3]
            truth_pos.append((flip[:3, :3].T @ world.T).T)
            for n in face.order:
                if n in deltas:
                    truth_tgt[n].append((flip[:3, :3].T @ (data_frame[:3, :3] @ deltas[n].T)).T)
                else:
                    truth_tgt[n].append(np.zeros((len(local), 3)))
            counts.append(len(local))
            idx_type = np.uint16 if len(local) < 65535 else np.uint32
            attrs = {"POSITION": pos_acc}
            if not quant and fmt == "vrm0" and mesh == "Face":
                attrs["NORMAL"] = nrm_acc
            if skinned and mesh == "Face":
                attrs["JOINTS_0"] = doc.accessor(np.tile(np.array([[0, 1, 0, 0]], np.uint8), (len(local), 1)))
                # as avatars are skinned: the head whole to Head, the neck easing to Neck toward its base
                yv = face.neutral[p.ict_ids, 1]
                y0, y1 = face.neutral[:, 1].min(), face.neutral[:, 1].max()
                w_head = _smoothstep(((yv - y0) / (y1 - y0) - 0.05) / 0.25).astype(np.float32)
                attrs["WEIGHTS_0"] = doc.accessor(np.c_[w_head, 1.0 - w_head, np.zeros((len(local), 2))]
                                                  .astype(np.float32))
            prims.append((attrs, doc.accessor(p.triangles.ravel().astype(idx_type), target=ELEMENT_ARRAY_BUFFER),
                          p.material, [{"POSITION": a} for a in tgt_acc]))
        mesh_index[mesh] = _add_mesh(doc, mesh, prims, [names[n] for n in order], extras=fmt != "vrm0")
    if skinned:  # the face follows Head, its neck Neck; each inverse bind matrix takes the data frame to the joint's
        from pygltflib import Skin

        joints = [head, neck]
        ibm = np.stack([np.linalg.inv(nodes.world(j)) @ face_frame[0] for j in joints])
        doc.g.skins.append(Skin(name="face", joints=joints, skeleton=arm,
                                inverseBindMatrices=doc.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16)
                                                                 .astype(np.float32), target=None)))
    _write_nodes(doc, nodes, {face_node: mesh_index["Face"], eye_nodes["L"][1]: mesh_index["Eye_L"],
                              eye_nodes["R"][1]: mesh_index["Eye_R"], teeth_node: mesh_index["Teeth"]},
                 skin={face_node: 0} if skinned else {})
    from pygltflib import Scene

    doc.g.scenes = [Scene(name="avatar", nodes=([face_root] if skinned else []) + [arm])]
    doc.g.scene = 0
    bones = {"hips": hips, "spine": spine, "neck": neck, "head": head, "leftEye": eye_nodes["L"][0],
             "rightEye": eye_nodes["R"][0]}
    if fmt == "vrm0":
        doc.g.extensionsUsed = ["VRM"]
        doc.g.extensions = {"VRM": _vrm0(face, names, mesh_index, mesh_targets, bones)}
    elif fmt == "vrm1":
        doc.g.extensionsUsed = ["VRMC_vrm"]
        doc.g.extensions = {"VRMC_vrm": _vrm1(face, names, {"Face": face_node, "Teeth": teeth_node}, mesh_targets,
                                              bones)}
    doc.save(path, binary=fmt != "gltf")
    neutral = np.concatenate(truth_pos)
    first = np.cumsum([0] + counts)
    rig_of_ict = {}
    for k, p in enumerate(face.pieces):
        for v, r in zip(p.ict_ids.tolist(), range(first[k], first[k] + len(p.ict_ids)), strict=True):
            rig_of_ict.setdefault(v, r)  # a seam vertex: its first copy
    fp_vertex = {pid: rig_of_ict[v] for pid, v in face.fp_ict.items()}
    return TestAvatar(
        path=path, fmt=fmt, seed=seed, neutral=neutral,
        targets={n: np.concatenate(v) for n, v in truth_tgt.items()}, file_names=names, prim_counts=counts,
        n_face_prims=len(FACE_PRIMS), fp={pid: neutral[v] for pid, v in fp_vertex.items()}, fp_vertex=fp_vertex,
        eye_centres={s: _rig_coords(c) for s, c in face.eye_centres.items()}, head=_rig_coords(face.pivot),
        to_file=flip, nodes={k: v for k, v in bones.items()} | {"Face": face_node, "Teeth": teeth_node})


def _vrm_meta() -> dict:
    return {"title": "fapstream held-out test avatar", "author": "fapstream tests (from ICT-FaceKit, MIT)",
            "licenseName": "Other", "otherLicenseUrl": "https://github.com/ICT-VGL/ICT-FaceKit"}


def _vrm0(face: Face, names, mesh_index, mesh_targets, bones) -> dict:
    """VRM 0.x: Perfect Sync clips (one per ARKit shape, binding the face's and the teeth's target) and the
    presets A (jawOpen alone: a second name for it) and Blink (two targets: a combination, no name)."""
    def binds(n):
        out = [{"mesh": mesh_index["Face"], "index": mesh_targets["Face"].index(n), "weight": 100}]
        if n in mesh_targets["Teeth"]:
            out.append({"mesh": mesh_index["Teeth"], "index": mesh_targets["Teeth"].index(n), "weight": 100})
        return out

    groups = [{"name": names[n], "presetName": "unknown", "binds": binds(n), "materialValues": [], "isBinary": False}
              for n in face.order]
    groups += [{"name": "A", "presetName": "a", "binds": binds("jawOpen"), "materialValues": [], "isBinary": False},
               {"name": "Blink", "presetName": "blink", "binds": binds("eyeBlinkLeft") + binds("eyeBlinkRight"),
                "materialValues": [], "isBinary": False}]
    return {"exporterVersion": "fapstream tests", "specVersion": "0.0", "meta": _vrm_meta(),
            "humanoid": {"humanBones": [{"bone": b, "node": k, "useDefaultValues": True} for b, k in bones.items()]},
            "blendShapeMaster": {"blendShapeGroups": groups}}


def _vrm1(face: Face, names, node_of, mesh_targets, bones) -> dict:
    """VRM 1.0: the 52 as custom expressions (Apple's names), presets aa (jawOpen) and blink (both lids)."""
    def binds(n):
        out = [{"node": node_of["Face"], "index": mesh_targets["Face"].index(n), "weight": 1.0}]
        if n in mesh_targets["Teeth"]:
            out.append({"node": node_of["Teeth"], "index": mesh_targets["Teeth"].index(n), "weight": 1.0})
        return out

    return {"specVersion": "1.0",
            "meta": {"name": "fapstream held-out test avatar", "version": "1", "authors": ["fapstream tests"],
                     "licenseUrl": "https://vrm.dev/licenses/1.0/", "avatarPermission": "onlyAuthor",
                     "commercialUsage": "personalNonProfit"},
            "humanoid": {"humanBones": {b: {"node": k} for b, k in bones.items()}},
            "expressions": {"preset": {"aa": {"morphTargetBinds": binds("jawOpen")},
                                       "blink": {"morphTargetBinds": binds("eyeBlinkLeft") + binds("eyeBlinkRight")}},
                            "custom": {names[n]: {"morphTargetBinds": binds(n)} for n in face.order}}}


def write_cube(path: Path, with_targets: bool = True) -> Path:
    """A unit cube at standing height, with two named targets that move nothing face-like (or none)."""
    from pygltflib import Node, Scene

    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (1.5, 1.7) for z in (-0.1, 0.1)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], np.uint16)
    doc = Doc()
    targets = []
    if with_targets:
        grow = (corners - corners.mean(0)) * 0.2
        lift = np.zeros_like(corners)
        lift[corners[:, 1] > 1.6] = (0, 0.05, 0)
        targets = [{"POSITION": doc.accessor(d.astype(np.float32), bounds=True)} for d in (grow, lift)]
    prims = [({"POSITION": doc.accessor(corners, bounds=True)},
              doc.accessor(tris.ravel(), target=ELEMENT_ARRAY_BUFFER), "Box", targets)]
    _add_mesh(doc, "Cube", prims, ["grow", "lift"] if with_targets else [], extras=True)
    doc.g.nodes = [Node(name="Cube", mesh=0)]
    doc.g.scenes = [Scene(nodes=[0])]
    doc.g.scene = 0
    doc.save(Path(path), binary=Path(path).suffix != ".gltf")
    return Path(path)


def _add_mesh(doc: Doc, name: str, prims, target_names: list[str], extras: bool) -> int:
    from pygltflib import Attributes, Material, Mesh, Primitive

    out = []
    for attrs, indices, material, targets in prims:
        doc.g.materials.append(Material(name=material))
        out.append(Primitive(attributes=Attributes(**attrs), indices=indices, material=len(doc.g.materials) - 1,
                             targets=targets or None, mode=4))
    mesh = Mesh(name=name, primitives=out, weights=[0.0] * len(target_names) if target_names else None,
                extras={"targetNames": target_names} if extras and target_names else {})
    doc.g.meshes.append(mesh)
    return len(doc.g.meshes) - 1


def _write_nodes(doc: Doc, nodes: Nodes, meshes: dict[int, int], skin: dict[int, int]) -> None:
    from pygltflib import Node

    for k, name in enumerate(nodes.names):
        node = Node(name=name, mesh=meshes.get(k), skin=skin.get(k),
                    children=[c for c, p in enumerate(nodes.parent) if p == k])
        if nodes.trs[k] is None:
            node.matrix = [float(v) for v in nodes.local[k].T.ravel()]
        else:
            t, q, s = nodes.trs[k]
            node.translation, node.rotation, node.scale = t, q, s
        doc.g.nodes.append(node)
