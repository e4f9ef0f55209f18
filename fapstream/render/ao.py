"""Ambient occlusion baked per vertex, once per mesh: how open each vertex is to light from all around.

Method (depth-map accessibility): the neutral mesh is drawn, in the renderer's own GL context, into
orthographic depth maps from :data:`N_DIRECTIONS` directions spread evenly over the sphere (a Fibonacci
lattice, fixed). A vertex, nudged along its normal by a texel and a half, is lit from a direction when no
occluder lies in front of it in that map (its four nearest texels, averaged). Its occlusion value is the
cosine-weighted share of its hemisphere's directions it is lit from: 1 = open (a flat or convex surface),
0 = buried (the closed mouth's inside, the skin under the hair). One smoothing step over the mesh's edges
removes the maps' aliasing. Everything is fixed (directions, sizes, order), so the same mesh on the same GL
gets the same values.

Groups: a part is shadowed only by the parts of its own ``ao_group`` (:class:`~.materials.Material`).
The mouth's inside is seen only when the mouth opens, and in the closed neutral the lips would black it
out, so teeth, gums and tongue are a group of their own (they shadow each other), and the cavity lining,
a bag round them, is another that shadows only itself. Hidden and glint parts shadow nothing.

The bake draws the mesh once per direction and group, far more than a frame does, so it is cached
(:func:`fapstream.util.cache.cached`) under a key of the mesh's content: faces, neutral, each triangle's
groups as caster and as receiver, and this module's constants.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..util.cache import cached, digest
from ..util.geometry import VertexNormals, vertex_adjacency

log = logging.getLogger("fapstream.render")

N_DIRECTIONS = 64  # depth maps, spread over the whole sphere (a vertex uses the half it faces)
MAP_SIZE = 256  # pixels per side of each map (a texel is the group's bounding diameter / MAP_SIZE)
NUDGE_TEXELS = 1.5  # receivers move this far along their normal before the test (no self-shadowing)
SMOOTHING = 0.5  # share of the neighbours' mean mixed into each vertex, once
CACHE_KIND = "ao"
VERSION = f"1 {N_DIRECTIONS} {MAP_SIZE} {NUDGE_TEXELS} {SMOOTHING}"  # in the key: a change rebakes


def directions(n: int = N_DIRECTIONS) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (a Fibonacci lattice; the same every time)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def ortho_view(d: np.ndarray, centre: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """(world-to-clip (4, 4), basis (3, 3) rows x, y, d) of an orthographic view looking along -d at a ball
    of radius ``half`` about ``centre``; clip depth is -(p - centre).d / half, nearest the light smallest."""
    # x = helper x d, y = d x x, written out (np.cross costs more than the rest of the view)
    if abs(d[1]) < 0.9:  # helper (0, 1, 0)
        x = np.array([d[2], 0.0, -d[0]])
    else:  # helper (1, 0, 0)
        x = np.array([0.0, -d[2], d[1]])
    x /= np.sqrt(x @ x)
    y = np.array([d[1] * x[2] - d[2] * x[1], d[2] * x[0] - d[0] * x[2], d[0] * x[1] - d[1] * x[0]])
    basis = np.stack([x, y, d])
    view = np.eye(4)
    view[:3, :3] = basis * np.array([[1.0], [1.0], [-1.0]]) / half
    view[:3, 3] = -view[:3, :3] @ centre
    return view, basis


def visibility(points: np.ndarray, normals: np.ndarray, depth_maps, centre: np.ndarray, half: float,
               size: int, dirs: np.ndarray) -> np.ndarray:
    """(N,) cosine-weighted share of each point's hemisphere it is open to, 0..1.

    ``depth_maps(views)`` yields, for a list of (4, 4) views, the (size, size) window-depth map of the
    occluders for each in turn (row 0 at the bottom; a map may be reused once the next is asked for).
    ``points``/``normals`` (N, 3) are the receivers, in the occluders' world.
    """
    texel = 2.0 * half / size
    q = points + normals * (NUDGE_TEXELS * texel)
    lit = np.zeros(len(points))
    total = np.zeros(len(points))
    bias = 1.0 / size  # one texel of depth (window depth spans 2 * half)
    weights = normals @ dirs.T  # (N, D)
    used = [k for k in range(len(dirs)) if (weights[:, k] > 1e-6).any()]
    views = [ortho_view(dirs[k], centre, half) for k in used]
    for k, (_, basis), dm in zip(used, views, depth_maps([v for v, _ in views]), strict=True):
        w = weights[:, k]
        facing = w > 1e-6
        rel = q[facing] - centre
        u = (rel @ basis[0] / half * 0.5 + 0.5) * size - 0.5  # texel-centre coordinates
        v = (rel @ basis[1] / half * 0.5 + 0.5) * size - 0.5
        z = -(rel @ basis[2]) / half * 0.5 + 0.5 - bias
        i0 = np.clip(np.floor(u).astype(np.int64), 0, size - 2)
        j0 = np.clip(np.floor(v).astype(np.int64), 0, size - 2)
        seen = ((z <= dm[j0, i0]).astype(np.float64) + (z <= dm[j0, i0 + 1]) + (z <= dm[j0 + 1, i0])
                + (z <= dm[j0 + 1, i0 + 1])) * 0.25
        lit[facing] += seen * w[facing]
        total[facing] += w[facing]
    return np.where(total > 0, lit / np.maximum(total, 1e-12), 1.0)


def _smooth(values: np.ndarray, triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """One step towards the mean of each vertex's neighbours along ``triangles``' edges."""
    if len(triangles) == 0:
        return values
    adj, deg = vertex_adjacency(triangles, n_vertices)
    mean = np.where(deg > 0, (adj @ values) / np.maximum(deg, 1), values)
    return (1.0 - SMOOTHING) * values + SMOOTHING * mean


def bake(faces: np.ndarray, neutral: np.ndarray, occluder: np.ndarray, receiver: np.ndarray,
         depth_views) -> np.ndarray:
    """(G, V) float32 occlusion of every vertex as seen within each group g = 0..G-1 (1 where a vertex receives
    nothing in the group). ``occluder`` and ``receiver`` (T,) give each triangle's group as a shadow caster
    and as a surface that is shaded, -1 for none; ``depth_views(positions, triangles, size)`` opens a
    depth-map renderer (``backend.DepthViews``)."""
    faces = np.asarray(faces, np.int64)
    neutral = np.asarray(neutral, np.float64)
    V = len(neutral)
    normals = VertexNormals(faces, V, dtype=np.float64)(neutral)
    n_groups = int(max(occluder.max(initial=-1), receiver.max(initial=-1))) + 1
    out = np.ones((n_groups, V), np.float32)
    dirs = directions()
    for g in range(n_groups):
        casters, shaded = faces[occluder == g], faces[receiver == g]
        if len(casters) == 0 or len(shaded) == 0:
            continue
        ids = np.unique(shaded)
        cast_ids, local = np.unique(casters, return_inverse=True)  # only the casters' vertices go to GL
        pts = neutral[np.union1d(ids, cast_ids)]
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        half = float(np.linalg.norm(pts - centre, axis=1).max()) * 1.02 + 1e-9
        with depth_views(neutral[cast_ids].astype(np.float32), local.reshape(-1, 3).astype(np.uint32),
                         MAP_SIZE) as views:
            open_ = visibility(neutral[ids], normals[ids], views.maps, centre, half, MAP_SIZE, dirs)
        full = np.ones(V)
        full[ids] = open_
        full = _smooth(full, shaded, V)
        out[g, ids] = full[ids]
    return out


def cache_key(faces: np.ndarray, neutral: np.ndarray, occluder: np.ndarray, receiver: np.ndarray) -> str:
    """The cache key of a bake: the mesh's content, the triangles' groups and the bake's constants."""
    arrays = ((faces, np.int64), (neutral, np.float64), (occluder, np.int16), (receiver, np.int16))
    return digest(*(np.ascontiguousarray(a, t).tobytes() for a, t in arrays), VERSION)


