"""Smooth vertex normals for a fixed topology, recomputed every frame from the vertex positions.

The topology never changes during a clip, so the vertex-face incidence is a sparse matrix built once;
each frame costs one cross product per triangle and one sparse product, in float32.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ConfigError

WEIGHTINGS = ("area", "angle")


class VertexNormals:
    """Unit vertex normals of a (T, 3) triangle topology, area- or angle-weighted, oriented by the winding.

    A triangle's normal follows its counter-clockwise winding (right-hand rule), so a mesh whose triangles
    are wound consistently gets consistently oriented normals. ``rows`` (R,) picks (and may repeat) the
    vertices whose normals are returned, in that order: the renderer lays its parts out that way.
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, weighting: str = "area", rows: np.ndarray | None = None):
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ConfigError(f"faces must be (T, 3), got {faces.shape}")
        if weighting not in WEIGHTINGS:
            raise ConfigError(f"normals weighting {weighting!r}: choose one of {', '.join(WEIGHTINGS)}")
        if faces.size and (faces.min() < 0 or faces.max() >= n_vertices):
            raise ConfigError(f"face indices must be in 0..{n_vertices - 1}")
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)  # (T, 3)
        self._corner_major = np.ascontiguousarray(self.faces.T).ravel()  # (3T,): all first corners, then ...
        self.n_vertices = int(n_vertices)
        self.weighting = weighting
        self.rows = np.arange(n_vertices) if rows is None else np.asarray(rows, dtype=np.int64)  # (R,)
        T = len(self.faces)
        # incidence of every corner: vertex faces[t, k] touches triangle t (corner index 3t + k)
        corner_vertex = self.faces.ravel()  # (3T,)
        corner_face = np.repeat(np.arange(T), 3)  # (3T,)
        if weighting == "area":
            # vertex x triangle, duplicate corners (degenerate triangles) add up
            m = sp.csr_matrix((np.ones(3 * T, np.float32), (corner_vertex, corner_face)), shape=(n_vertices, T))
        else:
            # vertex x corner, so per-frame corner angles can be dropped into .data in a fixed order
            m = sp.csr_matrix((np.ones(3 * T, np.float32), (corner_vertex, np.arange(3 * T))),
                              shape=(n_vertices, 3 * T))
        m = m[self.rows].tocsr()
        m.sort_indices()
        self._m = m  # (R, T) or (R, 3T) float32
        if weighting == "angle":
            self._data_corner = m.indices.copy()  # which corner each stored entry belongs to
            self._corner_face = corner_face

    def __call__(self, positions: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(R, 3) float32 unit normals for (V, 3) positions (into ``out`` if given); area-less vertices get +z."""
        p = np.asarray(positions, dtype=np.float32)
        if p.shape != (self.n_vertices, 3):
            raise ConfigError(f"positions must be ({self.n_vertices}, 3), got {p.shape}")
        # np.take is several times faster than fancy indexing for row gathers; corner-major order keeps each
        # corner's (T, 3) block contiguous, which makes the edge subtractions cheap too
        corners = np.take(p, self._corner_major, axis=0).reshape(3, -1, 3)  # (corner, T, xyz)
        e1 = corners[1] - corners[0]
        e2 = corners[2] - corners[0]
        # cross product per component: (3, T), each row contiguous for the sparse products below
        fn = np.empty((3, len(e1)), np.float32)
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
            out = np.empty((len(length), 3), np.float32)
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
        angle = np.arctan2(sin, cos).astype(np.float32).ravel()  # (3T,)
        fl = np.sqrt(fn[0] * fn[0] + fn[1] * fn[1] + fn[2] * fn[2])
        unit = fn / np.where(fl > 0, fl, 1.0)  # (3, T)
        m = self._m.copy()
        m.data = angle[self._data_corner]
        return [m @ np.ascontiguousarray(unit[k][self._corner_face]) for k in range(3)]
