"""ICT-FaceKit anatomy: where the parts of the ICT Face Model Light are, found on its neutral mesh.

- geometries and vertex ranges from ICT's README ("Face Model Topology", "Eyeball Details", "Face Area
  Details"); the auricles, not in the README, found on the neutral mesh;
- the FP map: ``fapstream/data/ict_fp.yaml`` (made by ``scripts/make_ict_fp_map.py``), :func:`ict_fp_map`;
- parts (:func:`ict_parts`): from the README's polygon ranges, refined by geometry (lips inside the outer
  lip FPs, the tongue split from the gums, pupil and cornea on the eyeballs). The lacrimal-fluid,
  eye-blend and eye-occlusion meshes are thin overlays meant for Unreal's translucent shaders; drawn
  opaque they are grey shells over the eyes, so their triangles are left out, as are the lower eyelash
  cards, which an opaque renderer draws as a grey band under each eye (all vertices stay, so indices are
  unchanged). The sclera mesh is a closed shell that includes the cornea over the iris: that cap is
  labelled ``cornea`` (hidden by the default materials);
- eye centres: least-squares sphere fit of each sclera; pivot (FP 7.1): see :func:`estimate_pivot`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import yaml

from ..errors import BankError
from ..mpeg4.fdp import FP_IDS
from ..util.geometry import points_in_polygon
from .ict_sources import N_VERTICES, data_path

# README_ICT-FaceKit.md, "Face Model Topology": geometry -> (first, last vertex, first, last polygon), inclusive
GEOMETRIES: dict[str, tuple[int, int, int, int]] = {
    "face": (0, 9408, 0, 9229),
    "head_neck": (9409, 11247, 9230, 11143),
    "mouth_socket": (11248, 13293, 11144, 13225),
    "eye_socket_L": (13294, 13677, 13226, 13629),
    "eye_socket_R": (13678, 14061, 13630, 14033),
    "gums_tongue": (14062, 17038, 14034, 17005),
    "teeth": (17039, 21450, 17006, 21495),
    "eyeball_L": (21451, 23020, 21496, 23093),
    "eyeball_R": (23021, 24590, 23094, 24691),
    "lacrimal_fluid_L": (24591, 24794, 24692, 24854),
    "lacrimal_fluid_R": (24795, 24998, 24855, 25017),
    "eye_blend_L": (24999, 25022, 25018, 25032),
    "eye_blend_R": (25023, 25046, 25033, 25047),
    "eye_occlusion_L": (25047, 25198, 25048, 25175),
    "eye_occlusion_R": (25199, 25350, 25176, 25303),
    "eyelashes_L": (25351, 26034, 25304, 25843),
    "eyelashes_R": (26035, 26718, 25844, 26383),
}
# README "Eyeball Details": vertex ranges, inclusive
SCLERA = {"L": (21451, 22220), "R": (23021, 23790)}
IRIS = {"L": (22221, 23020), "R": (23791, 24590)}
FACE_AREA = (0, 9408)  # README "Face Area Details": full face area (the skin errors are measured on)
# The auricles (not in the README), found on the neutral mesh: the left one is the run of vertices
# from the end of the narrow face area (6706) whose x exceeds 5.5 cm, the right one the run holding
# their mirror images (tests/test_ict.py checks both)
EARS = {"L": (6706, 7432), "R": (7433, 8159)}
EXCLUDED_GEOMETRIES = ("lacrimal_fluid_L", "lacrimal_fluid_R", "eye_blend_L", "eye_blend_R",
                       "eye_occlusion_L", "eye_occlusion_R")
# part of each geometry (gums_tongue, eyeballs and face are refined by geometry below)
_GEOMETRY_PART = {"face": "skin", "head_neck": "skin", "mouth_socket": "mouth", "eye_socket_L": "mouth",
                  "eye_socket_R": "mouth", "gums_tongue": "gums", "teeth": "teeth", "eyeball_L": "sclera",
                  "eyeball_R": "sclera", "eyelashes_L": "lashes", "eyelashes_R": "lashes"}
PART_ORDER = ("skin", "lips", "mouth", "gums", "tongue", "teeth", "sclera", "cornea", "iris", "pupil", "lashes")

# the pivot (top of the spine, FP 7.1) relative to the midpoint of the two ear canals, cm: the occipital
# condyles, about which the head nods, sit roughly 2 cm below and a little (~0.8 cm) behind the ear
# canals (an anatomical estimate; the mesh has no skeleton)
PIVOT_FROM_EAR_CANALS = np.array([0.0, -2.0, -0.8])
TONGUE_MIN_TEETH_DISTANCE = 0.45  # cm: jaw-borne gum/tongue vertices further than this from any tooth are tongue


@lru_cache(maxsize=1)
def ict_fp_map() -> dict[str, int]:
    """The FP map of the ICT topology shipped as ``fapstream/data/ict_fp.yaml``: FDP id -> vertex index."""
    path = data_path("ict_fp.yaml")
    if not path.is_file():
        raise BankError(f"{path} is missing: regenerate it with scripts/make_ict_fp_map.py")
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    if doc.get("vertices") != N_VERTICES:
        raise BankError(f"{path}: made for {doc.get('vertices')} vertices, the ICT topology has {N_VERTICES}")
    out = {}
    for pid, v in doc["fp"].items():
        if not isinstance(pid, str) or pid not in FP_IDS:
            raise BankError(f"{path}: {pid!r} is not an FDP feature point id (write ids as quoted text)")
        if not isinstance(v, int) or not 0 <= v < N_VERTICES:
            raise BankError(f"{path}: FP {pid} -> {v!r} is not a vertex index in 0..{N_VERTICES - 1}")
        out[pid] = v
    return out


# ----------------------------------------------------------------------------------------------------------
# eyes, ears, pivot, tongue, parts


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through ``points`` (N, 3): ``(centre (3,), radius)``."""
    P = np.asarray(points, float)
    A = np.c_[2 * P, np.ones(len(P))]
    sol = np.linalg.lstsq(A, (P ** 2).sum(1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def vertex_range(r: tuple[int, int]) -> np.ndarray:
    """The vertex indices of an inclusive (first, last) range."""
    return np.arange(r[0], r[1] + 1)


def eye_centre(neutral: np.ndarray, side: str) -> np.ndarray:
    """(3,) rotation centre of an eyeball: the least-squares sphere centre of its sclera vertices."""
    return fit_sphere(neutral[vertex_range(SCLERA[side])])[0]


def iris_disk(neutral: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The iris front disk of one eye: ``(centre (3,), unit normal (3,), pupil radius, limbus radius)``.

    The iris mesh is a closed inner eyeball whose front is a flat disk with a hole (the pupil); the
    disk is its vertices within 1.2 mm of the front-most one along the eye's axis.
    """
    c = eye_centre(neutral, side)
    iris = neutral[vertex_range(IRIS[side])]
    axis = np.array([0.0, 0.0, 1.0])
    for _ in range(3):  # the disk's centroid defines the axis, the axis the disk
        t = (iris - c) @ axis
        disk = iris[t > t.max() - 0.12]
        centre = disk.mean(0)
        axis = (centre - c) / np.linalg.norm(centre - c)
    n = np.linalg.svd(disk - centre, full_matrices=False)[2][2]
    n = n * np.sign(n @ axis)
    rel = disk - centre
    rad = np.linalg.norm(rel - np.outer(rel @ n, n), axis=1)
    return centre, n, float(rad.min()), float(rad.max())


def pupil_vertex(neutral: np.ndarray, side: str) -> int:
    """Vertex at the visible pupil centre: the cornea (sclera shell) vertex on the iris axis."""
    centre, n, _, _ = iris_disk(neutral, side)
    ids = vertex_range(SCLERA[side])
    rel = neutral[ids] - centre
    along = rel @ n
    off = np.linalg.norm(rel - np.outer(along, n), axis=1) + np.where(along > 0, 0.0, 1e9)
    return int(ids[np.argmin(off)])


def ear_canal(neutral: np.ndarray, side: str) -> np.ndarray:
    """(3,) entrance of an ear canal: the auricle vertex closest to the midline within the middle half of its height."""
    ids = vertex_range(EARS[side])
    P = neutral[ids]
    lo, hi = P[:, 1].min(), P[:, 1].max()
    mid = (P[:, 1] > lo + 0.25 * (hi - lo)) & (P[:, 1] < lo + 0.75 * (hi - lo))
    k = np.argmin(np.where(mid, np.abs(P[:, 0]), np.inf))
    return P[k].copy()


def estimate_pivot(neutral: np.ndarray) -> np.ndarray:
    """(3,) head rotation centre (top of the spine): below and behind the midpoint of the ear canals."""
    mid = 0.5 * (ear_canal(neutral, "L") + ear_canal(neutral, "R"))
    mid[0] = 0.0 if abs(mid[0]) < 0.05 else mid[0]
    return mid + PIVOT_FROM_EAR_CANALS


def tongue_vertices(neutral: np.ndarray, shapes: dict[str, np.ndarray]) -> np.ndarray:
    """(K,) gums-and-tongue vertices that form the tongue (the mesh is one piece).

    Tongue = moved with the lower jaw by ``jawOpen`` (the upper gums and palate stay) and further than
    4.5 mm from every tooth (the gums hug the teeth). The floor of the mouth under the tongue is
    included; it is hidden by the tongue anyway.
    """
    from scipy.spatial import cKDTree

    ids = vertex_range(GEOMETRIES["gums_tongue"][:2])
    if "jawOpen" not in shapes:
        return np.zeros(0, np.int64)
    jaw = np.linalg.norm(shapes["jawOpen"][ids], axis=1)
    lower = jaw > 0.5 * jaw.max()
    dist, _ = cKDTree(neutral[GEOMETRIES["teeth"][0]:GEOMETRIES["teeth"][1] + 1]).query(neutral[ids])
    return ids[lower & (dist > TONGUE_MIN_TEETH_DISTANCE)]


OUTER_LIP_FPS = ("8.4", "8.6", "8.9", "8.1", "8.10", "8.5", "8.3", "8.7", "8.2", "8.8")  # around the outer lip contour


def _closed_spline(points: np.ndarray, per_segment: int = 8) -> np.ndarray:
    """(M*per_segment, D) samples of the closed Catmull-Rom spline through ``points`` (M, D)."""
    P = np.asarray(points, float)
    t = np.linspace(0, 1, per_segment, endpoint=False)[:, None]
    out = []
    for i in range(len(P)):
        p0, p1, p2, p3 = P[i - 1], P[i], P[(i + 1) % len(P)], P[(i + 2) % len(P)]
        out.append(0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2
                          + (3 * p1 - p0 - 3 * p2 + p3) * t ** 3))
    return np.concatenate(out)


def lip_triangles(neutral: np.ndarray, tris: np.ndarray, fp: dict[str, int]) -> np.ndarray:
    """(T,) bool: triangles whose centroid lies inside the outer lip contour (FPs 8.x) seen from the front."""
    if not all(k in fp for k in OUTER_LIP_FPS) or not len(tris):
        return np.zeros(len(tris), bool)
    pts = neutral[[fp[k] for k in OUTER_LIP_FPS]]
    # a smooth curve through the ten points follows the vermilion border; straight chords cut corners
    outline = _closed_spline(pts[:, :2])
    cen = neutral[tris].mean(axis=1)
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    # the lips' inner surfaces, not something behind them; the box test keeps the polygon test small
    cand = np.flatnonzero((cen[:, 2] > pts[:, 2].min() - 1.5) & (cen[:, :2] >= lo).all(axis=1)
                          & (cen[:, :2] <= hi).all(axis=1))
    out = np.zeros(len(tris), bool)
    out[cand] = points_in_polygon(cen[cand, :2], outline)
    return out


def geometry_of(face_poly: np.ndarray) -> np.ndarray:
    """(T,) index into GEOMETRIES of each triangle, from its source polygon."""
    starts = np.array([g[2] for g in GEOMETRIES.values()])
    return np.searchsorted(starts, face_poly, side="right") - 1


def lower_lash_triangles(neutral: np.ndarray, tris: np.ndarray, geo: np.ndarray) -> np.ndarray:
    """(T,) bool: triangles of the lower eyelash strips (lash cards whose mean height is below the eye centre)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    out = np.zeros(len(tris), bool)
    for side in ("L", "R"):
        sel = np.flatnonzero(geo == list(GEOMETRIES).index(f"eyelashes_{side}"))
        if not sel.size:
            continue
        t = tris[sel]
        edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
        graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(neutral),) * 2)
        label = connected_components(graph, directed=False)[1][t[:, 0]]  # one strip = one component
        y_eye = eye_centre(neutral, side)[1]
        for c in np.unique(label):
            strip = label == c
            if neutral[np.unique(t[strip])][:, 1].mean() < y_eye:
                out[sel[strip]] = True
    return out


def ict_parts(neutral: np.ndarray, faces: np.ndarray, face_poly: np.ndarray, shapes: dict[str, np.ndarray],
              fp: dict[str, int]) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], dict, dict]:
    """Parts of the ICT triangles: ``(kept faces (T', 3), face_part (T',), part_names, counts, dropped)``.

    Dropped (``dropped``: what -> triangle count): the overlay meshes (lacrimal fluid, eye blend, eye
    occlusion) and the lower eyelash strips, which an opaque renderer draws as a grey band under the eye.
    """
    gnames = list(GEOMETRIES)
    geo = geometry_of(face_poly)
    overlay = np.isin(geo, [gnames.index(g) for g in EXCLUDED_GEOMETRIES])
    low_lash = lower_lash_triangles(neutral, faces, geo)
    dropped = {g: int((geo == gnames.index(g)).sum()) for g in EXCLUDED_GEOMETRIES}
    dropped["lower eyelash strips"] = int(low_lash.sum())
    keep = ~(overlay | low_lash)
    tris, geo = faces[keep], geo[keep]
    lut = np.array([PART_ORDER.index(_GEOMETRY_PART.get(g, "skin")) for g in gnames], np.int16)
    part = lut[geo].copy()
    P = PART_ORDER.index
    is_face = geo == gnames.index("face")
    part[lip_triangles(neutral, tris, fp) & is_face] = P("lips")
    tongue = np.zeros(len(neutral), bool)
    tongue[tongue_vertices(neutral, shapes)] = True
    part[(geo == gnames.index("gums_tongue")) & tongue[tris].all(axis=1)] = P("tongue")
    for side in ("L", "R"):
        centre, n, r_pupil, r_limbus = iris_disk(neutral, side)
        cen = neutral[tris].mean(axis=1) - centre
        along = cen @ n
        rad = np.linalg.norm(cen - np.outer(along, n), axis=1)
        eyeball = geo == gnames.index(f"eyeball_{side}")
        v0 = tris[:, 0]
        in_iris = eyeball & (v0 >= IRIS[side][0]) & (v0 <= IRIS[side][1])
        in_sclera = eyeball & ~in_iris
        part[in_iris] = P("iris")
        # the pupil is a hole in the iris disk: its rim, and the inside of the iris mesh behind the disk,
        # which shows only through the hole (off-axis views see far from the axis on its back wall)
        behind = (along < -0.5) | ((along < -0.05) & (rad < 0.8 * r_limbus))
        part[in_iris & ((rad < r_pupil * 1.05) | behind)] = P("pupil")
        # the sclera shell passes just in front of the iris out to the limbus: hide it a little beyond
        part[in_sclera & (along > -0.5) & (rad < r_limbus + 0.05)] = P("cornea")
    counts = {name: int((part == i).sum()) for i, name in enumerate(PART_ORDER)}
    return tris.astype(np.int32), part.astype(np.int16), PART_ORDER, counts, dropped
