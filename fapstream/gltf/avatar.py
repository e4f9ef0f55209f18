"""A clip played on an avatar bank, written as the avatar itself: the source file plus one animation.

A bank built from a glTF or VRM avatar (:mod:`fapstream.importers.avatar`; its rig's metadata is the bank's
``meta["rig_meta"]``) keeps the path of its file. :func:`write_avatar_clip` (what :func:`~.writer.write_gltf`
does for such a bank) writes that file's JSON and binary data unchanged — meshes, materials, textures, images,
skins, skeleton, extensions (``VRM``, ``VRMC_*``), extras, its own animations — plus buffer views, accessors and
one animation ``fapstream``, appended:

- **morph weights**, one channel per node that shows the face mesh, in the file's own targets and order: a bank
  entry's recipe (one target for a rig bank, named by its file name or its ARKit alias) says which targets it
  moves; targets the bank lacks stay 0. Other meshes whose targets the rig joined to a face target by name (the
  teeth's ``jawOpen``) get that target's weight on their nodes, so the whole rig moves as the player's mesh does;
- **rotations** (FAPs 48-50, 23-26) of the bones the importer found (``meta["bones"]``: VRM humanoid or nodes
  named like Head/LeftEye/RightEye). The player's rigid motion (its head rotation about the pivot, each eye's
  about its centre after the eye thrust, in rig axes) is taken to the file's world through ``rig_to_file`` and
  put on each bone on top of its rest pose: the bone's new local transform is the one that puts it where that
  motion puts it, so an eye bone under the head bone turns with it. A bone whose origin is not the centre the
  player turns about (an eye bone off the eyeball's fitted centre, an eye mesh node used as the bone) also gets
  a ``translation`` channel (only where that moves it by more than :data:`STILL` of the face's size);
- **no head bone**: the head rotation goes on the rig's top-level nodes — every node showing a mesh of the rig
  that has no such node above it (for a skinned mesh, which follows its joints and not its node, the skin's
  root joints) — turned about the rig's pivot like the player's head. That is the player's rigid head turn,
  but whole: the file has no neck to ease it into. No eye bones: the eyes stay still (a warning says so);
- ``asset.extras.fapstream`` holds what the clip was made from (``asset.generator`` stays the avatar's).

A node the animation turns that the file gives as a ``matrix`` is rewritten as the same translation, rotation
and scale (glTF does not animate matrices); every other object is left as it is.

The output's container is the output's: a ``.glb`` (what a ``.vrm`` is) or a ``.gltf`` with ``NAME.bin``. Its one
buffer (the BIN chunk, the ``.bin``) holds the input's buffers one after the other, each from a 4-byte boundary
(a ``.glb`` carries one; a file or ``data:`` URI beside a ``.gltf`` input is not where the output is), then the
new data; the buffer views say where their bytes now start, and hold the same bytes.

**Weights only** (``weights_only``): the file is the animation for the user's own avatar file: the same nodes
(index, name, hierarchy, rest transforms, the driven ones as TRS), the same scenes, and every mesh as a stub
with the same primitives and targets (one 3-vertex triangle per primitive, every target one zero accessor,
``extras.targetNames`` kept), no skins, materials, textures, images or extensions. Viewers name objects from
nodes, meshes and primitives, so its animation binds to the avatar's by node index or by name (three.js).

**The avatar file must be the bank's**: it is read again (:func:`check_avatar_source`) and must give the same
vertices, primitives, target names and entry shapes as the bank holds; a moved, missing or edited file is one
line naming it. Bank entries with region-split weights cannot be one target weight each and are refused.

**One frame at a time** (the live viewer, :mod:`fapstream.live`): :func:`target_mix` is the same mapping from entry
weights to each mesh's own targets as one matrix a mesh, :class:`AvatarPoser` the same bone poses for one frame's
angles, and :func:`avatar_glb` a ``.gltf`` avatar packed as one ``.glb`` (buffers and image files in its BIN chunk).
"""

from __future__ import annotations

import copy
import json
import logging
import os
import struct
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..bank.bank import Bank
from ..errors import BankError, ConfigError
from ..face.pose import eye_rotation, rotation_matrix
from ..util.atomic import atomic_path, atomic_paths
from ..util.text import short_repr
from .skin import EYE_SIDES, quaternion, quaternion_matrix

log = logging.getLogger(__name__)

ANIMATION_NAME = "fapstream"
STILL = 1e-6  # a driven node's translation channel is left out when it moves less than this share of the face size
SAME = 1e-6  # the re-read avatar matches the bank to this share of the face size
FLOAT, ARRAY_BUFFER = 5126, 34962
EYE_ROLES = {"L": "leftEye", "R": "rightEye"}
_DROP_WEIGHTS_ONLY = ("materials", "textures", "images", "samplers", "skins", "cameras", "extensions",
                      "extensionsUsed", "extensionsRequired", "animations", "buffers", "bufferViews", "accessors")


