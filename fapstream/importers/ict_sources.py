"""ICT-FaceKit files: finding them, reading them, and caching the parsed meshes.

:func:`find_sources` takes what a user who cloned ICT-FaceKit's ``FaceXModel/`` has: the folder with
``generic_neutral_mesh.obj`` and the expression OBJs as loose files, in a subfolder, or packed in
``expressions_obj.tar.xz`` (or a path to the archive itself). Other OBJs there (the 100 ``identity*.obj``
PCA modes of the upstream folder) are ignored. :func:`parse_sources` reads the neutral mesh and each
expression as a displacement (:class:`IctMeshes`), vertices in the upstream ``v``-line order.

Parsing 58 OBJs costs a few seconds, so the parsed meshes are cached (``.npz`` under ``$FAPSTREAM_CACHE``
or ``~/.cache/fapstream``), keyed by the source files' paths, sizes and mtimes and :data:`LOADER_VERSION`
(:func:`cache_key`, :func:`load_cached`, :func:`save_cached`); :func:`fapstream.importers.ict.load_ict_meshes`
puts the steps together. Which files are expressions, and which action unit each is, is the shape table
(:func:`ict_shape_table`, package data).
"""

from __future__ import annotations

import os
import tarfile
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from ..errors import BankError
from ..face.aus import target_names
from ..util.cache import digest
from .meshio import MeshData, parse_obj_faces, parse_obj_vertices, read_obj

LOADER_VERSION = 1  # bump when parsing or the cached arrays change
NEUTRAL_NAME = "generic_neutral_mesh.obj"
ARCHIVE_NAME = "expressions_obj.tar.xz"
N_VERTICES = 26719
N_POLYGONS = 26384
CACHE_KIND = "ict-meshes"  # cache files are ict-meshes-WHERE-KEY.npz (see fapstream.util.cache.cached)


def data_path(name: str) -> Path:
    """A file of the package data (``fapstream/data/NAME``)."""
    return Path(str(resources.files("fapstream") / "data" / name))


SHIPPED = "ict-facekit/ict-facekit.tar.xz"  # the copy in the package: the neutral and the 57 shapes (MIT, SOURCES.md)


def shipped_archive() -> Path:
    """The ICT-FaceKit archive shipped in the package (what the rig word ``ict`` reads)."""
    return data_path(SHIPPED)


# ----------------------------------------------------------------------------------------------------------
# the shape table (package data)


@dataclass(frozen=True)
class ShapeTable:
    """ICT shape -> action unit mapping (``fapstream/data/ict_aus.yaml``)."""

    shape_au: dict[str, str | None]  # ICT shape name -> AU target name, or None (kept under its own name)
    shape_kind: dict[str, str]  # ICT shape name -> "face" | "gaze" | "pupil"
    combinations: dict[str, dict[str, float]]  # AU target -> {ICT shape: weight}


@lru_cache(maxsize=1)
def ict_shape_table() -> ShapeTable:
    """The ICT shape -> action-unit table shipped as ``fapstream/data/ict_aus.yaml``."""
    path = data_path("ict_aus.yaml")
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


# ----------------------------------------------------------------------------------------------------------
# finding and reading the files


@dataclass
class Sources:
    """The ICT files found at a path: what :func:`parse_sources` reads."""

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


def find_sources(path: str | os.PathLike) -> Sources:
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
        return Sources(neu, {}, str(p))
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
    return Sources(str(neutral), loose, archive, ignored)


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


def parse_sources(src: Sources) -> IctMeshes:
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


def cache_key(src: Sources) -> str:
    """The cache key of the parsed sources: their paths, sizes and mtimes, the loader and the shape table."""
    parts = [LOADER_VERSION, src.neutral, src.archive or "", sorted(src.loose.items())]
    for f in src.files():
        st = os.stat(f)
        parts += [os.path.abspath(f), st.st_size, st.st_mtime_ns]
    parts.append(sorted(ict_shape_table().shape_au))
    return digest(*parts)


def cache_kind(src: Sources) -> str:
    """The cache kind of one set of files: it names where they are, so a rebuild can prune their stale entries."""
    return f"{CACHE_KIND}-{digest(src.neutral)[:8]}"


def load_cached(path: Path, key: str) -> IctMeshes:
    """Read meshes written by :func:`save_cached`; raises if the file is damaged or for other sources."""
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


def save_cached(path: str, key: str, m: IctMeshes) -> None:
    """Write the parsed meshes as one .npz at ``path`` (the cache helper makes it atomic)."""
    names = list(m.shapes)
    with open(path, "wb") as fh:
        np.savez(fh, key=np.array(key), vertices=m.neutral.vertices, faces=m.neutral.faces,
                 face_poly=m.neutral.face_poly, face_material=m.neutral.face_material,
                 materials=np.array(m.neutral.materials), neutral_where=np.array(m.neutral.path),
                 shape_names=np.array(names), shape_deltas=np.stack([m.shapes[n] for n in names]),
                 sources=np.array(m.sources), missing=np.array(m.missing, dtype=str),
                 ignored=np.array(m.ignored, dtype=str))
