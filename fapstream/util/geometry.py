"""Mesh geometry several layers need: smooth vertex normals (:class:`VertexNormals`, :func:`vertex_normals`), the
even-odd point-in-polygon test (:func:`points_in_polygon`), the vertices' neighbours (:func:`vertex_adjacency`) and
each vertex's part (:func:`vertex_parts`).

They live below the layers because the built-in head (normals for its muscle model, outlines for its skin),
the importers (the lip outline) and the renderer (normals every frame) all use them, and none of those may
import another.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ConfigError

WEIGHTINGS = ("area", "angle")


class VertexNormals:
    """Unit vertex normals of a (T, 3) triangle topology, area- or angle-weighted, oriented by the winding.

    The topology is fixed, so the vertex-face incidence is a sparse matrix built once; each call costs one
    cross product per triangle and a sparse product. A triangle's normal follows its counter-clockwise
    winding (right-hand rule), so consistently wound triangles give consistently oriented normals. ``rows``
    (R,) picks (and may repeat) the vertices whose normals are returned, in that order: the renderer lays
    its parts out that way. ``dtype``: float32 for the renderer, float64 where the normals feed geometry.
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, weighting: str = "area", rows: np.ndarray | None = None,
                 dtype=np.float32):
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ConfigError(f"faces must be (T, 3), got {faces.shape}")
        if weighting not in WEIGHTINGS:
            raise ConfigError(f"normals weighting {weighting!r}: choose one of {', '.join(WEIGHTINGS)}")
        if faces.size and (faces.min() < 0 or faces.max() >= n_vertices):
            raise ConfigError(f"face indices must be in 0..{n_vertices - 1}")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ConfigError(f"normals dtype {self.dtype}: expected float32 or float64")
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)  # (T, 3)
        self._corner_major = np.ascontiguousarray(self.faces.T).ravel()  # (3T,): all first corners, then ...
        self.n_vertices = int(n_vertices)
        self.weighting = weighting
        self.rows = np.arange(n_vertices) if rows is None else np.asarray(rows, dtype=np.int64)  # (R,)
        T = len(self.faces)
        # incidence of every corner: vertex faces[t, k] touches triangle t (corner index 3t + k)
        corner_vertex = self.faces.ravel()  # (3T,)
        corner_face = np.repeat(np.arange(T), 3)  # (3T,)
        ones = np.ones(3 * T, self.dtype)
        if weighting == "area":
            # vertex x triangle, duplicate corners (degenerate triangles) add up
            m = sp.csr_matrix((ones, (corner_vertex, corner_face)), shape=(n_vertices, T))
        else:
            # vertex x corner, so per-frame corner angles can be dropped into .data in a fixed order
            m = sp.csr_matrix((ones, (corner_vertex, np.arange(3 * T))), shape=(n_vertices, 3 * T))
        m = m[self.rows].tocsr()
        m.sort_indices()
        self._m = m  # (R, T) or (R, 3T)
        if weighting == "angle":
            self._data_corner = m.indices.copy()  # which corner each stored entry belongs to
            self._corner_face = corner_face

    def __call__(self, positions: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(R, 3) unit normals for (V, 3) positions (into ``out`` if given); area-less vertices get +z."""
        p = np.asarray(positions, dtype=self.dtype)
        if p.shape != (self.n_vertices, 3):
            raise ConfigError(f"positions must be ({self.n_vertices}, 3), got {p.shape}")
        # np.take is several times faster than fancy indexing for row gathers; corner-major order keeps each
        # corner's (T, 3) block contiguous, which makes the edge subtractions cheap too
        corners = np.take(p, self._corner_major, axis=0).reshape(3, -1, 3)  # (corner, T, xyz)
        e1 = corners[1] - corners[0]
        e2 = corners[2] - corners[0]
        # cross product per component: (3, T), each row contiguous for the sparse products below
        fn = np.empty((3, len(e1)), self.dtype)
        np.subtract(e1[:, 1] * e2[:, 2], e1[:, 2] * e2[:, 1], out=fn[0])
        np.subtract(e1[:, 2] * e2[:, 0], e1[:, 0] * e2[:, 2], out=fn[1])
        np.subtract(e1[:, 0] * e2[:, 1], e1[:, 1] * e2[:, 0], out=fn[2])  # length: twice the triangle's area
        if self.weighting == "area":
            m = self._m
            n = [m @ fn[k] for k in range(3)]  # three sparse mat-vecs beat one mat-mat with (T, 3)
        else:
            n = self._angle_weighted(corners, fn)
        length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        bad = length < 1e-30
        if bad.any():
            length[bad] = 1.0
            n[2] = n[2].copy()
            n[2][bad] = 1.0
        if out is None:
            out = np.empty((len(length), 3), self.dtype)
        inv = 1.0 / length
        for k in range(3):
            np.multiply(n[k], inv, out=out[:, k])
        return out

    def _angle_weighted(self, corners: np.ndarray, fn: np.ndarray) -> list[np.ndarray]:
        corners = corners.transpose(1, 0, 2)  # (T, corner, xyz)
        a = np.roll(corners, -1, axis=1) - corners  # edge to the next corner
        b = np.roll(corners, 1, axis=1) - corners  # edge to the previous corner
        cos = np.einsum("tki,tki->tk", a, b)
        sin = np.linalg.norm(np.cross(a, b), axis=2)
        angle = np.arctan2(sin, cos).astype(self.dtype).ravel()  # (3T,)
        fl = np.sqrt(fn[0] * fn[0] + fn[1] * fn[1] + fn[2] * fn[2])
        unit = fn / np.where(fl > 0, fl, 1.0)  # (3, T)
        m = self._m.copy()
        m.data = angle[self._data_corner]
        return [m @ np.ascontiguousarray(unit[k][self._corner_face]) for k in range(3)]


def vertex_normals(positions: np.ndarray, faces: np.ndarray, weighting: str = "area") -> np.ndarray:
    """(V, 3) unit vertex normals of one mesh, float64 unless ``positions`` are float32 (see :class:`VertexNormals`)."""
    p = np.asarray(positions)
    dtype = np.float32 if p.dtype == np.float32 else np.float64
    return VertexNormals(faces, len(p), weighting, dtype=dtype)(p)


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The (V, V) 0/1 matrix of vertices joined by a triangle edge (each edge once, both ways) and (V,) each
    vertex's number of neighbours: ``(A @ values) / degree`` is the mean over a vertex's neighbours."""
    f = np.asarray(faces, np.int64)
    a = np.concatenate([f[:, [0, 1, 2]].ravel(), f[:, [1, 2, 0]].ravel()])
    b = np.concatenate([f[:, [1, 2, 0]].ravel(), f[:, [0, 1, 2]].ravel()])
    adj = sp.csr_matrix((np.ones(len(a)), (a, b)), shape=(n_vertices, n_vertices))
    adj.data[:] = 1.0  # an edge two triangles share counts once
    return adj, np.asarray(adj.sum(axis=1)).ravel()


def vertex_parts(faces: np.ndarray, face_part: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) int16: the part of each vertex, from the first triangle using it (-1 where no triangle does)."""
    out = np.full(n_vertices, -1, np.int16)
    out[np.asarray(faces)[::-1].ravel()] = np.repeat(np.asarray(face_part)[::-1], 3)
    return out


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(N,) bool: which points (N, 2) lie inside the closed polygon (M, 2), by the even-odd rule.

    A ray from each point toward +x crosses the polygon's edges an odd number of times when the point is
    inside; points exactly on an edge may fall either way. Costs N x M work and memory.
    """
    q, poly = np.asarray(points), np.asarray(polygon)
    x, y = q[:, 0:1], q[:, 1:2]
    x1, y1 = poly[:, 0][None], poly[:, 1][None]
    x2, y2 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    spans = (y1 > y) != (y2 > y)  # the edge straddles the ray's height (a horizontal edge never does)
    x_cross = x1 + (y - y1) * (x2 - x1) / np.where(y2 == y1, 1.0, y2 - y1)
    return np.count_nonzero(spans & (x < x_cross), axis=1) % 2 == 1