def avatar_meta(bank: Bank) -> dict | None:
    """The avatar rig's metadata of ``bank`` (``meta["rig_meta"]`` of a bank built from a glTF/VRM file), or None."""
    meta = bank.meta.get("rig_meta") if isinstance(bank.meta, dict) else None
    if not isinstance(meta, dict) or meta.get("format") not in ("gltf", "vrm"):
        return None
    if not all(k in meta for k in ("source", "primitives", "targets", "rig_to_file", "face_mesh")):
        return None
    return meta


def rig_to_file(bank: Bank) -> np.ndarray | None:
    """(4, 4) the matrix taking ``bank``'s coordinates to its avatar file's world, or None for other banks."""
    meta = avatar_meta(bank)
    return None if meta is None else np.asarray(meta["rig_to_file"], float)


def _face_size(bank: Bank, meta: dict) -> float:
    n = sum(p["count"] for p in meta["primitives"] if p["mesh"] == meta["face_mesh"])
    return float(np.linalg.norm(np.ptp(bank.neutral[:max(n, 1)], axis=0))) or 1.0


# ----------------------------------------------------------------------------------------------------------
# the source file, read again


def check_avatar_source(bank: Bank):
    """The avatar file of ``bank`` read again (a :class:`~fapstream.importers.avatar.GltfDocument`), after checking
    it is the one the bank was built from; BankError naming it if it moved or changed."""
    from ..importers.avatar import GltfDocument, load_avatar_rig

    meta = avatar_meta(bank)
    source = os.fspath(meta["source"])
    if not os.path.isfile(source):
        raise BankError(f"{source}: no such avatar file; bank {short_repr(bank.name)} was built from it (moved or "
                        "deleted? rebuild the bank from the file where it is now)")
    # checked once per version of the file: an output's check before solving and its write after use one load
    st = os.stat(source)
    stamp = (source, st.st_size, st.st_mtime_ns)
    if bank.__dict__.get("_avatar_checked") == stamp:
        return GltfDocument(source)
    changed = f"{source}: the avatar file changed since bank {short_repr(bank.name)} was built from it"
    fp = {p: int(v) for p, v in zip(bank.fp_ids, bank.fp_vertex, strict=True)}
    quiet = logging.getLogger(load_avatar_rig.__module__)
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # its warnings were shown when the bank was built
    try:
        rig = load_avatar_rig(source, fp_map=fp)
    except BankError as e:
        raise BankError(f"{changed} and no longer loads as it did ({e})") from None
    finally:
        quiet.setLevel(level)
    what = _difference(rig, bank, meta)
    if what:
        raise BankError(f"{changed} ({what}); rebuild the bank from it")
    bank.__dict__["_avatar_checked"] = stamp
    return GltfDocument(source)


def _difference(rig, bank: Bank, meta: dict) -> str | None:
    """How the avatar rig read now differs from the one ``bank`` was built from, or None."""
    if rig.meta.get("primitives") != meta["primitives"]:
        return "its meshes, primitives or vertex counts differ"
    if [(t["index"], t["name"]) for t in rig.meta.get("targets", [])] != [(t["index"], t["name"])
                                                                          for t in meta["targets"]]:
        return "its face targets differ"
    tol = SAME * _face_size(bank, meta)
    if rig.neutral.shape != bank.neutral.shape or np.abs(rig.neutral - bank.neutral).max() > tol:
        return "its vertices moved"
    for k, label in enumerate(bank.labels):
        recipe = bank.recipes.get(label, {label: 1.0})
        if any(t not in rig.targets for t in recipe):
            return f"entry {short_repr(label)} names a target the file no longer has"
        if np.abs(sum(w * rig.targets[t].astype(np.float64) for t, w in recipe.items()) - bank.disp[k]).max() > tol:
            return f"its target for entry {short_repr(label)} changed shape"
    return None


# ----------------------------------------------------------------------------------------------------------
# which weight goes where


def _canonical(name) -> str | None:
    from ..arkit.names import canonical, split_side

    return None if not isinstance(name, str) or split_side(name) else canonical(name)


