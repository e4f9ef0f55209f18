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
        """(R, 3) float32 unit normals for (V, 3) positions; vertices with no area get (0, 0, 1)."""
        p = np.asarray(positions, dtype=np.float32)
        if p.shape != (self.n_vertices, 3):
            raise ConfigError(f"positions must be ({self.n_vertices}, 3), got {p.shape}")
        f = self.faces
        p0 = p[f[:, 0]]
        e1 = p[f[:, 1]] - p0
        e2 = p[f[:, 2]] - p0
        fn = np.cross(e1, e2)  # (T, 3): length is twice the triangle's area
        if self.weighting == "area":
            n = self._m @ fn
        else:
            n = self._angle_weighted(p, fn)
        length = np.sqrt(np.einsum("ij,ij->i", n, n))
        bad = length < 1e-30
        if bad.any():
            n[bad] = (0.0, 0.0, 1.0)
            length[bad] = 1.0
        if out is None:
            return (n / length[:, None]).astype(np.float32, copy=False)
        np.divide(n, length[:, None], out=out)
        return out

    def _angle_weighted(self, p: np.ndarray, fn: np.ndarray) -> np.ndarray:
        f = self.faces
        corners = p[f]  # (T, 3, 3)
        a = np.roll(corners, -1, axis=1) - corners  # edge to the next corner
        b = np.roll(corners, 1, axis=1) - corners  # edge to the previous corner
        cos = np.einsum("tki,tki->tk", a, b)
        sin = np.linalg.norm(np.cross(a, b), axis=2)
        angle = np.arctan2(sin, cos).astype(np.float32).ravel()  # (3T,)
        fl = np.linalg.norm(fn, axis=1)
        unit = fn / np.where(fl > 0, fl, 1.0)[:, None]
        m = self._m.copy()
        m.data = angle[self._data_corner]
        return m @ unit[self._corner_face]
