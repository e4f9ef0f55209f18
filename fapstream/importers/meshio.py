"""Mesh reading and writing for rigs: OBJ (own reader, keeps the ``v``-line vertex order) and PLY.

Why an own OBJ reader: general loaders split vertices at UV seams (trimesh gives 28,911 vertices for
ICT-FaceKit's 26,719), which breaks every vertex id a landmark list, an FP map or a blendshape shares.
Here a vertex is a ``v`` line, a face corner ``a/b/c`` contributes only ``a``, polygons are
triangulated as fans, and everything else (``vt``, ``vn``, ``g``, ``o``, ``s``, ``l``, ``mtllib``) is ignored
except ``usemtl``, which names the material of the faces that follow.

Parsing is numpy-based (one regex pass and one ``np.fromstring`` per block), so a 2.5 MB OBJ reads in
a few tens of milliseconds; line-by-line parsing happens only to locate an error for its message.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BankError

MESH_SUFFIXES = (".obj", ".ply")

_V_RE = re.compile(rb"^v[ \t]+([^\r\n]*)", re.M)
_F_RE = re.compile(rb"^f[ \t]+([^\r\n]*)", re.M)
_MTL_RE = re.compile(rb"^usemtl[ \t]+([^\r\n]*)", re.M)
_REF_RE = re.compile(rb"/[^\s]*")  # the vt/vn part of a corner "a/b/c", "a//c"


@dataclass
class MeshData:
    """A mesh as read from a file; V vertices, T triangles, P source polygons."""

    path: str
    vertices: np.ndarray  # (V, 3) float64, in file order
    faces: np.ndarray  # (T, 3) int32, 0-based vertex indices (fan-triangulated polygons)
    face_poly: np.ndarray  # (T,) int32: index of the source polygon (0..P-1) each triangle came from
    face_material: np.ndarray  # (T,) int16: index into ``materials`` (0 = none given)
    materials: tuple[str, ...] = ("",)
    meta: dict = field(default_factory=dict)

    @property
    def n_polygons(self) -> int:
        """Number P of source polygons."""
        return int(self.face_poly[-1]) + 1 if self.face_poly.size else 0


def _numbers(text: bytes) -> np.ndarray:
    """Whitespace-separated numbers of ``text``; stops at the first non-number (callers check the count)."""
    with warnings.catch_warnings():
        # numpy warns (or, in later versions, raises) when the text does not parse to its end
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            return np.zeros(0)


def _line_of(data: bytes, pos: int) -> int:
    """1-based line number of byte offset ``pos``."""
    return data.count(b"\n", 0, pos) + 1


def _snippet(line: bytes, n: int = 60) -> str:
    text = line.decode("utf-8", "replace").strip()
    return text if len(text) <= n else text[:n] + "..."


def _read_bytes(path: str | os.PathLike) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as e:
        raise BankError(f"{os.fspath(path)}: cannot read mesh file ({e.strerror or e})") from None


def _vertices_slow(data: bytes, where: str) -> np.ndarray:
    """Line-by-line vertex parse: only run when the fast path found something odd, to name the line."""
    rows = []
    for m in _V_RE.finditer(data):
        toks = m.group(1).split(b"#", 1)[0].split()
        try:
            xyz = [float(t) for t in toks[:3]]
        except ValueError:
            xyz = None
        if xyz is None or len(toks) < 3:
            line = _line_of(data, m.start())
            raise BankError(f"{where}:{line}: malformed vertex line {_snippet(m.group(0))!r} "
                            "(expected 'v x y z' with three numbers)")
        if not np.isfinite(xyz).all():
            line = _line_of(data, m.start())
            raise BankError(f"{where}:{line}: vertex has a non-finite coordinate: {_snippet(m.group(0))!r}")
        rows.append(xyz)
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def _tokens_per_line(block: bytes, n_lines: int) -> np.ndarray:
    """(n_lines,) number of whitespace-separated tokens on each line of ``block``.

    The total count alone would let a 2-number line and a 4-number line pass as two vertices.
    """
    buf = np.frombuffer(block, np.uint8)
    space = buf <= 32  # blanks, tabs, CR and the joining newlines
    starts = ~space
    starts[1:] &= space[:-1]
    return np.bincount(np.cumsum(buf == 10)[starts], minlength=n_lines)


def parse_obj_vertices(data: bytes, where: str = "<obj>") -> np.ndarray:
    """(V, 3) float64 positions of the ``v`` lines of OBJ text ``data``, in file order."""
    lines = _V_RE.findall(data)
    if not lines:
        return np.zeros((0, 3))
    block = b"\n".join(lines)
    if not (_tokens_per_line(block, len(lines)) == 3).all():
        # optional w / vertex colours, trailing comments or a malformed line: find out line by line
        return _vertices_slow(data, where)
    flat = _numbers(block)
    if flat.size != 3 * len(lines):
        return _vertices_slow(data, where)
    v = flat.reshape(-1, 3)
    if not np.isfinite(v).all():
        return _vertices_slow(data, where)
    return v


def _faces_slow_check(data: bytes, where: str) -> None:
    """Raise a BankError naming the first malformed ``f`` line (the fast parse failed)."""
    for m in _F_RE.finditer(data):
        toks = _REF_RE.sub(b"", m.group(1).split(b"#", 1)[0]).split()
        try:
            [int(t) for t in toks]
        except ValueError:
            toks = None
        if toks is None or len(toks) < 3:
            line = _line_of(data, m.start())
            raise BankError(f"{where}:{line}: malformed face line {_snippet(m.group(0))!r} "
                            "(expected 'f a b c ...' with at least three vertex indices)")
    raise BankError(f"{where}: could not parse the face lines")  # pragma: no cover - fast path disagreed


def parse_obj_faces(data: bytes, n_vertices: int, where: str = "<obj>") -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate the ``f`` lines of OBJ text: ``(faces (T, 3) int32, face_poly (T,) int32)``.

    Negative (relative) indices are resolved against the vertices defined before the face line, as the
    OBJ format says.
    """
    faces, face_poly, _ = _parse_faces(data, n_vertices, where)
    return faces, face_poly


