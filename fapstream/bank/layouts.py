"""Region layouts by name: soft per-vertex weights (V, R) whose rows sum to 1, for solving per region.

- ``4``: the paper's quadrants (:mod:`.regions`), the layout of a bank file's ``regions``;
- ``6``: the quadrants with the brows and forehead apart from the eyes and upper cheeks (left, right): a
  one-sided brow action on a key-expression bank then needs no entry's lids cancelled (the default for
  key-expression banks: measured, see the README);
- ``8``: anatomical: brows, eyes with the upper cheeks (left, right); nose with the upper lip; mouth
  corners with the cheeks (left, right); lower lip, chin and jaw;
- ``learned``: from the bank itself: the skin vertices its entries move are clustered (k-means, fixed
  seed) by how they move across the K entries, plus a little of where they are, one region per cluster.

``8``, ``learned`` and the brow split of ``6`` are soft geodesic Voronoi cells: each region is seeded by
vertices (its feature points, or its cluster; ``8`` then splits its sided parts at the midline as the
quadrants do), distances run over the mesh's edges (so the upper and lower lips, millimetres apart across
the mouth but centimetres apart over the skin, fall in different cells), and where two cells meet the
weights blend over a seam ``tau`` wide. Parts no seed reaches (eyeballs, teeth) take the weights of the
nearest vertex that one does. Layouts are computed from the bank's geometry, FPs and FAPU (and, for
``learned``, its entries), deterministically, once when a bank is built, and stored in the bank file
(``layout_<name>_*`` members, :meth:`Bank.save`); a bank file without them computes them when first asked
(:meth:`Bank.with_layout`).

Each layout also gives the *fit windows* the residual step fits on: its own weights at the FPs with a
wider seam (:attr:`LayoutData.fit`), so each region sees enough constrained components.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ConfigError
from .regions import REGION_NAMES, midline_x, region_weights

SEAM = 0.3  # seam width of the geodesic layouts, in ES0
SEAM_X = 0.12  # the left/right seam half-width of layout 8, in ES0 (as the quadrants')
FIT_SEAM = 1.0  # seam width of their fit windows, in ES0
FIT_SEAM_Y = 1.2  # the quadrants' fit windows: upper/lower seam half-width in ENS0 (the left/right seam stays)
LEARNED_K = 8  # clusters of the learned layout
LEARNED_SEED = 0
LEARNED_PLACE = 1.0  # weight of a vertex's position (in ES0) against its motion signature (unit length)
LEARNED_MOVING = 0.05  # vertices moving less than this fraction of the largest motion are not clustered

# the anatomical layout: part -> its feature points; parts in SIDED split into left and right at the midline
PARTS8 = {
    "brow": ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "11.1", "11.2", "11.3"),
    "eye": ("3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "3.7", "3.8", "3.9", "3.10", "3.11", "3.12", "3.13", "3.14",
            "5.3", "5.4"),
    "nose": ("9.1", "9.2", "9.3", "9.4", "9.5", "9.6", "9.7", "9.12", "9.13", "9.14", "9.15",
             "8.1", "8.5", "8.6", "8.9", "8.10", "2.2", "2.6", "2.7"),
    "mouth": ("8.3", "8.4", "2.4", "2.5", "5.1", "5.2"),
    "jaw": ("8.2", "8.7", "8.8", "2.3", "2.8", "2.9", "2.1", "2.10", "2.11", "2.12", "2.13", "2.14",
            "6.1", "6.2", "6.3", "6.4", "9.9", "9.11"),
}
SIDED = ("brow", "eye", "mouth")
UPPER_LIP = ("8.1", "8.5", "8.6", "8.9", "8.10", "2.2", "2.6", "2.7")  # the residual field keeps these apart
LOWER_LIP = ("8.2", "8.7", "8.8", "2.3", "2.8", "2.9")


@dataclass(frozen=True)
class LayoutData:
    """A computed layout: vertex weights, region names and the fit windows at the FPs."""

    name: str
    weights: np.ndarray  # (V, R) float32, rows sum to 1
    names: tuple[str, ...]  # (R,)
    fit: np.ndarray  # (P, R) float64 fit windows at the FP vertices, rows sum to 1

    @property
    def R(self) -> int:
        """Number of regions."""
        return self.weights.shape[1]


LAYOUTS: dict[str, Callable] = {}


def register_layout(name: str):
    """Decorator: make ``fn(bank) -> LayoutData`` the layout ``name``."""
    def wrap(fn):
        LAYOUTS[name] = fn
        return fn
    return wrap


def layout_names() -> list[str]:
    """Names of every layout."""
    return list(LAYOUTS)


def layout_data(bank, name: str) -> LayoutData:
    """The layout ``name`` of ``bank`` (computed; :meth:`Bank.with_layout` caches it)."""
    name = str(name)
    if name not in LAYOUTS:
        raise ConfigError(f"region layout {name!r}: expected one of {', '.join(LAYOUTS)}")
    data = LAYOUTS[name](bank)
    if data.R == 0:  # a solver, an export or a picture of no regions has nothing to work on
        raise ConfigError(f"bank {bank.name!r}: region layout {name} has no regions; expected at least one")
    return data


def fp_points(bank) -> dict[str, np.ndarray]:
    """FP id -> neutral position (3,)."""
    return {p: bank.neutral[v] for p, v in zip(bank.fp_ids, bank.fp_vertex, strict=True)}


@register_layout("4")
def quadrants(bank) -> LayoutData:
    """The four quadrants (upper/lower x left/right) of :mod:`.regions`; fit windows with a wide upper/lower seam."""
    fp = fp_points(bank)
    w = region_weights(bank.neutral, fp, bank.fapu)
    fit = region_weights(bank.fp_neutral, fp, bank.fapu, seam_y=FIT_SEAM_Y).astype(np.float64)
    return LayoutData("4", w, REGION_NAMES, fit)


BROW_FPS = ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6")
EYE_FPS = ("3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "3.7", "3.8", "3.9", "3.10", "3.11", "3.12", "3.13", "3.14")


@register_layout("6")
def quadrants_with_brows(bank) -> LayoutData:
    """The quadrants, with the brows and forehead split from the eyes and upper cheeks (left, right): a
    one-sided brow action then needs no entry's lids or lips cancelled."""
    fp = fp_points(bank)
    row = {p: i for i, p in enumerate(bank.fp_ids)}
    brow = [int(bank.fp_vertex[row[p]]) for p in BROW_FPS if p in row]
    eye = [int(bank.fp_vertex[row[p]]) for p in EYE_FPS if p in row]
    if not brow or not eye:
        raise ConfigError(f"bank {bank.name!r}: layout 6 needs brow (4.x) and eye (3.x) feature points")
    d = geodesic_distances(bank, [brow, eye])

    def split(w4, cells):
        b = cells[:, 0]
        return np.stack([w4[:, 0] * b, w4[:, 1] * b, w4[:, 0] * (1 - b), w4[:, 1] * (1 - b), w4[:, 2], w4[:, 3]],
                        axis=1)

    w = split(region_weights(bank.neutral, fp, bank.fapu).astype(np.float64), soft_cells(d, SEAM * bank.fapu.ES0))
    fit4 = region_weights(bank.fp_neutral, fp, bank.fapu, seam_y=FIT_SEAM_Y).astype(np.float64)
    fit = split(fit4, soft_cells(d[bank.fp_vertex], FIT_SEAM * bank.fapu.ES0))
    names = ("brow_left", "brow_right", "upper_left", "upper_right", "lower_left", "lower_right")
    return LayoutData("6", (w / w.sum(axis=1, keepdims=True)).astype(np.float32), names, fit)


