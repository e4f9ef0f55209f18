"""ICT-FaceKit import: the ICT Face Model Light (neutral mesh + 57 expression OBJs) as a :class:`Rig`.

``load_ict_rig(path)`` takes the folder a user who cloned ICT-FaceKit's ``FaceXModel/`` has:
``generic_neutral_mesh.obj`` plus the expression OBJs as loose files in the folder, in a subfolder, or
packed in ``expressions_obj.tar.xz`` (a path to the archive itself also works). Other OBJs there (the
100 ``identity*.obj`` PCA modes of the upstream folder) are ignored.

What the rig holds, and why:

- vertices in the upstream ``v``-line order (26,719): the landmark ids, the FP map and every expression
  share that order (UV-seam splitting loaders give 28,911 vertices and break all three);
- targets: the shapes mapped to action units by ``fapstream/data/ict_aus.yaml`` (``AU12_L`` ...), AUs ICT
  has no single shape for as weighted sums (AU23, AU24, AU25, AU27, AU28), and every other shape under
  its ICT name (``eyeLookUp_L``, ``mouthClose``, ...), so a rig bank can use all of them;
- FP map: ``fapstream/data/ict_fp.yaml`` (made by ``scripts/make_ict_fp_map.py``);
- parts: from the README's polygon ranges, refined by geometry (lips inside the outer lip FPs, the
  tongue split from the gums, pupil and cornea on the eyeballs). The lacrimal-fluid, eye-blend and
  eye-occlusion meshes are thin overlays meant for Unreal's translucent shaders; drawn opaque they are
  grey shells over the eyes, so their triangles are left out of ``faces``, as are the lower eyelash
  cards, which an opaque renderer draws as a grey band under each eye (all vertices stay, so indices
  are unchanged; ``meta["dropped_triangles"]`` counts them). The sclera mesh is a closed shell that
  includes the cornea over the iris: that cap is labelled ``cornea`` (hidden by the default materials);
- eye centres: least-squares sphere fit of each sclera; pivot (FP 7.1): see :func:`estimate_pivot`;
- units cm, MPEG-4 axes (y up, z out of the face, x toward the face's left): ICT's own axes, checked
  by tests/test_ict.py (nose in front, left eyeball at +x, eye separation about 6.6 cm).

Parsing 58 OBJs costs a few seconds, so the parsed meshes are cached (``.npz`` under
``$FAPSTREAM_CACHE`` or ``~/.cache/fapstream``), keyed by the source files' paths, sizes and mtimes and
:data:`LOADER_VERSION`; a corrupt or stale cache is rebuilt, an unwritable one is skipped.
"""

from __future__ import annotations

import logging
import os
import tarfile
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from ..errors import BankError
from ..util.cache import cached, digest
from ..mpeg4.fdp import FP_IDS
from ..face.aus import target_names
from .meshio import MeshData, parse_obj_faces, parse_obj_vertices, read_obj
from ..face.rig import Rig

log = logging.getLogger(__name__)

LOADER_VERSION = 1  # bump when parsing or the cached arrays change
NEUTRAL_NAME = "generic_neutral_mesh.obj"
ARCHIVE_NAME = "expressions_obj.tar.xz"
N_VERTICES = 26719
N_POLYGONS = 26384
RIG_NAME = "ict-facekit"
CACHE_KIND = "ict-meshes"  # cache files are ict-meshes-WHERE-KEY.npz (see fapstream.util.cache.cached)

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


def _data_path(name: str) -> Path:
    return Path(str(resources.files("fapstream") / "data" / name))


# ----------------------------------------------------------------------------------------------------------
# the shape table and the FP map (package data)


@dataclass(frozen=True)
class ShapeTable:
    """ICT shape -> action unit mapping (``fapstream/data/ict_aus.yaml``)."""

    shape_au: dict[str, str | None]  # ICT shape name -> AU target name, or None (kept under its own name)
    shape_kind: dict[str, str]  # ICT shape name -> "face" | "gaze" | "pupil"
    combinations: dict[str, dict[str, float]]  # AU target -> {ICT shape: weight}