def _parse_faces(data: bytes, n_vertices: int, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``parse_obj_faces`` plus the (P,) byte offsets of the face lines (for the materials)."""
    matches = list(_F_RE.finditer(data))
    if not matches:
        return np.zeros((0, 3), np.int32), np.zeros(0, np.int32), np.zeros(0, np.int64)
    bodies = [_REF_RE.sub(b"", m.group(1).split(b"#", 1)[0]) for m in matches]
    counts = np.fromiter((len(b.split()) for b in bodies), dtype=np.int64, count=len(bodies))
    flat = _numbers(b"\n".join(bodies))
    if flat.size != counts.sum() or (counts < 3).any() or not np.all(flat == np.round(flat)):
        _faces_slow_check(data, where)
    idx = flat.astype(np.int64)
    poly_of_corner = np.repeat(np.arange(len(counts)), counts)
    fpos = np.array([m.start() for m in matches], dtype=np.int64)
    if (idx < 0).any():
        # relative index: -1 is the last vertex defined before this face line
        vpos = np.array([m.start() for m in _V_RE.finditer(data)], dtype=np.int64)
        nv_before = np.searchsorted(vpos, fpos)[poly_of_corner]
        idx = np.where(idx < 0, nv_before + idx, idx - 1)
        bad_rel = (idx < 0) & (flat < 0)
    else:
        idx = idx - 1
        bad_rel = np.zeros(idx.shape, bool)
    bad = (idx < 0) | (idx >= n_vertices) | (flat == 0) | bad_rel
    if bad.any():
        k = int(np.argmax(bad))
        m = matches[poly_of_corner[k]]
        raise BankError(f"{where}:{_line_of(data, m.start())}: face refers to vertex {int(flat[k])}, "
                        f"outside 1..{n_vertices} (the file has {n_vertices} vertices): {_snippet(m.group(0))!r}")
    # fan: polygon with n corners -> triangles (0, i, i+1) for i = 1..n-2
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    face_poly = np.repeat(np.arange(len(counts)), ntri)
    local = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    s = starts[face_poly]
    faces = np.stack([idx[s], idx[s + local + 1], idx[s + local + 2]], axis=1).astype(np.int32)
    return faces, face_poly.astype(np.int32), fpos


def _materials(data: bytes, face_poly: np.ndarray, fpos: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """(T,) material index of each triangle from the last ``usemtl`` line before its polygon's line."""
    mtl = list(_MTL_RE.finditer(data))
    if not mtl:
        return np.zeros(face_poly.shape, np.int16), ("",)
    names = [""]
    code = []
    for m in mtl:
        name = m.group(1).decode("utf-8", "replace").strip()
        if name not in names:
            names.append(name)
        code.append(names.index(name))
    which = np.searchsorted(np.array([m.start() for m in mtl]), fpos) - 1  # -1: no usemtl yet
    poly_mat = np.where(which >= 0, np.array(code)[np.maximum(which, 0)], 0)
    return poly_mat[face_poly].astype(np.int16), tuple(names)


def read_obj(path: str | os.PathLike, data: bytes | None = None, with_faces: bool = True) -> MeshData:
    """Read an OBJ keeping the ``v``-line order; ``data`` gives the bytes (e.g. an archive member) instead."""
    where = os.fspath(path)
    if data is None:
        data = _read_bytes(path)
    v = parse_obj_vertices(data, where)
    if len(v) == 0:
        raise BankError(f"{where}: no vertices ('v' lines) found; is this an OBJ mesh?")
    if with_faces:
        faces, face_poly, fpos = _parse_faces(data, len(v), where)
        mat, names = _materials(data, face_poly, fpos)
    else:
        faces, face_poly, mat, names = np.zeros((0, 3), np.int32), np.zeros(0, np.int32), np.zeros(0, np.int16), ("",)
    return MeshData(where, v, faces, face_poly, mat, names)


def read_ply(path: str | os.PathLike) -> MeshData:
    """Read a PLY mesh (via trimesh, ``process=False`` so the vertex order and count stay as stored)."""
    import trimesh  # imported here: only PLY needs it, and it is slow to import

    where = os.fspath(path)
    if not os.path.isfile(where):
        raise BankError(f"{where}: mesh file does not exist")
    try:
        m = trimesh.load(where, file_type="ply", process=False, force="mesh")
    except Exception as e:  # trimesh raises many kinds on a bad file
        raise BankError(f"{where}: cannot read PLY mesh ({type(e).__name__}: {e})") from None
    v = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise BankError(f"{where}: PLY file has no vertices")
    if not np.isfinite(v).all():
        bad = int(np.argmax(~np.isfinite(v).all(axis=1)))
        raise BankError(f"{where}: vertex {bad} has a non-finite coordinate {v[bad].tolist()}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise BankError(f"{where}: face indices outside 0..{len(v) - 1}")
    f = f.reshape(-1, 3).astype(np.int32)
    return MeshData(where, v, f, np.arange(len(f), dtype=np.int32), np.zeros(len(f), np.int16))


def read_mesh(path: str | os.PathLike, with_faces: bool = True) -> MeshData:
    """Read an OBJ or PLY mesh, chosen by the file's suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return read_obj(path, with_faces=with_faces)
    if suffix == ".ply":
        return read_ply(path)
    raise BankError(f"{os.fspath(path)}: unsupported mesh format {suffix!r} (expected .obj or .ply)")


def write_obj(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray | None = None,
              header: str | None = None) -> None:
    """Write ``vertices`` (V, 3) and triangles ``faces`` (T, 3, 0-based) as a plain OBJ."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    parts = []
    if header:
        parts.append("".join(f"# {line}\n" for line in header.splitlines()))
    # repr is the shortest text that reads back as the same float64: exact round trips, ICT's values unchanged
    parts.append("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in v.tolist()))
    if faces is not None and len(faces):
        f = np.asarray(faces, dtype=np.int64) + 1
        parts.append("".join(f"f {a} {b} {c}\n" for a, b, c in f.tolist()))
    with open(path, "w", encoding="ascii") as fh:
        fh.write("".join(parts))
