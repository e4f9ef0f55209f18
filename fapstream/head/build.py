"""fapstream's own procedural head rig: the default face when no captured expression bank is given.

``build_head_rig()`` generates it from code (a few seconds, deterministic); ``default_rig()`` returns
it cached in memory and on disk (``$FAPSTREAM_CACHE`` or ``~/.cache/fapstream``), keyed by a hash of
the generator's source, so a code change rebuilds it and a damaged cache file is simply rebuilt.

What it is: a stylised adult head in centimetres, MPEG-4 axes (x toward the face's own left, y up,
z out of the face), y = 0 at the pupils and z = 0 at the ear canals. Skin, lids, lips and the mouth bag
are one closed surface (see :mod:`geometry`); eyeballs (sclera, iris, pupil), teeth, tongue and
ears are separate closed meshes. Its shape targets are the action units of :mod:`aus`, made by the
muscle model of :mod:`muscles`; all 84 FDP feature points are mapped (:mod:`fpmap`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import threading
from pathlib import Path

import numpy as np

from ..face.rig import PART_NAMES, Rig
from ..mpeg4.fapu import fapu_from_points
from ..util.cache import cache_file, cached

GENERATOR_VERSION = "1.0"
RIG_NAME = "fapstream-head"
CACHE_KIND = "head"  # cache files are head-KEY.npz (see fapstream.util.cache.cached)
# the generator's modules, by file: a cached rig loads without importing them (and scipy with them)
_SOURCE_FILES = ("sdf.py", "geometry.py", "muscles.py", "fpmap.py")

_lock = threading.Lock()
_memory: dict[str, Rig] = {}


@functools.lru_cache(maxsize=1)
def generator_key() -> str:
    """Hash (hex, 16 chars) of the generator's source code and version: the disk cache's key."""
    from ..face import aus, rig
    from ..util import geometry

    h = hashlib.sha256(GENERATOR_VERSION.encode())
    here = Path(__file__).parent
    for f in [here / name for name in _SOURCE_FILES] + [aus.__file__, rig.__file__, geometry.__file__, __file__]:
        h.update(Path(f).read_bytes())
    return h.hexdigest()[:16]


def cache_path() -> Path:
    """The cache file of the current generator (in :func:`fapstream.util.cache.cache_dir`)."""
    return cache_file(CACHE_KIND, generator_key())


def _skin_vertices(geo, V: np.ndarray) -> np.ndarray:
    """Vertex indices (S,) of the front face skin (the region a bank's errors are measured on)."""
    from . import muscles
    from .geometry import PART_LIST

    vp = np.full(len(V), -1, np.int16)
    vp[geo.F[::-1].ravel()] = np.repeat(geo.part[::-1], 3)
    ok = np.isin(vp, [PART_LIST.index(p) for p in ("skin", "lips", "brows", "lashes")])
    x, y, z = V[:, 0], V[:, 1], V[:, 2]
    front = (z > 4.0) & (y > -11.2) & (y < 8.0) & (np.abs(x) < 6.8)
    ok &= front
    t = muscles.mouth_fields(geo, V)[0]
    ok &= ~(~np.isnan(t) & (t > 1.25))  # not the inner lips and the mouth bag
    for s in ("L", "R"):
        e = geo.eye[s]
        for ids in e["lining"]:
            ok[ids] = False
        ok[e["back"]] = False
    for g in ("ear_L", "ear_R", "landmarks"):
        ok[geo.groups[g]] = False
    return np.nonzero(ok)[0].astype(np.int64)


def build_head_rig() -> Rig:
    """Generate the built-in head rig from scratch (no cache); deterministic."""
    from . import fpmap, geometry, muscles  # noqa: PLC0415 - the generator, only when building
    from .geometry import PART_LIST, build_head_geometry

    geo = build_head_geometry()
    targets = muscles.action_units(geo)
    fp = fpmap.feature_points(geo)
    V = geo.V
    part_index = np.array([PART_NAMES.index(p) for p in PART_LIST], np.int16)
    eye_vertices = {s: np.sort(geo.groups[f"eyeball_{s}"]).astype(np.int64) for s in ("L", "R")}
    eye_centres = {s: np.asarray(geo.eye[s]["centre"], float).copy() for s in ("L", "R")}
    fapu = fapu_from_points({k: V[v] for k, v in fp.items()})
    meta = {
        "generator": "fapstream.head.build",
        "generator_version": GENERATOR_VERSION,
        "generator_key": generator_key(),
        "vertices": int(len(V)),
        "triangles": int(len(geo.F)),
        "targets": len(targets),
        "feature_points": len(fp),
        "fapu": fapu.as_dict(),
        "eye_radius": float(geometry.EYE_RADIUS),
        "lid_rim_radius": float(geometry.RIM_RADIUS),
        "jaw_hinge": [float(v) for v in geometry.JAW_HINGE],
        # contact rules its solves obey (fapstream.face.contact): its lips touch at rest and its lids close to
        # touching, so targets that cross would pass them through each other
        "contact": ["lips", "lids"],
    }
    rig = Rig(
        name=RIG_NAME,
        neutral=np.asarray(V, np.float64),
        faces=np.asarray(geo.F, np.int32),
        targets=targets,
        fp=fp,
        face_part=part_index[geo.part],
        part_names=tuple(PART_NAMES),
        eye_vertices=eye_vertices,
        eye_centres=eye_centres,
        pivot=np.asarray(geometry.PIVOT, float).copy(),
        skin_vertices=_skin_vertices(geo, V),
        units="cm",
        meta=meta,
    )
    return rig.check()


# ----------------------------------------------------------------------------------------------
# Cache
# ----------------------------------------------------------------------------------------------

def _save(rig: Rig, path: str) -> None:
    """Write the rig's arrays as one .npz at ``path`` (the cache helper makes it atomic)."""
    names = list(rig.targets)  # in the rig's own order: a bank's entries, and so every solve, follow it
    arrays = {
        "neutral": rig.neutral, "faces": rig.faces, "face_part": rig.face_part,
        "target_names": np.array(names), "targets": np.stack([rig.targets[n] for n in names]),
        "fp_ids": np.array(list(rig.fp)), "fp_vertices": np.array(list(rig.fp.values()), np.int64),
        "part_names": np.array(rig.part_names), "eye_L": rig.eye_vertices["L"], "eye_R": rig.eye_vertices["R"],
        "centre_L": rig.eye_centres["L"], "centre_R": rig.eye_centres["R"], "pivot": rig.pivot,
        "skin_vertices": rig.skin_vertices,
        "name": np.array(rig.name), "units": np.array(rig.units), "meta": np.array(json.dumps(rig.meta)),
    }
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _load(path: Path) -> Rig:
    """Read a rig written by :func:`_save`; raises if the file is damaged or from another generator."""
    with np.load(path, allow_pickle=False) as z:
        names = [str(n) for n in z["target_names"]]
        T = z["targets"]
        meta = json.loads(str(z["meta"]))
        if meta.get("generator_key") != generator_key():
            raise ValueError("cache file is for another generator")
        rig = Rig(
            name=str(z["name"]), neutral=z["neutral"].astype(np.float64), faces=z["faces"].astype(np.int32),
            targets={n: np.ascontiguousarray(T[i], np.float32) for i, n in enumerate(names)},
            fp={str(k): int(v) for k, v in zip(z["fp_ids"], z["fp_vertices"], strict=True)},
            face_part=z["face_part"].astype(np.int16), part_names=tuple(str(p) for p in z["part_names"]),
            eye_vertices={"L": z["eye_L"].astype(np.int64), "R": z["eye_R"].astype(np.int64)},
            eye_centres={"L": z["centre_L"].astype(float), "R": z["centre_R"].astype(float)},
            pivot=z["pivot"].astype(float), skin_vertices=z["skin_vertices"].astype(np.int64),
            units=str(z["units"]), meta=meta,
        )
    return rig.check()


def _freeze(rig: Rig) -> Rig:
    """Make the shared rig's arrays read-only so no caller can change what the next caller gets."""
    arrays = [rig.neutral, rig.faces, rig.face_part, rig.pivot, rig.skin_vertices,
              *rig.targets.values(), *rig.eye_vertices.values(), *rig.eye_centres.values()]
    for a in arrays:
        a.setflags(write=False)
    return rig


def default_rig(use_disk: bool = True) -> Rig:
    """The built-in head rig, built once per process (and once per generator version on disk).

    Returns the same object on every call; its arrays are read-only (copy them to modify).
    A missing, stale or damaged cache file is rebuilt; failing to write the cache is not an error.
    """
    key = generator_key()
    with _lock:
        if key not in _memory:
            if use_disk:
                # prune: caches of older generators are dead weight
                rig = cached(CACHE_KIND, key, build_head_rig, _save, _load, prune=True)
            else:
                rig = build_head_rig()
            _memory[key] = _freeze(rig)
        return _memory[key]