@lru_cache(maxsize=1)
def ict_shape_table() -> ShapeTable:
    """The ICT shape -> action-unit table shipped as ``fapstream/data/ict_aus.yaml``."""
    path = _data_path("ict_aus.yaml")
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    valid = set(target_names())
    shape_au, kinds = {}, {}
    for name, entry in doc["shapes"].items():
        au = entry.get("au")
        if au is not None and au not in valid:
            raise BankError(f"{path}: shape {name}: {au!r} is not an action-unit target of fapstream/face/aus.py")
        shape_au[name] = au
        kinds[name] = entry.get("kind", "face")
    combos = {}
    for au, recipe in (doc.get("combinations") or {}).items():
        if au not in valid:
            raise BankError(f"{path}: combination {au!r} is not an action-unit target of fapstream/face/aus.py")
        unknown = [s for s in recipe if s not in shape_au]
        if unknown:
            raise BankError(f"{path}: combination {au} uses unknown shapes {unknown}")
        combos[au] = {s: float(w) for s, w in recipe.items()}
    return ShapeTable(shape_au, kinds, combos)


@lru_cache(maxsize=1)
def ict_fp_map() -> dict[str, int]:
    """The FP map of the ICT topology shipped as ``fapstream/data/ict_fp.yaml``: FDP id -> vertex index."""
    path = _data_path("ict_fp.yaml")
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
# finding and reading the files


@dataclass
class _Sources:
    neutral: str  # a file, or "ARCHIVE::MEMBER"
    loose: dict[str, str]  # shape name -> OBJ path
    archive: str | None  # tar archive holding the shapes (and maybe the neutral)
    ignored: list[str] = field(default_factory=list)

    def files(self) -> list[str]:
        """The files whose sizes and mtimes key the cache."""
        out = sorted(set(self.loose.values()))
        if self.archive:
            out.append(self.archive)
        if "::" not in self.neutral:
            out.append(self.neutral)
        return out


def _is_archive(p: Path) -> bool:
    name = p.name.lower()
    return p.is_file() and any(name.endswith(s) for s in (".tar.xz", ".txz", ".tar.gz", ".tgz", ".tar.bz2", ".tar"))


def _loose_shapes(folder: Path, known: set[str]) -> tuple[dict[str, str], list[str]]:
    found, ignored = {}, []
    for p in sorted(folder.glob("*.obj")) + sorted(folder.glob("*.OBJ")):
        if p.name == NEUTRAL_NAME:
            continue
        if p.stem in known:
            found[p.stem] = str(p)
        else:
            ignored.append(p.name)
    return found, ignored


def _find_sources(path: str | os.PathLike) -> _Sources:
    p = Path(os.path.abspath(Path(path).expanduser()))  # one spelling per file, so one cache entry
    if not p.exists():
        raise BankError(f"{p}: no such ICT-FaceKit folder or archive")
    known = set(ict_shape_table().shape_au)
    if p.is_file() and _is_archive(p):
        neutral = p.parent / NEUTRAL_NAME
        with _open_tar(p) as tf:
            names = {Path(m.name).name: m.name for m in tf.getmembers() if m.isfile()}
        if NEUTRAL_NAME in names:
            neu = f"{p}::{names[NEUTRAL_NAME]}"
        elif neutral.is_file():
            neu = str(neutral)
        else:
            raise BankError(f"{p}: the archive has no {NEUTRAL_NAME}, and there is none beside it in {p.parent}")
        return _Sources(neu, {}, str(p))
    if p.is_file():
        if p.name != NEUTRAL_NAME:
            raise BankError(f"{p}: expected the ICT-FaceKit folder, {NEUTRAL_NAME} or {ARCHIVE_NAME}")
        p = p.parent
    neutral = p / NEUTRAL_NAME
    if not neutral.is_file():
        raise BankError(f"{p}: no {NEUTRAL_NAME} (expected ICT-FaceKit's FaceXModel folder)")
    loose, ignored = _loose_shapes(p, known)
    if not loose:
        for sub in sorted(q for q in p.iterdir() if q.is_dir()):
            loose, ign = _loose_shapes(sub, known)
            if loose:
                ignored += [f"{sub.name}/{n}" for n in ign]
                break
    archive = None
    if not loose:
        cands = [p / ARCHIVE_NAME] if (p / ARCHIVE_NAME).is_file() else sorted(q for q in p.iterdir() if _is_archive(q))
        if not cands:
            raise BankError(f"{p}: no expression OBJs found: expected files like browDown_L.obj in the folder "
                            f"or a subfolder, or {ARCHIVE_NAME}")
        archive = str(cands[0])
    return _Sources(str(neutral), loose, archive, ignored)


