"""Generic import: a folder of OBJ/PLY meshes with one topology plus a YAML FP map becomes a :class:`Rig`.

Folder layout::

    myface/
      neutral.obj        the neutral face (another stem if fp.yaml says ``neutral: NAME``)
      AU12_L.obj         expression meshes: each file's stem is the name of its target
      smile.ply          (targets = expression mesh - neutral, at full strength)
      fp.yaml            the FP map (or pass ``fp_map=PATH`` to :func:`load_mesh_dir`)

Every mesh must have the neutral's vertex count, vertex order and faces. OBJ vertices are the ``v``
lines in file order (UV seams do not split them); PLY is read without reordering.

``fp.yaml``::

    fp:                      # FDP id -> 0-based vertex index. QUOTE the ids: YAML reads 2.10 as the
      "2.1": 123             # number 2.1, which is a different point; unquoted ids are refused.
      "3.5": 456             # FAPU need 3.1 3.3 3.5 3.6 9.15 2.2 8.3 8.4 (the import fails without them)
    neutral: rest            # optional: stem of the neutral mesh (default "neutral")
    name: myface             # optional: rig name (default: the folder's name)
    units: cm                # optional: model units (default cm)
    ignore: [draft, old_*]   # optional: stems (fnmatch patterns) in the folder that are not expressions
    parts:                   # optional: part -> vertex indices / [first, last] ranges (inclusive); a
      lips: [[100, 180], 200]  # triangle gets the first listed part holding all three of its vertices.
      teeth: [[300, 420]]    # Without this, OBJ materials (usemtl) named like a part are used; the rest is skin.
    eyes:                    # optional: eyeball vertices per side (L = the face's own left, +x); the
      L: [[500, 620]]        # centre is a least-squares sphere fit unless given:
      R: {vertices: [[621, 741]], centre: [-3.1, 3.6, 8.0]}
    pivot: [0.0, -1.5, 0.3]  # optional head rotation centre (default: FP 7.1's vertex, if mapped)
    skin: [[0, 900]]         # optional: the face-skin vertices errors are measured on (default: all)

Part names: those of :data:`fapstream.face.rig.PART_NAMES`. Every problem (empty folder, unreadable
or malformed file, vertex-count or face mismatch, non-finite coordinates, unknown or unquoted FP ids,
FP vertex out of range, FPs missing for FAPU) is a :class:`BankError` naming the file.
"""

from __future__ import annotations

import fnmatch
import logging
import os
from pathlib import Path

import numpy as np

from ..errors import BankError
from ..face.fpcheck import check_fp_map
from ..face.rig import PART_NAMES, Rig
from ..mpeg4.fapu import REQUIRED_FPS
from ..mpeg4.fdp import FP_IDS
from .meshio import MESH_SUFFIXES, MeshData, read_mesh

log = logging.getLogger(__name__)

FP_FILE = "fp.yaml"
DEFAULT_NEUTRAL = "neutral"
_SECTIONS = {"fp", "neutral", "name", "units", "ignore", "parts", "eyes", "pivot", "skin"}


def _load_yaml(path: Path):
    """Parse the FP-map YAML with the project's bounded reader (size, aliases, UTF-8); keys keep their lines."""
    from ..errors import ConfigError
    from ..util.yamlio import load_yaml, read_text

    try:
        return load_yaml(path, text=read_text(str(path)))
    except ConfigError as e:
        raise BankError(str(e) if str(path) in str(e) else f"{path}: {e}") from None


def _where(path: Path, container, key) -> str:
    f = getattr(container, "line_of", None)
    line = f(key) if f else None
    return f"{path}:{line}" if line else str(path)


