"""Frame i of a glTF asset, computed from the file alone: the neutral, plus the weighted morph targets,
then linear blend skinning with the joints posed by the animation at keyframe i.

This is what any conforming engine computes, written independently of the bank and the player, so a test
can compare it with the player's own mesh. Reads what :mod:`.writer` writes (one skinned mesh node, sparse
or dense targets, one animation), float or quantised (``KHR_mesh_quantization``: integer components, normalized
as the spec's equations say, strided views); any glTF with that shape works. Meshopt-compressed buffer views are
not decoded (:meth:`GltfFile.frames` still answers: it reads the JSON only).
"""

from __future__ import annotations

import os
import urllib.parse

import numpy as np

from .skin import quaternion_matrix

_DTYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8, 5122: np.int16, 5120: np.int8}
_NORMALIZED = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}  # int-to-float: max(c / top, -1)
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class GltfFile:
    """A loaded asset with its buffer, and dense accessor reads."""

    def __init__(self, path: str | os.PathLike):
        from pygltflib import GLTF2

        path = os.fspath(path)
        self.gltf = GLTF2().load(path)
        blob = self.gltf.binary_blob()
        if blob is None:  # .gltf: the side buffer
            uri = urllib.parse.unquote(self.gltf.buffers[0].uri)  # a relative URI, percent-encoded
            with open(os.path.join(os.path.dirname(path), uri), "rb") as f:
                blob = f.read()
        self.blob = blob

    def _view(self, index: int, dtype, count: int, width: int, offset: int = 0) -> np.ndarray:
        """(count, width) elements of buffer view ``index`` from ``offset``, at the view's stride if it has one."""
        bv = self.gltf.bufferViews[index]
        item = np.dtype(dtype).itemsize
        stride = bv.byteStride or item * width
        start = (bv.byteOffset or 0) + offset
        if count == 0:
            return np.zeros((0, width), dtype)
        flat = np.frombuffer(self.blob, dtype=np.uint8, count=(count - 1) * stride + item * width, offset=start)
        rows = np.lib.stride_tricks.as_strided(flat, shape=(count, item * width), strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def read(self, index: int) -> np.ndarray:
        """Accessor ``index`` as a dense (count, width) array (sparse substitutions applied; float and normalized
        components as float64, the rest in their integer type)."""
        acc = self.gltf.accessors[index]
        width = _WIDTH[acc.type]
        dtype = _DTYPES[acc.componentType]
        real = dtype == np.float32 or bool(acc.normalized)
        if acc.bufferView is not None:
            out = self._view(acc.bufferView, dtype, acc.count, width, acc.byteOffset or 0)
        else:
            out = np.zeros((acc.count, width), dtype)
        if acc.sparse is not None:
            sp = acc.sparse
            rows = self._view(sp.indices.bufferView, _DTYPES[sp.indices.componentType], sp.count, 1,
                              sp.indices.byteOffset or 0)[:, 0]
            out = out.copy()
            out[rows.astype(np.int64)] = self._view(sp.values.bufferView, dtype, sp.count, width,
                                                    sp.values.byteOffset or 0)
        if acc.normalized and acc.componentType in _NORMALIZED:
            return np.maximum(out.astype(np.float64) / _NORMALIZED[acc.componentType], -1.0)
        return out.astype(np.float64) if real else out

    def mesh_node(self) -> int:
        """The index of the first node with a mesh."""
        return next(i for i, n in enumerate(self.gltf.nodes) if n.mesh is not None)

    def target_names(self) -> list[str]:
        """The mesh's ``extras.targetNames``."""
        mesh = self.gltf.meshes[self.gltf.nodes[self.mesh_node()].mesh]
        return list((mesh.extras or {}).get("targetNames", []))

    def frames(self) -> int:
        """Keyframes of the first animation (0 without one)."""
        if not self.gltf.animations:
            return 0
        return int(self.gltf.accessors[self.gltf.animations[0].samplers[0].input].count)

    def _animated(self, i: int) -> dict[tuple[int, str], np.ndarray]:
        """(node, path) -> value at keyframe ``i`` of the first animation."""
        out = {}
        for a in self.gltf.animations[:1]:
            for ch in a.channels:
                s = a.samplers[ch.sampler]
                values = self.read(s.output).reshape(self.gltf.accessors[s.input].count, -1)
                out[(ch.target.node, ch.target.path)] = values[i]
        return out

    def positions(self, i: int | None = None) -> np.ndarray:
        """(V, 3) float64 vertex positions at keyframe ``i`` (None: the rest pose), in the vertex order of the
        primitives' ``_VERTEX`` numbers (else the first primitive's order); rows no primitive holds are NaN."""
        g = self.gltf
        node_i = self.mesh_node()
        node = g.nodes[node_i]
        mesh = g.meshes[node.mesh]
        anim = self._animated(i) if i is not None else {}
        weights = anim.get((node_i, "weights"),
                           np.asarray(mesh.weights or [0.0] * len(mesh.primitives[0].targets or [])))
        mats = None
        if node.skin is not None:
            skin = g.skins[node.skin]
            world = self._world(anim)
            ibm = self.read(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major in the file
            mats = np.stack([world[j] @ ibm[k] for k, j in enumerate(skin.joints)])  # (J, 4, 4)
        parts = []
        for prim in mesh.primitives:
            pos = self._posed(prim, weights, mats)
            ids = getattr(prim.attributes, "_VERTEX", None)
            parts.append((pos, None if ids is None else np.rint(self.read(ids)[:, 0]).astype(np.int64)))
        if parts[0][1] is None:
            return parts[0][0]
        V = int((mesh.extras or {}).get("vertexCount", 1 + max(int(ids.max()) for _, ids in parts)))
        out = np.full((V, 3), np.nan)
        for pos, ids in parts:
            out[ids] = pos
        return out

    def _posed(self, prim, weights: np.ndarray, mats: np.ndarray | None) -> np.ndarray:
        """(n, 3) positions of one primitive: neutral + weighted targets, then skinned by ``mats`` (J, 4, 4)."""
        pos = self.read(prim.attributes.POSITION).astype(np.float64)  # integer positions too (quantised)
        for w, t in zip(weights, prim.targets or [], strict=False):
            if w != 0:
                pos = pos + w * self.read(t["POSITION"])
        if mats is None:
            return pos
        joints = self.read(prim.attributes.JOINTS_0).astype(np.int64)
        wts = self.read(prim.attributes.WEIGHTS_0)
        homo = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        out = np.zeros_like(pos)
        for c in range(4):
            out += wts[:, c:c + 1] * np.einsum("vij,vj->vi", mats[joints[:, c]], homo)[:, :3]
        return out

    def _world(self, anim) -> dict[int, np.ndarray]:
        """Node index -> (4, 4) world matrix under the animated TRS."""
        g = self.gltf
        parent = {c: p for p, n in enumerate(g.nodes) for c in (n.children or [])}
        cache: dict[int, np.ndarray] = {}

        def local(k):
            n = g.nodes[k]
            m = np.eye(4)
            if n.matrix is not None:
                return np.asarray(n.matrix, float).reshape(4, 4).T
            t = anim.get((k, "translation"), n.translation or [0, 0, 0])
            r = anim.get((k, "rotation"), n.rotation or [0, 0, 0, 1])
            s = anim.get((k, "scale"), n.scale or [1, 1, 1])
            m[:3, :3] = quaternion_matrix(r) * np.asarray(s, float)
            m[:3, 3] = t
            return m

        def world(k):
            if k not in cache:
                cache[k] = (world(parent[k]) if k in parent else np.eye(4)) @ local(k)
            return cache[k]

        return {k: world(k) for k in range(len(g.nodes))}