def _vrm_binds(doc: dict) -> dict[tuple[int, int], list[str]]:
    """(mesh, target) -> the names of the VRM expressions binding that one target of the mesh (custom first), as
    the importer reads them."""
    ext = doc.get("extensions") if isinstance(doc.get("extensions"), dict) else {}
    nodes = doc.get("nodes", [])
    binds: list[tuple[object, list]] = []
    if isinstance(ext.get("VRMC_vrm"), dict):
        exprs = _d(ext["VRMC_vrm"].get("expressions"))
        for group in ("custom", "preset"):
            for name, e in _d(exprs.get(group)).items():
                pairs = [(nodes[b["node"]].get("mesh"), b.get("index")) for b in _l(_d(e).get("morphTargetBinds"))
                         if isinstance(b, dict) and isinstance(b.get("node"), int) and 0 <= b["node"] < len(nodes)]
                binds.append((name, pairs))
    elif isinstance(ext.get("VRM"), dict):
        for grp in _l(_d(ext["VRM"].get("blendShapeMaster")).get("blendShapeGroups")):
            grp = _d(grp)
            binds.append((grp.get("name") or grp.get("presetName"),
                          [(_d(b).get("mesh"), _d(b).get("index")) for b in _l(grp.get("binds"))]))
    out: dict[tuple[int, int], list[str]] = {}
    for name, pairs in binds:
        meshes = [m for m, _ in pairs]
        for m, t in pairs:
            if isinstance(name, str) and name and isinstance(m, int) and isinstance(t, int) and meshes.count(m) == 1:
                out.setdefault((m, t), []).append(name)
    return out


def _d(v) -> dict:
    return v if isinstance(v, dict) else {}


def _l(v) -> list:
    return v if isinstance(v, list) else []


def _target_keys(doc: dict, m: int, vrm: dict) -> list[set[str]]:
    """The names a mesh's targets answer to, as the importer names them: the file's name (``extras.targetNames``,
    else a VRM expression's, else ``target_N``) and its canonical ARKit name."""
    mesh = doc["meshes"][m]
    prims = _l(mesh.get("primitives"))
    n = len(_l(_d(prims[0]).get("targets"))) if prims else 0
    listed = _d(mesh.get("extras")).get("targetNames")
    if listed is None and prims:
        listed = _d(_d(prims[0]).get("extras")).get("targetNames")
    listed = listed if isinstance(listed, list) else None
    out = []
    for t in range(n):
        own = listed[t] if listed is not None and t < len(listed) and isinstance(listed[t], str) and listed[t] \
            else None
        bound = vrm.get((m, t), [])
        name = own or next((b for b in bound if _canonical(b)), bound[0] if bound else None) or f"target_{t}"
        c = next((c for c in map(_canonical, ([own] if own else []) + bound) if c), None)
        out.append({name} | ({c} if c else set()))
    return out


def _target_sources(doc: dict, meta: dict, bank: Bank) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """What moves each target: the face's (K, its targets) mix of the bank's entries, and for each other rig mesh
    whose targets join face targets by name, (its targets,) the face target each one copies (-1: none)."""
    face = meta["face_mesh"]
    table = meta["targets"]
    n_face = len(_l(_d(_l(doc["meshes"][face].get("primitives"))[0]).get("targets")))
    index = {}
    for row in table:
        index.setdefault(row["name"], row["index"])
        if row.get("canonical"):
            index.setdefault(row["canonical"], row["index"])
    mix = np.zeros((bank.K, n_face))
    for k, label in enumerate(bank.labels):
        for target, w in bank.recipes.get(label, {label: 1.0}).items():
            if target not in index:
                raise BankError(f"{meta['source']}: bank {short_repr(bank.name)} entry {short_repr(label)} moves "
                                f"target {short_repr(target)}, which the face mesh does not have")
            mix[k, index[target]] += w
    copies = {}
    keys = [{row["name"]} | ({row["canonical"]} if row.get("canonical") else set()) for row in table]
    vrm = _vrm_binds(doc)
    for m in dict.fromkeys(p["mesh"] for p in meta["primitives"]):
        if m == face:
            continue
        own = _target_keys(doc, m, vrm)
        pairs = [(s, next((r for r, k in enumerate(keys) if k & ks), None)) for s, ks in enumerate(own)]
        carried = {r for _, r in pairs if r is not None}
        expected = {r for r, row in enumerate(table) if m in row.get("meshes", [])}
        if carried != expected:
            raise BankError(f"{meta['source']}: mesh {m}: its targets do not join the face's as they did when bank "
                            f"{short_repr(bank.name)} was built")
        if carried:
            copies[m] = np.array([table[r]["index"] if r is not None else -1 for _, r in pairs], np.int64)
    return mix, copies


def _mesh_weights(doc: dict, meta: dict, bank: Bank, weights: np.ndarray) -> dict[int, np.ndarray]:
    """mesh -> (F, its targets) float32 weights: the face's from the bank's entries, the other rig meshes' from
    the face targets they join; meshes no weight moves are left out."""
    mix, copies = _target_sources(doc, meta, bank)
    face_w = (np.asarray(weights, np.float64) @ mix).astype(np.float32)  # (F, targets)
    out = {meta["face_mesh"]: face_w}
    for m, cols in copies.items():
        w = np.zeros((len(face_w), len(cols)), np.float32)
        w[:, cols >= 0] = face_w[:, cols[cols >= 0]]
        out[m] = w
    return out