@register_layout("8")
def anatomical(bank) -> LayoutData:
    """Brows, eyes + upper cheeks (L/R), nose + upper lip, mouth corners + cheeks (L/R), lower lip + chin + jaw:
    soft geodesic cells of five parts, the brows, eyes and mouth corners then split at the midline with the
    quadrants' left/right seam."""
    from .regions import smoothstep

    fp = fp_points(bank)
    row = {p: i for i, p in enumerate(bank.fp_ids)}
    parts = [(part, [int(bank.fp_vertex[row[p]]) for p in ids if p in row]) for part, ids in PARTS8.items()]
    parts = [(part, seeds) for part, seeds in parts if seeds]
    if len(parts) < 2:
        raise ConfigError(f"bank {bank.name!r}: layout 8 needs feature points of at least two face parts; "
                          f"this face has {len(parts)}")
    d = geodesic_distances(bank, [seeds for _, seeds in parts])
    x0 = midline_x(fp)

    def split(cells: np.ndarray, x: np.ndarray) -> np.ndarray:
        left = smoothstep((x - x0) / (SEAM_X * bank.fapu.ES0))
        cols = []
        for j, (part, _) in enumerate(parts):
            cols += [cells[:, j] * left, cells[:, j] * (1 - left)] if part in SIDED else [cells[:, j]]
        return np.stack(cols, axis=1)

    names = tuple(n for part, _ in parts for n in ((f"{part}_left", f"{part}_right") if part in SIDED else (part,)))
    w = split(soft_cells(d, SEAM * bank.fapu.ES0), bank.neutral[:, 0]).astype(np.float32)
    w /= w.sum(axis=1, keepdims=True)
    fit = split(soft_cells(d[bank.fp_vertex], FIT_SEAM * bank.fapu.ES0), bank.fp_neutral[:, 0])
    return LayoutData("8", w, names, fit)