def _open_tar(path: Path | str) -> tarfile.TarFile:
    try:
        return tarfile.open(path, "r:*")
    except (tarfile.TarError, OSError, EOFError) as e:
        raise BankError(f"{path}: cannot open archive ({e})") from None


def _read_archive(path: str, want: set[str]) -> dict[str, bytes]:
    """Stem -> bytes of the wanted OBJ members (read in archive order: one pass through the stream)."""
    out = {}
    try:
        with tarfile.open(path, "r|*") as tf:
            for m in tf:
                stem = Path(m.name).stem
                if m.isfile() and m.name.lower().endswith(".obj") and stem in want and stem not in out:
                    out[stem] = tf.extractfile(m).read()
    except (tarfile.TarError, OSError, EOFError) as e:
        raise BankError(f"{path}: cannot read archive ({e})") from None
    return out


@dataclass
class IctMeshes:
    """The parsed ICT files: the neutral mesh and each expression as a displacement."""

    neutral: MeshData
    shapes: dict[str, np.ndarray]  # ICT shape name -> (V, 3) float32 displacement from the neutral
    sources: list[str]
    missing: list[str]  # known shapes not found
    ignored: list[str]  # OBJ files that are not ICT expression shapes


def _face_tail(data: bytes) -> bytes:
    i = data.find(b"\nf ")
    return data[i:] if i >= 0 else b""


def _parse_sources(src: _Sources) -> IctMeshes:
    table = ict_shape_table()
    want = set(table.shape_au)
    neutral_stem = Path(NEUTRAL_NAME).stem
    blobs: dict[str, tuple[str, bytes]] = {}  # shape -> (where, OBJ bytes) of the archive members
    if src.archive:
        members = _read_archive(src.archive, want | {neutral_stem})
        blobs = {k: (f"{src.archive}::{k}.obj", v) for k, v in members.items()}
    neutral_where = src.neutral
    in_archive = blobs.pop(neutral_stem, None)
    if "::" in src.neutral:
        ndata = in_archive[1]
    else:
        try:
            with open(src.neutral, "rb") as fh:
                ndata = fh.read()
        except OSError as e:
            raise BankError(f"{src.neutral}: cannot read ({e.strerror})") from None
    neutral = read_obj(neutral_where, data=ndata)
    nv = len(neutral.vertices)
    if nv != N_VERTICES:
        raise BankError(f"{neutral_where}: {nv} vertices, but the ICT Face Model Light topology has {N_VERTICES}")
    tail = _face_tail(ndata)
    shapes = {}
    for name in [s for s in table.shape_au if s in src.loose or s in blobs]:
        if name in src.loose:
            where = src.loose[name]
            try:
                with open(where, "rb") as fh:
                    data = fh.read()
            except OSError as e:
                raise BankError(f"{where}: cannot read ({e.strerror})") from None
        else:
            where, data = blobs[name]
        v = parse_obj_vertices(data, where)
        if len(v) != nv:
            raise BankError(f"{where}: {len(v)} vertices, but {NEUTRAL_NAME} has {nv}: not the same topology")
        if _face_tail(data) != tail:  # cheap byte comparison first; parse only when the text differs
            f, _ = parse_obj_faces(data, len(v), where)
            if f.shape != neutral.faces.shape or not np.array_equal(f, neutral.faces):
                raise BankError(f"{where}: its faces differ from those of {NEUTRAL_NAME} "
                                f"({len(f)} vs {len(neutral.faces)} triangles): not the same topology")
        shapes[name] = (v - neutral.vertices).astype(np.float32)
    if not shapes:
        raise BankError(f"{src.archive or src.neutral}: none of the ICT expression shapes were found")
    missing = [s for s in table.shape_au if s not in shapes]
    return IctMeshes(neutral, shapes, [neutral_where] + sorted(set(src.files()) - {neutral_where}), missing,
                     list(src.ignored))


# ----------------------------------------------------------------------------------------------------------
# the cache


def _cache_key(src: _Sources) -> str:
    """The cache key of the parsed sources: their paths, sizes and mtimes, the loader and the shape table."""
    parts = [LOADER_VERSION, src.neutral, src.archive or "", sorted(src.loose.items())]
    for f in src.files():
        st = os.stat(f)
        parts += [os.path.abspath(f), st.st_size, st.st_mtime_ns]
    parts.append(sorted(ict_shape_table().shape_au))
    return digest(*parts)