def baked(faces: np.ndarray, neutral: np.ndarray, occluder: np.ndarray, receiver: np.ndarray,
          depth_views) -> np.ndarray:
    """:func:`bake`, through the disk cache (a missing, damaged or unwritable cache costs a bake, never an error)."""
    faces, occluder, receiver = np.asarray(faces), np.asarray(occluder), np.asarray(receiver)
    key = cache_key(faces, neutral, occluder, receiver)
    shape = (int(max(occluder.max(initial=-1), receiver.max(initial=-1))) + 1, len(neutral))

    def build():
        t0 = time.perf_counter()
        values = bake(faces, neutral, occluder, receiver, depth_views)
        log.info("ambient occlusion baked for %d vertices in %d group(s) (%.2f s)", shape[1], shape[0],
                 time.perf_counter() - t0)
        return values

    def save(values, tmp):
        np.savez(tmp, ao=values, key=np.array(key))

    def load(path):
        with np.load(path) as z:
            values, stored = z["ao"], str(z["key"])
        if stored != key or values.shape != shape or values.dtype != np.float32 or not np.isfinite(values).all():
            raise ValueError(f"stale or foreign ambient-occlusion file (key {stored}, shape {values.shape})")
        return values

    return cached(CACHE_KIND, key, build, save, load)