def target_mix(doc: dict, bank: Bank) -> dict[int, np.ndarray]:
    """mesh -> (K, its targets) the linear map from ``bank``'s entry weights to the weights of that mesh's own morph
    targets in the avatar file ``doc`` (the bank's): what :func:`write_avatar_clip` animates, as one matrix a mesh
    (the face's, and each other rig mesh whose targets join the face's)."""
    meta = avatar_meta(bank)
    mix, copies = _target_sources(doc, meta, bank)
    out = {meta["face_mesh"]: mix}
    for m, cols in copies.items():
        out[m] = np.where(cols >= 0, mix[:, np.maximum(cols, 0)], 0.0)
    return out


# ----------------------------------------------------------------------------------------------------------
# nodes: rest transforms, the driven ones, their poses


def _trs(node: dict, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation, rotation xyzw, scale) of a node: its own, or decomposed from its matrix."""
    if node.get("matrix") is None:
        return (np.asarray(node.get("translation", [0, 0, 0]), float), np.asarray(node.get("rotation", [0, 0, 0, 1]),
                float), np.asarray(node.get("scale", [1, 1, 1]), float))
    m = np.asarray(node["matrix"], float).reshape(4, 4).T
    s = np.linalg.norm(m[:3, :3], axis=0)
    if np.linalg.det(m[:3, :3]) < 0:
        s[0] = -s[0]
    r = m[:3, :3] / np.where(s == 0, 1.0, s)
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6):
        raise ConfigError(f"{where}: its matrix has a shear, so it cannot be animated as translation, rotation and "
                          "scale")
    return m[:3, 3].copy(), quaternion(r), s


def _matrix(t, q, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix(q) * s
    m[:3, 3] = t
    return m


class _Nodes:
    """The node tree: parents, rest local and world matrices."""

    def __init__(self, doc: dict, source: str):
        nodes = doc.get("nodes", [])
        self.source = source
        self.parent = {c: k for k, n in enumerate(nodes) for c in _l(n.get("children"))}
        self.trs = [_trs(n, f"{source}: node {k} {short_repr(n.get('name', ''))}") if n.get("matrix") is None
                    else None for k, n in enumerate(nodes)]
        self.local = [_matrix(*t) if t is not None else np.asarray(n["matrix"], float).reshape(4, 4).T
                      for t, n in zip(self.trs, nodes, strict=True)]
        self.world: dict[int, np.ndarray] = {}
        for k in range(len(nodes)):
            self._world(k)

    def _world(self, k: int) -> np.ndarray:
        if k not in self.world:  # the importer refused cycles, so this ends
            p = self.parent.get(k)
            self.world[k] = (self._world(p) if p is not None else np.eye(4)) @ self.local[k]
        return self.world[k]

    def posed(self, k: int, motions: dict, f: int, memo: dict) -> np.ndarray:
        """The world matrix of node ``k`` in frame ``f`` when each node of ``motions`` is moved by its motion."""
        if k not in memo:
            if k in motions:
                memo[k] = motions[k][f] @ self.world[k]
            else:
                p = self.parent.get(k)
                memo[k] = (self.posed(p, motions, f, memo) if p is not None else np.eye(4)) @ self.local[k]
        return memo[k]

    def parent_world(self, k: int) -> np.ndarray:
        """The rest world matrix of node ``k``'s parent (identity for a root)."""
        p = self.parent.get(k)
        return self.world[p] if p is not None else np.eye(4)

    def ancestors(self, k: int) -> list[int]:
        out = []
        while k in self.parent:
            k = self.parent[k]
            out.append(k)
        return out


def _driven(doc: dict, meta: dict, bank: Bank, nodes: _Nodes, anim) -> dict[int, dict]:
    """node -> {"head": bool, "eye": side or None}: the nodes the clip turns (see the module docstring)."""
    eyes = {side: bool(np.any(anim.eyes[:, row]) or np.any(anim.thrust[:, row]))
            for row, side in enumerate(EYE_SIDES)}
    return _driven_nodes(doc, meta, bank, nodes, bool(np.any(anim.head)), eyes)


def _driven_nodes(doc: dict, meta: dict, bank: Bank, nodes: _Nodes, head: bool, eyes: dict[str, bool]
                  ) -> dict[int, dict]:
    """node -> {"head": bool, "eye": side or None}: the nodes turned when the head turns (``head``) and each eye
    turns or thrusts (``eyes``, side -> bool)."""
    bones = _d(meta.get("bones"))
    out: dict[int, dict] = {}
    if head:
        if "head" in bones:
            out[bones["head"]["node"]] = {"head": True, "eye": None}
        else:
            out.update({k: {"head": True, "eye": None} for k in _top_level(doc, meta, nodes)})
            log.info("%s: no head bone: the head rotation turns node(s) %s about the pivot", meta["source"],
                     ", ".join(map(str, out)))
    heads = set(out)
    for side in EYE_SIDES:
        if side not in bank.eye_vertices:
            continue
        bone = bones.get(EYE_ROLES[side])
        if bone is None:
            if eyes.get(side):
                log.warning("%s: no %s bone: the eye turns are left out (the eye stays still)", meta["source"],
                            EYE_ROLES[side])
            continue
        k = bone["node"]
        # a still eye is driven too when no turning head node carries it (the player's head turn moves it)
        if eyes.get(side) or (heads and k not in heads and not heads & set(nodes.ancestors(k))):
            out.setdefault(k, {"head": False, "eye": None})["eye"] = side
    return out