def _cache_kind(src: _Sources) -> str:
    """The cache kind of one set of files: it names where they are, so a rebuild can prune their stale entries."""
    return f"{CACHE_KIND}-{digest(src.neutral)[:8]}"


def _load_cached(path: Path, key: str) -> IctMeshes:
    """Read meshes written by :func:`_save_cached`; raises if the file is damaged or for other sources."""
    with np.load(path, allow_pickle=False) as z:
        if str(z["key"]) != key:
            raise ValueError("the cache file is for other source files")
        names = [str(s) for s in z["shape_names"]]
        deltas = z["shape_deltas"]
        V = z["vertices"]
        if V.shape != (N_VERTICES, 3) or deltas.shape != (len(names), N_VERTICES, 3):
            raise ValueError(f"vertices {V.shape} and shapes {deltas.shape}, expected ({N_VERTICES}, 3) "
                             f"and ({len(names)}, {N_VERTICES}, 3)")
        neutral = MeshData(str(z["neutral_where"]), V.astype(np.float64), z["faces"].astype(np.int32),
                           z["face_poly"].astype(np.int32), z["face_material"].astype(np.int16),
                           tuple(str(s) for s in z["materials"]))
        return IctMeshes(neutral, {n: np.ascontiguousarray(deltas[i]) for i, n in enumerate(names)},
                         [str(s) for s in z["sources"]], [str(s) for s in z["missing"]],
                         [str(s) for s in z["ignored"]])


def _save_cached(path: str, key: str, m: IctMeshes) -> None:
    """Write the parsed meshes as one .npz at ``path`` (the cache helper makes it atomic)."""
    names = list(m.shapes)
    with open(path, "wb") as fh:
        np.savez(fh, key=np.array(key), vertices=m.neutral.vertices, faces=m.neutral.faces,
                 face_poly=m.neutral.face_poly, face_material=m.neutral.face_material,
                 materials=np.array(m.neutral.materials), neutral_where=np.array(m.neutral.path),
                 shape_names=np.array(names), shape_deltas=np.stack([m.shapes[n] for n in names]),
                 sources=np.array(m.sources), missing=np.array(m.missing, dtype=str),
                 ignored=np.array(m.ignored, dtype=str))


def load_ict_meshes(path: str | os.PathLike, cache: bool = True) -> IctMeshes:
    """Parse (or fetch from the cache) the ICT neutral mesh and expression shapes found at ``path``."""
    src = _find_sources(path)
    if not cache:
        return _parse_sources(src)
    key = _cache_key(src)
    return cached(_cache_kind(src), key, lambda: _parse_sources(src), lambda m, tmp: _save_cached(tmp, key, m),
                  lambda p: _load_cached(p, key), prune=True)


# ----------------------------------------------------------------------------------------------------------
# geometry: eyes, ears, pivot, tongue, parts


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through ``points`` (N, 3): ``(centre (3,), radius)``."""
    P = np.asarray(points, float)
    A = np.c_[2 * P, np.ones(len(P))]
    sol = np.linalg.lstsq(A, (P ** 2).sum(1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def _range(r: tuple[int, int]) -> np.ndarray:
    return np.arange(r[0], r[1] + 1)


def eye_centre(neutral: np.ndarray, side: str) -> np.ndarray:
    """(3,) rotation centre of an eyeball: the least-squares sphere centre of its sclera vertices."""
    return fit_sphere(neutral[_range(SCLERA[side])])[0]


def iris_disk(neutral: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The iris front disk of one eye: ``(centre (3,), unit normal (3,), pupil radius, limbus radius)``.

    The iris mesh is a closed inner eyeball whose front is a flat disk with a hole (the pupil); the
    disk is its vertices within 1.2 mm of the front-most one along the eye's axis.
    """
    c = eye_centre(neutral, side)
    I = neutral[_range(IRIS[side])]
    axis = np.array([0.0, 0.0, 1.0])
    for _ in range(3):  # the disk's centroid defines the axis, the axis the disk
        t = (I - c) @ axis
        disk = I[t > t.max() - 0.12]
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
    ids = _range(SCLERA[side])
    rel = neutral[ids] - centre
    along = rel @ n
    off = np.linalg.norm(rel - np.outer(along, n), axis=1) + np.where(along > 0, 0.0, 1e9)
    return int(ids[np.argmin(off)])