@register_layout("learned")
def learned(bank) -> LayoutData:
    """Skin vertices clustered by how the bank's entries move them (k-means, fixed seed), as soft geodesic cells."""
    disp = np.asarray(bank.disp, np.float64)  # (K, V, 3)
    sig = disp.transpose(1, 0, 2).reshape(bank.V, -1)  # (V, 3K): each vertex's motion over the entries
    norm = np.linalg.norm(sig, axis=1)
    moving = norm > LEARNED_MOVING * max(float(norm.max()), 1e-300)
    if bank.skin_vertices is not None:
        skin = np.zeros(bank.V, bool)
        skin[np.asarray(bank.skin_vertices)] = True
        moving &= skin
    idx = np.flatnonzero(moving)
    k = min(LEARNED_K, len(idx))
    if k < 2:
        raise ConfigError(f"bank {bank.name!r}: its entries move too few vertices to learn regions from")
    floor = 0.1 * float(np.median(norm[idx]))  # barely moving vertices: their direction is mostly noise
    feats = np.hstack([sig[idx] / np.maximum(norm[idx], floor)[:, None],
                       LEARNED_PLACE * bank.neutral[idx] / bank.fapu.ES0])
    label = kmeans(feats, k, LEARNED_SEED)
    clusters = [idx[label == j] for j in range(k) if np.any(label == j)]
    # a stable order whatever the labels: top to bottom, then the face's left to right
    centre = np.array([bank.neutral[c].mean(axis=0) for c in clusters])
    order = np.lexsort((-centre[:, 0], -np.round(centre[:, 1] / (0.25 * bank.fapu.ES0))))
    seeds = [clusters[j] for j in order]
    return _voronoi_layout(bank, "learned", seeds, tuple(f"cluster_{i + 1}" for i in range(len(seeds))))


def kmeans(x: np.ndarray, k: int, seed: int = 0, iterations: int = 100) -> np.ndarray:
    """(n,) cluster labels of the rows of x (n, d): k-means++ seeding from ``seed``, then Lloyd's iterations
    (:func:`scipy.cluster.vq.kmeans2`; a cluster left empty keeps its centre, and the caller drops it)."""
    import warnings

    from scipy.cluster.vq import kmeans2

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "One of the clusters is empty", UserWarning)
        _, label = kmeans2(np.asarray(x, np.float64), k, iter=iterations, minit="++", seed=seed)
    return label


def edge_graph(bank):
    """The mesh's edges as a symmetric sparse matrix of edge lengths (V, V)."""
    import scipy.sparse as sp

    f = np.asarray(bank.faces, np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    length = np.linalg.norm(bank.neutral[i] - bank.neutral[j], axis=1) + 1e-12 * bank.fapu.ES0
    g = sp.coo_matrix((length, (i, j)), shape=(bank.V, bank.V)).tocsr()
    return g.maximum(g.T)


def geodesic_distances(bank, seeds: list, graph=None) -> np.ndarray:
    """(V, S) distance over the mesh's edges from each seed set (vertex indices) to every vertex; a vertex no
    seed set reaches (another mesh part) takes the distances of the nearest (straight line) vertex one does."""
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    graph = edge_graph(bank) if graph is None else graph
    d = np.full((bank.V, len(seeds)), np.inf)
    for s, verts in enumerate(seeds):
        verts = np.unique(np.asarray(verts, np.int64))
        if verts.size:
            d[:, s] = dijkstra(graph, indices=verts, min_only=True)
    reached = np.isfinite(d).any(axis=1)
    if not reached.all() and reached.any():
        _, near = cKDTree(bank.neutral[reached]).query(bank.neutral[~reached])
        d[~reached] = d[np.flatnonzero(reached)[near]]
    return d


def soft_cells(d: np.ndarray, tau: float) -> np.ndarray:
    """(n, S) weights of distances d (n, S): 1 on the nearest cell, easing to 0 for cells ``tau`` farther; rows
    sum to 1 (a cell not reached at all gets 0)."""
    from .regions import smoothstep

    near = d.min(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        g = (d - near) / tau  # 0 on the nearest cell
    raw = np.where(np.isfinite(g), 1.0 - smoothstep(2.0 * np.nan_to_num(g, nan=np.inf, posinf=1.0) - 1.0), 0.0)
    raw[~np.isfinite(near[:, 0])] = 1.0  # nothing reached at all (never with a seeded face): equal shares
    return raw / raw.sum(axis=1, keepdims=True)


def _voronoi_layout(bank, name: str, seeds: list, names) -> LayoutData:
    """Soft geodesic cells of the seed sets: weights with a SEAM seam, fit windows with a FIT_SEAM one."""
    keep = [i for i, s in enumerate(seeds) if len(s)]
    if len(keep) < 2:
        raise ConfigError(f"bank {bank.name!r}: layout {name} needs at least two regions with feature points; "
                          f"this face has {len(keep)}")
    seeds = [seeds[i] for i in keep]
    names = tuple(names[i] for i in keep)
    d = geodesic_distances(bank, seeds)
    w = soft_cells(d, SEAM * bank.fapu.ES0).astype(np.float32)
    w /= w.sum(axis=1, keepdims=True)
    fit = soft_cells(d[bank.fp_vertex], FIT_SEAM * bank.fapu.ES0)
    return LayoutData(name, w, names, fit)

