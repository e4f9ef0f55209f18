"""ICT-FaceKit import: the ICT Face Model Light (neutral mesh + 57 expression OBJs) as a :class:`Rig`.

``load_ict_rig(path)`` takes the folder a user who cloned ICT-FaceKit's ``FaceXModel/`` has (or the
neutral OBJ, or the expression archive). It puts two halves together:

- :mod:`.ict_sources`: finding and reading the files, and the cache of the parsed meshes (parsing 58
  OBJs costs a few seconds; :func:`load_ict_meshes` fetches them from the cache or parses them);
- :mod:`.ict_anatomy`: where the parts are (geometries, eyes, ears, pivot, tongue, lips) and the FP map.

What the rig holds, and why:

- vertices in the upstream ``v``-line order (26,719): the landmark ids, the FP map and every expression
  share that order (UV-seam splitting loaders give 28,911 vertices and break all three);
- targets: the shapes mapped to action units by ``fapstream/data/ict_aus.yaml`` (``AU12_L`` ...), AUs ICT
  has no single shape for as weighted sums (AU23, AU24, AU25, AU27, AU28), and every other shape under
  its ICT name (``eyeLookUp_L``, ``mouthClose``, ...), so a rig bank can use all of them;
- FP map: ``fapstream/data/ict_fp.yaml``; parts, eye centres and pivot: :mod:`.ict_anatomy` (the
  overlay meshes and lower lash cards are left out of ``faces``, all vertices stay, so indices are
  unchanged; ``meta["dropped_triangles"]`` counts them);
- units cm, MPEG-4 axes (y up, z out of the face, x toward the face's left): ICT's own axes, checked
  by tests/test_ict.py (nose in front, left eyeball at +x, eye separation about 6.6 cm).

The names of both halves are importable from here.
"""

from __future__ import annotations

import logging
import os

import numpy as np

from ..face.rig import Rig
from ..util.cache import cached
from .ict_anatomy import (
    EARS,
    EXCLUDED_GEOMETRIES,
    FACE_AREA,
    GEOMETRIES,
    IRIS,
    OUTER_LIP_FPS,
    PART_ORDER,
    PIVOT_FROM_EAR_CANALS,
    SCLERA,
    TONGUE_MIN_TEETH_DISTANCE,
    ear_canal,
    estimate_pivot,
    eye_centre,
    fit_sphere,
    geometry_of,
    ict_fp_map,
    ict_parts,
    iris_disk,
    lip_triangles,
    lower_lash_triangles,
    pupil_vertex,
    tongue_vertices,
    vertex_range,
)
from .ict_sources import (
    ARCHIVE_NAME,
    CACHE_KIND,
    LOADER_VERSION,
    N_POLYGONS,
    N_VERTICES,
    NEUTRAL_NAME,
    IctMeshes,
    ShapeTable,
    Sources,
    cache_key,
    cache_kind,
    find_sources,
    ict_shape_table,
    load_cached,
    parse_sources,
    save_cached,
    shipped_archive,
)

__all__ = ["ARCHIVE_NAME", "CACHE_KIND", "EARS", "EXCLUDED_GEOMETRIES", "FACE_AREA", "GEOMETRIES", "IRIS",
           "LOADER_VERSION", "NEUTRAL_NAME", "N_POLYGONS", "N_VERTICES", "OUTER_LIP_FPS", "PART_ORDER",
           "PIVOT_FROM_EAR_CANALS", "RIG_NAME", "SCLERA", "TONGUE_MIN_TEETH_DISTANCE", "IctMeshes", "ShapeTable",
           "Sources", "cache_key", "cache_kind", "ear_canal", "estimate_pivot", "eye_centre", "find_sources",
           "fit_sphere", "geometry_of", "ict_fp_map", "ict_parts", "ict_shape_table", "iris_disk", "lip_triangles",
           "load_cached", "load_ict_meshes", "load_ict_rig", "lower_lash_triangles", "parse_sources",
           "pupil_vertex", "save_cached", "shipped_archive", "tongue_vertices", "vertex_range"]

log = logging.getLogger(__name__)

RIG_NAME = "ict-facekit"

def load_ict_meshes(path: str | os.PathLike, cache: bool = True) -> IctMeshes:
    """Parse (or fetch from the cache) the ICT neutral mesh and expression shapes found at ``path``."""
    src = find_sources(path)  # the steps are looked up in this module, so a test's patched step is the one run
    if not cache:
        return parse_sources(src)
    key = cache_key(src)
    return cached(cache_kind(src), key, lambda: parse_sources(src), lambda m, tmp: save_cached(tmp, key, m),
                  lambda p: load_cached(p, key), prune=True)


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
        skin_vertices=vertex_range(FACE_AREA),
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