def _indices(spec, n: int, where: str, what: str) -> np.ndarray:
    """Vertex indices from a list of ints and [first, last] inclusive ranges; checked against ``n`` vertices."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = [spec]
    if not isinstance(spec, list):
        raise BankError(f"{where}: {what} must be a list of vertex indices and [first, last] ranges, got {spec!r}")
    out = []
    for item in spec:
        if isinstance(item, int) and not isinstance(item, bool):
            out.append(np.array([item]))
        elif (isinstance(item, list) and len(item) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                 for v in item) and item[0] <= item[1]):
            out.append(np.arange(item[0], item[1] + 1))
        else:
            raise BankError(f"{where}: {what}: {item!r} is neither a vertex index nor a [first, last] range")
    idx = np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise BankError(f"{where}: {what} refers to vertex {int(idx.max() if idx.max() >= n else idx.min())}, "
                        f"outside 0..{n - 1} (the neutral mesh has {n} vertices)")
    return idx


def _parse_fp(doc, path: Path, n: int, neutral_file: str) -> dict[str, int]:
    fp = doc.get("fp")
    if not isinstance(fp, dict) or not fp:
        raise BankError(f"{path}: no 'fp:' mapping of FDP ids to vertex indices")
    out = {}
    for key, v in fp.items():
        where = _where(path, fp, key)
        if isinstance(key, (float, int)) and not isinstance(key, bool):
            raise BankError(f"{where}: FP id {key!r} was read by YAML as a number; write it as quoted text "
                            f"(\"{key}\"), since unquoted 2.10 reads as 2.1, a different point")
        pid = str(key).strip()
        if pid not in FP_IDS:
            raise BankError(f"{where}: {pid!r} is not an MPEG-4 FDP feature point id (groups 2-11, e.g. \"9.3\")")
        if isinstance(v, bool) or not isinstance(v, int):
            raise BankError(f"{where}: FP {pid} -> {v!r}: expected a 0-based vertex index")
        if not 0 <= v < n:
            raise BankError(f"{where}: FP {pid} -> vertex {v}, outside 0..{n - 1} ({neutral_file} has {n} vertices)")
        out[pid] = v
    missing = [p for p in REQUIRED_FPS if p not in out]
    if missing:
        raise BankError(f"{path}: the FP map lacks {', '.join(missing)}, needed to measure the FAPU "
                        f"(all of {', '.join(REQUIRED_FPS)} are required)")
    return out


def _mesh_files(folder: Path, ignore: list[str]) -> dict[str, Path]:
    files: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if not p.is_file() or p.suffix.lower() not in MESH_SUFFIXES:
            continue
        if any(fnmatch.fnmatch(p.stem, pat) for pat in ignore):
            continue
        if p.stem in files:
            raise BankError(f"{p}: two meshes are named {p.stem!r} ({files[p.stem].name} and {p.name}); "
                            "a target name must be unique")
        files[p.stem] = p
    return files


def _check_same_topology(mesh: MeshData, neutral: MeshData) -> None:
    if len(mesh.vertices) != len(neutral.vertices):
        raise BankError(f"{mesh.path}: {len(mesh.vertices)} vertices, but the neutral mesh {neutral.path} has "
                        f"{len(neutral.vertices)}: every mesh must share the neutral's topology")
    if mesh.faces.shape != neutral.faces.shape:
        raise BankError(f"{mesh.path}: {len(mesh.faces)} triangles, but the neutral mesh {neutral.path} has "
                        f"{len(neutral.faces)}: every mesh must share the neutral's faces")
    if not np.array_equal(mesh.faces, neutral.faces):
        k = int(np.argmax((mesh.faces != neutral.faces).any(axis=1)))
        raise BankError(f"{mesh.path}: triangle {k} is {mesh.faces[k].tolist()}, the neutral mesh {neutral.path} has "
                        f"{neutral.faces[k].tolist()}: every mesh must share the neutral's faces")


def _parts(doc, path: Path, neutral: MeshData) -> tuple[np.ndarray, tuple[str, ...]]:
    """(T,) part index of each triangle, and the part names."""
    T, n = len(neutral.faces), len(neutral.vertices)
    spec = doc.get("parts")
    if spec is not None:
        if not isinstance(spec, dict):
            raise BankError(f"{_where(path, doc, 'parts')}: 'parts' must map part names to vertex lists")
        names = ["skin"] + [k for k in spec if k != "skin"]
        face_part = np.zeros(T, np.int16)
        assigned = np.zeros(T, bool)
        for name, ids in spec.items():
            where = _where(path, spec, name)
            if name not in PART_NAMES:
                raise BankError(f"{where}: unknown part {name!r}; parts are {', '.join(PART_NAMES)}")
            mask = np.zeros(n, bool)
            mask[_indices(ids, n, where, f"part {name}")] = True
            hit = mask[neutral.faces].all(axis=1) & ~assigned
            face_part[hit] = names.index(name)
            assigned |= hit
        return face_part, tuple(names)
    # OBJ materials named like parts ("teeth", "Skin") give the parts for free
    mats = [m.strip().lower() for m in neutral.materials]
    names = ["skin"] + sorted({m for m in mats if m in PART_NAMES and m != "skin"})
    lut = np.array([names.index(m) if m in names else 0 for m in mats], np.int16)
    return lut[neutral.face_material] if T else np.zeros(0, np.int16), tuple(names)


def _eyes(doc, path: Path, V: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    from .ict import fit_sphere

    spec = doc.get("eyes") or {}
    if not isinstance(spec, dict):
        raise BankError(f"{_where(path, doc, 'eyes')}: 'eyes' must map L / R to eyeball vertices")
    verts, centres = {}, {}
    for side, entry in spec.items():
        where = _where(path, spec, side)
        if side not in ("L", "R"):
            raise BankError(f"{where}: eye side {side!r} must be L (the face's own left, +x) or R")
        centre = None
        if isinstance(entry, dict):
            centre = entry.get("centre", entry.get("center"))
            entry = entry.get("vertices")
        ids = _indices(entry, len(V), where, f"eye {side} vertices")
        if centre is not None:
            c = np.asarray(centre, float)
            if c.shape != (3,) or not np.isfinite(c).all():
                raise BankError(f"{where}: eye {side} centre must be three numbers, got {centre!r}")
        elif len(ids) >= 4:
            c = fit_sphere(V[ids])[0]
        else:
            raise BankError(f"{where}: eye {side}: give at least 4 eyeball vertices or a centre")
        verts[side], centres[side] = ids, c
    return verts, centres


def load_mesh_dir(path: str | os.PathLike, fp_map: str | os.PathLike | None = None) -> Rig:
    """A folder of one-topology OBJ/PLY meshes plus an FP map (see the module docstring) as a Rig."""
    folder = Path(path).expanduser()
    if not folder.is_dir():
        raise BankError(f"{folder}: no such folder of meshes")
    fp_path = Path(fp_map).expanduser() if fp_map is not None else folder / FP_FILE
    if not fp_path.is_file():
        raise BankError(f"{fp_path}: no FP map; put an {FP_FILE} in the folder or pass fp_map=PATH")
    doc = _load_yaml(fp_path)
    if not isinstance(doc, dict):
        raise BankError(f"{fp_path}: expected a mapping with an 'fp:' section, got {type(doc).__name__}")
    unknown = set(doc) - _SECTIONS
    if unknown:
        raise BankError(f"{fp_path}: unknown section(s) {', '.join(sorted(map(str, unknown)))}; "
                        f"known: {', '.join(sorted(_SECTIONS))}")
    ignore = doc.get("ignore") or []
    if not isinstance(ignore, list) or not all(isinstance(s, str) for s in ignore):
        raise BankError(f"{_where(fp_path, doc, 'ignore')}: 'ignore' must be a list of file stems")
    files = _mesh_files(folder, ignore)
    if not files:
        raise BankError(f"{folder}: no meshes ({', '.join(MESH_SUFFIXES)} files) in the folder")
    neutral_name = str(doc.get("neutral", DEFAULT_NEUTRAL))
    if neutral_name not in files:
        raise BankError(f"{folder}: no neutral mesh {neutral_name}.obj/.ply (name another one with "
                        f"'neutral: NAME' in {fp_path.name}); found {', '.join(sorted(files))}")
    neutral = read_mesh(files[neutral_name])
    if not len(neutral.faces):
        raise BankError(f"{neutral.path}: the neutral mesh has no faces")
    V = neutral.vertices
    fp = _parse_fp(doc, fp_path, len(V), neutral.path)
    targets = {}
    for stem, p in files.items():
        if stem == neutral_name:
            continue
        mesh = read_mesh(p)
        _check_same_topology(mesh, neutral)
        targets[stem] = (mesh.vertices - V).astype(np.float32)
    if not targets:
        log.warning("%s: only the neutral mesh, no expression meshes", folder)
    face_part, part_names = _parts(doc, fp_path, neutral)
    eye_vertices, eye_centres = _eyes(doc, fp_path, V)
    pivot = doc.get("pivot")
    if pivot is not None:
        pivot = np.asarray(pivot, float)
        if pivot.shape != (3,) or not np.isfinite(pivot).all():
            raise BankError(f"{_where(fp_path, doc, 'pivot')}: pivot must be three numbers, got {doc['pivot']!r}")
    elif "7.1" in fp:
        pivot = V[fp["7.1"]].copy()
    skin = doc.get("skin")
    skin = None if skin is None else _indices(skin, len(V), _where(fp_path, doc, "skin"), "skin")
    problems = check_fp_map({k: V[v] for k, v in fp.items()}, symmetric=False)
    for msg in problems:
        log.warning("%s: FP map: %s", fp_path, msg)
    rig = Rig(
        name=str(doc.get("name", folder.resolve().name)),
        neutral=V,
        faces=neutral.faces,
        targets=targets,
        fp=fp,
        face_part=face_part,
        part_names=part_names,
        eye_vertices=eye_vertices,
        eye_centres=eye_centres,
        pivot=pivot,
        skin_vertices=skin,
        units=str(doc.get("units", "cm")),
        meta={"source": str(folder), "fp_map": str(fp_path), "neutral_file": neutral.path,
              "target_files": {k: str(files[k]) for k in targets}, "fp_problems": problems},
    )
    try:
        return rig.check()
    except BankError as e:
        raise BankError(f"{folder}: {e}") from None