def ear_canal(neutral: np.ndarray, side: str) -> np.ndarray:
    """(3,) entrance of an ear canal: the auricle vertex closest to the midline within the middle half of its height."""
    ids = _range(EARS[side])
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

    ids = _range(GEOMETRIES["gums_tongue"][:2])
    if "jawOpen" not in shapes:
        return np.zeros(0, np.int64)
    jaw = np.linalg.norm(shapes["jawOpen"][ids], axis=1)
    lower = jaw > 0.5 * jaw.max()
    dist, _ = cKDTree(neutral[GEOMETRIES["teeth"][0]:GEOMETRIES["teeth"][1] + 1]).query(neutral[ids])
    return ids[lower & (dist > TONGUE_MIN_TEETH_DISTANCE)]


def _points_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) bool: which points ``xy`` (N, 2) lie inside polygon ``poly`` (M, 2) (even-odd rule)."""
    x, y = xy[:, 0][:, None], xy[:, 1][:, None]
    x0, y0 = poly[:, 0][None, :], poly[:, 1][None, :]
    x1, y1 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / np.where(y1 == y0, 1e-12, y1 - y0) + x0)
    return crosses.sum(axis=1) % 2 == 1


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
    out[cand] = _points_in_polygon(cen[cand, :2], outline)
    return out


def _geometry_of(face_poly: np.ndarray) -> np.ndarray:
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
    geo = _geometry_of(face_poly)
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


# ----------------------------------------------------------------------------------------------------------
# the rig


def _targets(meshes: IctMeshes) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, dict[str, float]]]:
    table = ict_shape_table()
    targets: dict[str, np.ndarray] = {}
    where: dict[str, str] = {}
    for name, au in table.shape_au.items():
        if name not in meshes.shapes:
            continue
        key = au or name
        targets[key] = meshes.shapes[name]
        where[name] = key
    combos = {}
    for au, recipe in table.combinations.items():
        if all(s in meshes.shapes for s in recipe):
            targets[au] = sum(w * meshes.shapes[s].astype(np.float64) for s, w in recipe.items()).astype(np.float32)
            combos[au] = recipe
        else:
            log.warning("ICT: %s not built, shapes %s are missing", au, [s for s in recipe if s not in meshes.shapes])
    return targets, where, combos


def load_ict_rig(path: str | os.PathLike, cache: bool = True) -> Rig:
    """The ICT Face Model Light at ``path`` (folder, neutral OBJ or expression archive) as a Rig."""
    meshes = load_ict_meshes(path, cache=cache)
    N = meshes.neutral.vertices
    fp = ict_fp_map()
    targets, where, combos = _targets(meshes)
    faces, face_part, part_names, counts, dropped = ict_parts(N, meshes.neutral.faces, meshes.neutral.face_poly,
                                                              meshes.shapes, fp)
    table = ict_shape_table()
    excluded = {g: [GEOMETRIES[g][2], GEOMETRIES[g][3]] for g in EXCLUDED_GEOMETRIES}
    rig = Rig(
        name=RIG_NAME,
        neutral=N,
        faces=faces,
        targets=targets,
        fp=dict(fp),
        face_part=face_part,
        part_names=part_names,
        eye_vertices={s: np.arange(SCLERA[s][0], IRIS[s][1] + 1) for s in ("L", "R")},
        eye_centres={s: eye_centre(N, s) for s in ("L", "R")},
        pivot=estimate_pivot(N),
        skin_vertices=_range(FACE_AREA),
        units="cm",
        rig_bank=tuple(t for s_, t in where.items() if table.shape_kind[s_] == "face"),
        meta={
            "source": meshes.sources[0],
            "sources": meshes.sources,
            "loader_version": LOADER_VERSION,
            "ict_shapes": where,  # ICT shape -> the target holding it
            "ict_au_combinations": combos,  # AU target -> {ICT shape: weight}
            "shape_kinds": {where[s]: table.shape_kind[s] for s in where},  # target -> face / gaze / pupil
            "missing_shapes": meshes.missing,
            "ignored_files": meshes.ignored,
            "excluded_polygons": excluded,  # OBJ polygon ranges (inclusive) of the overlays left out of `faces`
            "dropped_triangles": dropped,  # what was left out of `faces` -> triangles (vertices all kept)
            "part_triangles": counts,
            "fp_map": "fapstream/data/ict_fp.yaml",
            "eye_centre_method": "least-squares sphere fit of each sclera (README eyeball ranges)",
            "pivot_method": "midline point 2 cm below and 0.8 cm behind the midpoint of the two ear canals",
        },
    )
    return rig.check()
