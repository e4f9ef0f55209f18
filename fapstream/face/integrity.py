"""Does a posed face hold together? Geometric checks of one frame's mesh against its bank's neutral.

:class:`Integrity` is built once per bank and measures a (V, 3) posed mesh (the blend, any residual field,
eye rotations; no head rotation) in the bank's units:

- ``triangles_flipped``: triangles turned over against their neighbourhood: the normal more than 90 degrees
  from the neutral normal turned by the best rotation (Kabsch) of the triangle's ring of neighbours, so a lid
  or the jaw turning as a whole is no flip and a fold is. Slivers (under a tenth of the median triangle) and
  triangles squeezed to under a quarter of their area (closed lids meeting) show no side and are not counted;
- ``stretch``: the largest factor an edge grew or shrank by, edges under the median length counted as the
  median (an exploding or collapsing triangle);
- ``brow_offset``: how far the brows left the skin around them: for each brow vertex inside the brow's
  outline, its mean height over the planes of the nearest skin triangles along the outline (the skin's own
  normals), minus the same in the neutral; the largest magnitude (lift-off or sinking);
- ``lid_intrusion``: how deep any vertex that is not the eyeball came inside the eyeball's sphere (the lids,
  lashes and their lining must slide over it);
- ``lip_crossing``: how far the inner upper lip's midpoint (FP 2.2) went below the inner lower lip's (FP 2.3);
- ``teeth_through``: how far a tooth vertex near the lips went through the lips' inner surface (to the
  tissue side of the lip vertex nearest it, along that vertex's normal).

A check whose parts the bank does not have (no ``brows`` part, no eyes, no teeth) reports 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..util.geometry import vertex_normals, vertex_parts

BROW_PLANES = 4  # a brow vertex is measured against this many skin triangles along the brow's outline
SLIVER = 0.1  # triangles smaller than this share of the median triangle are slivers
COLLAPSED = 0.25  # a triangle keeping less than this share of its neutral area has collapsed, not turned over
TEETH_NEAR = 0.4  # tooth vertices this close to a lip vertex are checked against it (same scale)


@dataclass(frozen=True)
class Report:
    """One frame's measures (bank units, except the count and the factor)."""

    triangles_flipped: int
    stretch: float
    brow_offset: float
    lid_intrusion: float
    lip_crossing: float
    teeth_through: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Integrity:
    """The checks of one bank (see the module docstring); call it with posed (V, 3) positions."""

    def __init__(self, bank):
        self.bank = bank
        N0 = np.asarray(bank.neutral, np.float64)
        self.neutral = N0
        self.faces = np.asarray(bank.faces, np.int64)
        scale = bank.fapu.as_dict()["ES0"] / 6.3  # the head's ES0 is 6.3 cm: its sizes are in cm
        names = tuple(bank.part_names)
        vp = vertex_parts(bank.faces, bank.face_part, bank.V) if bank.face_part is not None \
            else np.full(bank.V, -1, np.int16)
        part = {n: np.flatnonzero(vp == names.index(n)) if n in names else np.zeros(0, np.int64) for n in names}

        self._n0 = self._tri_normals(N0)
        f = self.faces
        area = 0.5 * np.linalg.norm(np.cross(N0[f[:, 1]] - N0[f[:, 0]], N0[f[:, 2]] - N0[f[:, 0]]), axis=1)
        # slivers (seams where two rings meet, e.g. the lip corners) cover no pixel at any distance: not counted
        self._counted = area >= SLIVER * np.median(area)
        self._area0 = area
        self._ring_of_tri, self._neighbours = self._triangle_rings()
        q = N0[self._ring_of_tri]
        self._q0 = q - q.mean(axis=1, keepdims=True)  # (T, 6, 3) each triangle's ring about its centre
        e = self._edges()
        self._edge_pairs = e
        len0 = np.linalg.norm(N0[e[:, 0]] - N0[e[:, 1]], axis=1)
        # edges shorter than the median count as the median: a seam's sliver growing 50x is no explosion
        self._floor = float(np.median(len0))
        self._len0 = np.maximum(len0, self._floor)

        # brows: every brow vertex against the planes of the skin triangles along the brow's outline
        self._brow = np.zeros(0, np.int64)
        fpart = np.asarray(bank.face_part) if bank.face_part is not None else None
        if fpart is not None and "brows" in names and "skin" in names:
            is_brow = fpart == names.index("brows")
            brow = np.unique(self.faces[is_brow])
            on_outline = np.isin(self.faces, brow).any(axis=1) & (fpart == names.index("skin"))
            border = np.flatnonzero(on_outline)
            brow = np.setdiff1d(brow, self.faces[border])  # the outline's own vertices are the skin's
            cen = N0[self.faces[border]].mean(axis=1)
            _, k = cKDTree(cen).query(N0[brow], k=min(BROW_PLANES, len(border)))
            self._brow = brow
            self._brow_tris = border[np.asarray(k).reshape(len(brow), -1)]  # (B, k) skin triangles
            self._brow_base = self._brow_heights(N0)
        # eyes: everything but the eyeballs must stay outside their spheres (an eyeball turns about its centre)
        self._eyes = {}
        others = np.ones(bank.V, bool)
        for v in (bank.eye_vertices or {}).values():
            others[np.asarray(v, np.int64)] = False
        for s, v in (bank.eye_vertices or {}).items():
            if s not in (bank.eye_centres or {}):
                continue
            c = np.asarray(bank.eye_centres[s], np.float64)
            r = float(np.linalg.norm(N0[np.asarray(v, np.int64)] - c, axis=1).max())
            near = np.flatnonzero(others & (np.linalg.norm(N0 - c, axis=1) < r + 1.0 * scale))
            self._eyes[s] = (c, r, near)

        # lips: the inner midpoints, and the tooth vertices near the lips
        self._lip_fps = (bank.fp_index("2.2"), bank.fp_index("2.3")) if {"2.2", "2.3"} <= set(bank.fp_ids) else None
        teeth = part.get("teeth", np.zeros(0, np.int64))
        lips = part.get("lips", np.zeros(0, np.int64))
        self._teeth = self._lips = np.zeros(0, np.int64)
        if len(teeth) and len(lips):
            d, _ = cKDTree(N0[lips]).query(N0[teeth])
            self._teeth = teeth[d < TEETH_NEAR * scale]
            self._lips = lips
            self._teeth_near = TEETH_NEAR * scale

    def _triangle_rings(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, 6) each triangle's corners and the far corners of its three neighbours, and (T, 3) the neighbours
        (at a border: the triangle's own first corner, and itself)."""
        f = self.faces
        T = len(f)
        far = np.repeat(f[:, :1], 3, axis=1).copy()  # fallback: a corner of the triangle itself
        nbr = np.repeat(np.arange(T)[:, None], 3, axis=1)
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        opposite = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
        owner = np.tile(np.arange(T), 3)
        slot = np.repeat(np.arange(3), T)
        key = np.sort(edges, axis=1)
        order = np.lexsort((key[:, 1], key[:, 0]))
        k = key[order]
        same = np.flatnonzero((k[1:] == k[:-1]).all(axis=1))
        a, b = order[same], order[same + 1]
        far[owner[a], slot[a]] = opposite[b]
        far[owner[b], slot[b]] = opposite[a]
        nbr[owner[a], slot[a]] = owner[b]
        nbr[owner[b], slot[b]] = owner[a]
        return np.concatenate([f, far], axis=1), nbr

    def _flipped(self, P: np.ndarray) -> int:
        """Triangles facing against their own neighbourhood's motion: each ring's best rotation (Kabsch)
        from the neutral, applied to the neutral normal, against the posed normal. A part turning as a
        whole (a closing lid, the jaw) turns its normals with it and is not flipped; a fold is. Only
        triangles that disagree with their neighbours or with their neutral normal are tested so."""
        f = self.faces
        n = self._tri_normals(P)
        area = 0.5 * np.linalg.norm(np.cross(P[f[:, 1]] - P[f[:, 0]], P[f[:, 2]] - P[f[:, 0]]), axis=1)
        # a triangle squeezed to a sliver where two lids or lips meet faces anywhere and shows nothing
        shown = self._counted & (area >= COLLAPSED * self._area0)
        nb = n[self._neighbours].sum(axis=1)
        cand = np.flatnonzero(shown & ((np.einsum("ij,ij->i", n, nb) < 0.5 * np.linalg.norm(nb, axis=1))
                                       | (np.einsum("ij,ij->i", n, self._n0) < 0.0)))
        if not len(cand):
            return 0
        q = P[self._ring_of_tri[cand]]
        q = q - q.mean(axis=1, keepdims=True)
        H = np.einsum("tki,tkj->tij", self._q0[cand], q)
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(np.einsum("tij,tjk->tik", U, Vt)))
        U[:, :, 2] *= d[:, None]
        R = np.einsum("tij,tjk->tki", U, Vt)  # rotation taking neutral offsets to posed ones: (U Vt)^T
        turned = np.einsum("tij,tj->ti", R, self._n0[cand])
        return int(np.count_nonzero(np.einsum("ij,ij->i", n[cand], turned) < 0.0))

    def _edges(self) -> np.ndarray:
        f = self.faces
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        return np.unique(np.sort(e, axis=1), axis=0)

    def _tri_normals(self, P: np.ndarray) -> np.ndarray:
        f = self.faces
        n = np.cross(P[f[:, 1]] - P[f[:, 0]], P[f[:, 2]] - P[f[:, 0]])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)

    def _brow_heights(self, P: np.ndarray) -> np.ndarray:
        """(B,) mean height of each brow vertex over the planes of its nearest outline skin triangles in P."""
        f = self.faces[self._brow_tris]  # (B, k, 3)
        a = P[f[..., 0]]
        n = np.cross(P[f[..., 1]] - a, P[f[..., 2]] - a)
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
        return np.einsum("bkj,bkj->bk", P[self._brow][:, None, :] - a, n).mean(axis=1)

    def __call__(self, positions: np.ndarray) -> Report:
        P = np.asarray(positions, np.float64)
        flipped = self._flipped(P)
        e = self._edge_pairs
        ratio = np.maximum(np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1), self._floor) / self._len0
        stretch = float(max(ratio.max(), 1.0 / max(ratio.min(), 1e-12)))
        brow = float(np.abs(self._brow_heights(P) - self._brow_base).max()) if len(self._brow) else 0.0
        lid = 0.0
        for c, r, near in self._eyes.values():
            if len(near):
                lid = max(lid, float((r - np.linalg.norm(P[near] - c, axis=1)).max()))
        lip = 0.0
        if self._lip_fps is not None:
            up, lo = (self.bank.fp_vertex[i] for i in self._lip_fps)
            lip = float(P[lo, 1] - P[up, 1])
        teeth = 0.0
        if len(self._teeth):
            n = vertex_normals(P, self.faces)
            dist, j = cKDTree(P[self._lips]).query(P[self._teeth])
            near = self._lips[j]
            depth = -np.einsum("ij,ij->i", P[self._teeth] - P[near], n[near])
            depth = depth[dist < self._teeth_near]  # a tooth far from every lip vertex is in no lip
            teeth = float(max(0.0, depth.max(initial=0.0)))
        return Report(flipped, stretch, brow, max(lid, 0.0), lip, teeth)