def _top_level(doc: dict, meta: dict, nodes: _Nodes) -> list[int]:
    """The highest nodes that move the rig's meshes: their mesh nodes, a skinned one's root joints instead."""
    movers = set()
    for k in dict.fromkeys(p["node"] for p in meta["primitives"]):
        skin = doc["nodes"][k].get("skin")
        if skin is None:
            movers.add(k)
        else:
            joints = set(_l(doc["skins"][skin].get("joints")))
            movers |= {j for j in joints if nodes.parent.get(j) not in joints}
    return sorted(k for k in movers if not movers & set(nodes.ancestors(k)))


def _motions(bank: Bank, anim, A: np.ndarray, driven: dict) -> dict[int, np.ndarray]:
    """node -> (F, 4, 4) the rigid motion in the file's world the player gives what the node carries."""
    inv = np.linalg.inv(A)
    F = len(anim.head)

    def about(R, c):  # (4, 4) rotation R about point c, in rig axes
        m = np.eye(4)
        m[:3, :3] = R
        m[:3, 3] = c - R @ c
        return m

    head = np.stack([about(rotation_matrix(*anim.head[f]), bank.head_pivot) for f in range(F)])
    eyes = {}
    for row, side in enumerate(EYE_SIDES):
        if side in bank.eye_centres:
            c = np.asarray(bank.eye_centres[side], float)
            e = np.zeros((F, 4, 4))
            for f in range(F):
                Re = eye_rotation(anim.eyes[f, row, 0], anim.eyes[f, row, 1])
                e[f] = about(Re, c)
                e[f, :3, 3] += Re[:, 2] * float(anim.thrust[f, row])  # thrust along z before the turn
            eyes[side] = e
    out = {}
    for k, d in driven.items():
        m = head if (d["head"] or d["eye"]) else np.tile(np.eye(4), (F, 1, 1))
        if d["eye"]:
            m = m @ eyes[d["eye"]]  # the eye turns, then the head carries it
        out[k] = A @ m @ inv
    return out


def _poses(nodes: _Nodes, motions: dict, size: float, source: str, names) -> dict[int, dict]:
    """node -> {"translation": (F, 3) or None, "rotation": (F, 4)}: local transforms putting each driven node where
    its motion puts it, under its (maybe driven) parents."""
    F = len(next(iter(motions.values())))
    rest_trs = {k: nodes.trs[k] or _trs({"matrix": list(nodes.local[k].T.ravel())}, f"{source}: node {k}")
                for k in motions}
    out = {k: {"translation": np.zeros((F, 3)), "rotation": np.zeros((F, 4))} for k in motions}
    for f in range(F):
        posed: dict[int, np.ndarray] = {}
        for k in motions:
            p = nodes.parent.get(k)
            here = nodes.posed(k, motions, f, posed)
            local = np.linalg.solve(nodes.posed(p, motions, f, posed), here) if p is not None else here
            s = rest_trs[k][2]
            r = local[:3, :3] / s
            if not np.allclose(r.T @ r, np.eye(3), atol=1e-6):
                raise ConfigError(f"{source}: node {k} {short_repr(names[k])}: a parent's non-uniform scale keeps "
                                  "its turn from being a rotation of the node; expected uniform scales above it")
            q = quaternion(r)
            if f and q @ out[k]["rotation"][f - 1] < 0:
                q = -q  # the short way between keyframes
            out[k]["rotation"][f] = q
            out[k]["translation"][f] = local[:3, 3]
    for k, pose in out.items():
        scale = abs(np.linalg.det(nodes.parent_world(k)[:3, :3])) ** (1 / 3) or 1.0
        if np.abs(pose["translation"] - rest_trs[k][0]).max() <= STILL * size / scale:
            pose["translation"] = None
    return out


class AvatarPoser:
    """An avatar bank's file driven one frame at a time, as :func:`write_avatar_clip` drives it (the live viewer's):
    :attr:`mix` (mesh -> (K, its targets): :func:`target_mix`), :attr:`nodes` (the nodes a head or eye turn moves:
    the head and eye bones, or the rig's top-level nodes without a head bone) and :meth:`pose` (their local
    transforms for one frame's FAP angles). The file is checked to be the bank's (:func:`check_avatar_source`)."""

    def __init__(self, bank: Bank, document=None):
        meta = avatar_meta(bank)
        if meta is None:
            raise ConfigError(f"bank {short_repr(bank.name)} was not built from a glTF or VRM avatar file")
        g = document if document is not None else check_avatar_source(bank)
        self.bank, self.source = bank, g.path
        self.rig_to_file = np.asarray(meta["rig_to_file"], float)
        self.mix = target_mix(g.doc, bank)
        self._tree = _Nodes(g.doc, g.path)
        self._size = _face_size(bank, meta)
        self._names = [n.get("name", "") for n in g.doc.get("nodes", [])]
        self._driven = _driven_nodes(g.doc, meta, bank, self._tree, True, {side: True for side in EYE_SIDES})
        self.nodes = tuple(self._driven)

    def pose(self, head, eyes, thrust) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
        """node -> (rotation xyzw, translation or None where it stays at rest) of :attr:`nodes` in one frame: head
        (3,) pitch, yaw, roll; eyes (2, 2) [left, right] x [yaw, pitch]; thrust (2,), as the player's FAP angles."""
        if not self._driven:
            return {}
        frame = _Frame(np.asarray(head, float).reshape(1, 3), np.asarray(eyes, float).reshape(1, 2, 2),
                       np.asarray(thrust, float).reshape(1, 2))
        motions = _motions(self.bank, frame, self.rig_to_file, self._driven)
        poses = _poses(self._tree, motions, self._size, self.source, self._names)
        return {k: (p["rotation"][0], None if p["translation"] is None else p["translation"][0])
                for k, p in poses.items()}


@dataclass(frozen=True)
class _Frame:
    """One frame's FAP angles, shaped as an animation's (frames first)."""

    head: np.ndarray
    eyes: np.ndarray
    thrust: np.ndarray


def avatar_glb(path: str | os.PathLike) -> bytes:
    """The ``.gltf`` avatar at ``path`` as one ``.glb`` (what a viewer loads from one address): its JSON unchanged but
    for its buffers packed into the BIN chunk (:func:`_one_buffer`) and its image files put in buffer views; BankError
    naming the file or the missing part. A ``.glb`` or ``.vrm`` file is already one: its own bytes."""
    from ..importers.avatar import GltfDocument

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise BankError(f"{path}: no such avatar file")
    g = GltfDocument(path)
    if g.bin is not None:
        with open(path, "rb") as fh:
            return fh.read()
    doc = copy.deepcopy(g.doc)
    pieces = _one_buffer(g, doc)
    size = doc["buffers"][0]["byteLength"]
    for i, image in enumerate(_l(doc.get("images"))):
        uri = _d(image).get("uri")
        if not isinstance(uri, str) or uri.startswith("data:"):
            continue
        data = _image_file(path, i, uri)
        pad = (-size) % 4
        pieces.append(b"\0" * pad)
        doc.setdefault("bufferViews", []).append({"buffer": 0, "byteOffset": size + pad, "byteLength": len(data)})
        pieces.append(data)
        size += pad + len(data)
        image.pop("uri")
        image["bufferView"] = len(doc["bufferViews"]) - 1
        image.setdefault("mimeType", _image_type(path, i, data))
    doc["buffers"][0]["byteLength"] = size
    try:
        text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    except ValueError:
        raise BankError(f"{path}: its JSON holds NaN or Infinity numbers, which a .glb cannot hold") from None
    return b"".join(_glb_parts(text, pieces, size))


_IMAGE_MAGIC = ((b"\x89PNG", "image/png"), (b"\xff\xd8\xff", "image/jpeg"), (b"RIFF", "image/webp"),
                (b"\xabKTX 20", "image/ktx2"))


def _image_type(path: str, i: int, data: bytes) -> str:
    """The MIME type of image ``i``'s bytes, from their first bytes; BankError for a format glTF does not name."""
    for magic, kind in _IMAGE_MAGIC:
        if data.startswith(magic) and (kind != "image/webp" or data[8:12] == b"WEBP"):
            return kind
    raise BankError(f"{path}: image {i}: its file starts {data[:8]!r}, not a PNG, JPEG, WebP or KTX2 image")


def _image_file(path: str, i: int, uri: str) -> bytes:
    """The bytes of image ``i``'s file ``uri``, relative to the glTF file at ``path`` (nothing outside that)."""
    import urllib.parse

    parsed = urllib.parse.urlsplit(uri)
    rel = urllib.parse.unquote(parsed.path)
    if parsed.scheme or parsed.netloc or os.path.isabs(rel):
        raise BankError(f"{path}: image {i}: uri {short_repr(uri)}: expected a relative file path or a data: URI")
    file = os.path.join(os.path.dirname(path), rel)
    if not os.path.isfile(file):
        raise BankError(f"{path}: image {i}: its file {short_repr(uri)} is missing (looked for {file})")
    with open(file, "rb") as fh:
        return fh.read()


# ----------------------------------------------------------------------------------------------------------
# writing


class _Buffer:
    """New binary data appended after ``base`` bytes, 4-byte aligned, behind new buffer views and accessors."""

    def __init__(self, doc: dict, base: int):
        from .writer import MAX_BUFFER_BYTES

        self.doc, self.base, self.limit = doc, base, MAX_BUFFER_BYTES
        self.size = base + (-base) % 4
        self.chunks = [b"\0" * (self.size - base)]

    def accessor(self, a: np.ndarray, kind: str, bounds: bool = False) -> int:
        a = np.ascontiguousarray(a, np.float32)
        data = a.astype("<f4").tobytes()
        if self.size + len(data) > self.limit:
            raise ConfigError(f"the glTF asset's buffer would exceed {self.limit / (1 << 30):g} GiB")
        self.doc.setdefault("bufferViews", []).append({"buffer": 0, "byteOffset": self.size, "byteLength": len(data)})
        self.chunks.append(data)
        self.size += len(data)
        acc = {"bufferView": len(self.doc["bufferViews"]) - 1, "componentType": FLOAT, "count": len(a), "type": kind}
        if bounds:
            flat = a.reshape(len(a), -1).astype(np.float64)
            acc["min"], acc["max"] = [float(v) for v in flat.min(0)], [float(v) for v in flat.max(0)]
        self.doc.setdefault("accessors", []).append(acc)
        self.size += (-self.size) % 4
        self.chunks.append(b"\0" * ((-len(data)) % 4))
        return len(self.doc["accessors"]) - 1

    def zero(self, count: int) -> int:
        """A VEC3 accessor of zeros with no bytes (a stub's every target)."""
        self.doc.setdefault("accessors", []).append({"componentType": FLOAT, "count": count, "type": "VEC3",
                                                     "min": [0.0] * 3, "max": [0.0] * 3})
        return len(self.doc["accessors"]) - 1


def _animation(buf: _Buffer, doc: dict, weights: dict, poses: dict, anim) -> dict:
    F = len(anim.head)
    times = buf.accessor(np.arange(F, dtype=np.float64).astype(np.float32) / np.float32(anim.fps), "SCALAR",
                         bounds=True)
    samplers, channels = [], []

    def channel(node, path, values, kind):
        samplers.append({"input": times, "output": buf.accessor(values, kind), "interpolation": anim.interpolation})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    for k, node in enumerate(doc.get("nodes", [])):
        if node.get("mesh") in weights:
            channel(k, "weights", weights[node["mesh"]].reshape(-1), "SCALAR")
    for k, pose in poses.items():
        channel(k, "rotation", pose["rotation"], "VEC4")
        if pose["translation"] is not None:
            channel(k, "translation", pose["translation"], "VEC3")
    return {"name": ANIMATION_NAME, "samplers": samplers, "channels": channels}


def _as_trs(node: dict, trs) -> None:
    """Write a node given as a matrix as its translation, rotation and scale (animated nodes must be)."""
    if node.pop("matrix", None) is not None:
        t, q, s = trs
        node["translation"], node["rotation"], node["scale"] = ([float(v) for v in t], [float(v) for v in q],
                                                               [float(v) for v in s])


def _weights_only_doc(doc: dict, buf_doc: dict) -> None:
    """``buf_doc``: the nodes, scenes and stub meshes of ``doc`` (see the module docstring)."""
    for key, value in doc.items():
        if key not in _DROP_WEIGHTS_ONLY and key != "meshes":
            buf_doc[key] = copy.deepcopy(value)
    for node in buf_doc.get("nodes", []):
        for key in ("skin", "camera", "extensions"):
            node.pop(key, None)


def _stub_meshes(doc: dict, out: dict, buf: _Buffer) -> None:
    tri = buf.accessor(np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0]], np.float32), "VEC3", bounds=True)
    out["bufferViews"][-1]["target"] = ARRAY_BUFFER
    zero = buf.zero(3)
    out["meshes"] = []
    for mesh in doc.get("meshes", []):
        prims = []
        for p in _l(mesh.get("primitives")):
            n = len(_l(_d(p).get("targets")))
            prim = {"attributes": {"POSITION": tri}, "mode": 4}
            if n:
                prim["targets"] = [{"POSITION": zero} for _ in range(n)]
            prims.append(prim)
        stub = {"primitives": prims}
        for key in ("name", "weights", "extras"):
            if key in mesh:
                stub[key] = copy.deepcopy(mesh[key])
        out["meshes"].append(stub)


def _one_buffer(g, doc: dict) -> list[bytes]:
    """Every buffer of the source as one, in order, each from a 4-byte boundary: the pieces, and ``doc``'s buffer
    views pointed into it (a ``.glb`` holds one buffer in its BIN chunk; a ``.gltf`` output gets one ``.bin``)."""
    pieces, starts, size = [], [], 0
    for i, spec in enumerate(doc.get("buffers", [])):
        pad = (-size) % 4
        data = g.buffer(i, g.path)[:spec["byteLength"]]
        pieces += [b"\0" * pad, data]
        starts.append(size + pad)
        size += pad + len(data)
    for view in doc.get("bufferViews", []):
        view["byteOffset"] = starts[view["buffer"]] + view.get("byteOffset", 0)
        view["buffer"] = 0
    doc["buffers"] = [{"byteLength": size}]
    return pieces


def write_avatar_clip(path: str | os.PathLike, bank: Bank, animation, weights_only: bool = False,
                      extras: dict | None = None) -> int:
    """Write ``animation`` on the avatar ``bank`` was built from to ``path`` (.glb, or .gltf + NAME.bin), atomically
    (see the module docstring); returns the bytes written."""
    path = os.fspath(path)
    meta = avatar_meta(bank)
    w = np.asarray(animation.weights)
    if w.shape[1] != 1:
        raise ConfigError(f"output {path}: an avatar's morph targets take one weight each, but the solver blends "
                          f"{w.shape[1]} face regions; solve the whole face (regions=off, the default on a rig bank)")
    g = check_avatar_source(bank)
    doc = g.doc
    nodes = _Nodes(doc, g.path)
    size = _face_size(bank, meta)
    weights = _mesh_weights(doc, meta, bank, w[:, 0])
    driven = _driven(doc, meta, bank, nodes, animation)
    names = [n.get("name", "") for n in doc.get("nodes", [])]
    poses = _poses(nodes, _motions(bank, animation, np.asarray(meta["rig_to_file"], float), driven), size, g.path,
                   names) if driven else {}
    out: dict = {} if weights_only else copy.deepcopy(doc)
    if weights_only:
        _weights_only_doc(doc, out)
    pieces = [] if weights_only else _one_buffer(g, out)
    out["buffers"] = out.get("buffers") or [{"byteLength": 0}]
    out.setdefault("bufferViews", [])
    out.setdefault("accessors", [])
    buf = _Buffer(out, out["buffers"][0]["byteLength"])
    if weights_only:
        _stub_meshes(doc, out, buf)
    out.setdefault("animations", []).append(_animation(buf, out, weights, poses, animation))
    for k in poses:
        _as_trs(out["nodes"][k], nodes.trs[k] or _trs(doc["nodes"][k], f"{g.path}: node {k}"))
    asset = out["asset"]
    asset["extras"] = dict(_d(asset.get("extras")), fapstream=dict(
        extras or {}, bank=bank.name, avatar=os.path.abspath(g.path), generator=f"fapstream {__version__}",
        targets="the avatar's own", weights_only=weights_only))
    out["buffers"][0]["byteLength"] = buf.size
    return _write(path, out, pieces + buf.chunks, buf.size)


def _write(path: str, doc: dict, chunks: list[bytes], size: int) -> int:
    from .writer import buffer_uri

    glb = os.path.splitext(path)[1].lower() == ".glb"
    bin_path = os.path.splitext(path)[0] + ".bin"
    if not glb:
        doc["buffers"][0]["uri"] = buffer_uri(bin_path)
    try:
        text = json.dumps(doc, separators=(",", ":") if glb else None, indent=None if glb else 1, allow_nan=False)
    except ValueError:  # the source's JSON held NaN or Infinity, which json reads but glTF does not allow
        raise BankError(f"{path}: the avatar's JSON holds NaN or Infinity numbers, which a glTF file cannot "
                        "hold") from None
    if glb:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            for part in _glb_parts(text, chunks, size):
                fh.write(part)
        return os.path.getsize(path)
    with atomic_paths(bin_path, path) as (tmp_bin, tmp_json):  # the .gltf replaced last: it names the buffer
        with open(tmp_bin, "wb") as fh:
            for c in chunks:
                fh.write(c)
        with open(tmp_json, "w", encoding="utf-8") as fh:
            fh.write(text)
    return os.path.getsize(path) + size


def _glb_parts(text: str, chunks: list[bytes], size: int):
    """The pieces of a ``.glb`` in order: header, JSON chunk ``text``, BIN chunk of ``chunks`` (``size`` bytes)."""
    data = text.encode("utf-8")
    data += b" " * ((-len(data)) % 4)
    binary = size + (-size) % 4
    yield struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(data) + 8 + binary)
    yield struct.pack("<I4s", len(data), b"JSON") + data
    yield struct.pack("<I4s", binary, b"BIN\0")
    yield from chunks
    yield b"\0" * (binary - size)
