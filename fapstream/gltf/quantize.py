"""The numbers of a quantised asset (``KHR_mesh_quantization``): integer morph deltas, normals and skin weights.

Morph target position deltas are normalized SHORT, which holds [-1, 1] only, while a bank's deltas reach a few
model units. The spec's way for a skinned mesh is a *mesh space* undone by the inverse bind matrices: the asset's
mesh coordinates are the model's scaled by ``1 / scale`` about the skin's root joint (``x = root + scale * (m -
root)``), every delta divided by ``scale``, and each inverse bind matrix multiplied by that map, so skinning puts
every vertex back in model units (morphs, then skinning: the scale applies to both). ``scale`` is the power of
two at or above the largest delta component of the targets written, so deltas fill the SHORT range and the map is
exact in binary; its step is ``scale / 32767`` model units. Scaling about the root joint (not the origin) keeps
the root's rest translation what an importer that derives bind poses from the inverse bind matrices (Blender)
expects. Base positions stay float32 (in mesh space): a few hundred kilobytes, and no loss where the face rests.

Normals and normal deltas are normalized BYTE (a target whose normal delta has a component outside [-1, 1]
keeps FLOAT normals, as the spec asks); skin weights are normalized UNSIGNED_SHORT
rounded so every vertex's weights sum to exactly 65535 (a joint whose weight rounds to 0 becomes joint 0).
Encoding follows the spec's equations (``c = round(f * 127)``, ``round(f * 32767)``); VEC3 arrays stored dense
are padded to 4-byte elements (a view stride of 4 or 8).

A clip's targets are quantised *at the clip's weights* (:func:`quantized_deltas`): a target the clip gives at
most weight ``w`` moves a vertex by ``w`` times its delta, so a row is kept where that exceeds half a step of
the grid (``scale / 65534`` model units for positions, ``1 / 254`` for normals), and a target with ``w <= 127 /
32767`` stores positions as BYTE, whose half step times ``w`` is within the same bound. At ``w = 1`` (an
asset written for any weight, such as a quantised bank export) this is plain rounding; on a clip no frame's
vertex errs by more than half a step per target from what float deltas give, the bound plain quantisation has
at full weight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EXTENSION = "KHR_mesh_quantization"
SHORT_MAX, BYTE_MAX, USHORT_MAX = 32767, 127, 65535


@dataclass(frozen=True)
class MeshSpace:
    """How an asset's mesh coordinates map to model units: ``x = root + scale * (m - root)``."""

    scale: float  # a power of two
    root: np.ndarray  # (3,) the skin's root joint, model units

    @classmethod
    def for_deltas(cls, largest: float, root) -> "MeshSpace":
        """The space whose deltas of magnitude up to ``largest`` (model units) fit [-1, 1]."""
        scale = 2.0 ** int(np.ceil(np.log2(largest))) if largest > 0 else 1.0
        return cls(scale, np.asarray(root, np.float64))

    def positions(self, x: np.ndarray) -> np.ndarray:
        """(n, 3) float32 mesh coordinates of model positions ``x``."""
        return (self.root + (np.asarray(x, np.float64) - self.root) / self.scale).astype(np.float32)

    def bind(self) -> np.ndarray:
        """(4, 4) the map from mesh coordinates to model units, for the inverse bind matrices to end in."""
        m = np.eye(4)
        m[:3, :3] *= self.scale
        m[:3, 3] = self.root * (1.0 - self.scale)
        return m


def snorm(values: np.ndarray, bits: int) -> np.ndarray:
    """Signed normalized integers (int16 for 16 bits, int8 for 8) of ``values`` clipped to [-1, 1]."""
    top, dtype = (SHORT_MAX, np.int16) if bits == 16 else (BYTE_MAX, np.int8)
    return np.rint(np.clip(np.asarray(values, np.float64), -1.0, 1.0) * top).astype(dtype)


def fits_snorm(values: np.ndarray) -> bool:
    """True when every component lies in [-1, 1] (a normalized integer can hold it)."""
    return not len(values) or float(np.abs(values).max()) <= 1.0


def padded(q: np.ndarray) -> np.ndarray:
    """(n, 3) integers as (n, 4) with a zero fourth column: VEC3 elements aligned to 4 bytes in a dense view."""
    return np.concatenate([q, np.zeros((len(q), 1), q.dtype)], axis=1)


def quantized_deltas(d_pos: np.ndarray, d_nrm: np.ndarray, space: MeshSpace, reach: float = 1.0):
    """(positions, normals) of one target's float deltas as the file stores them: positions as int16 (int8 where
    ``reach``, the largest |weight| it is played at, allows) in ``space``, normals as int8 (float32 when a
    component leaves [-1, 1]); rows whose contribution at ``reach`` is below half a step are zero."""
    m = np.asarray(d_pos, np.float64) / space.scale
    half = 0.5 / SHORT_MAX
    m[np.abs(m).max(axis=1, initial=0.0) * reach <= half] = 0.0
    pos = snorm(m, 8 if reach * 0.5 / BYTE_MAX <= half else 16)
    nrm = np.array(d_nrm, np.float32)
    nrm[np.abs(nrm).max(axis=1, initial=0.0) * reach <= 0.5 / BYTE_MAX] = 0.0
    return pos, (snorm(nrm, 8) if fits_snorm(nrm) else nrm)


def skin_weights(joints: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(joints, uint16 weights) of a quantised skin: weights by :func:`unorm_weights`, and a joint whose weight
    rounds to 0 set to joint 0 (a used joint with zero weight is what validators flag)."""
    q = unorm_weights(weights)
    j = np.array(joints, copy=True)
    j[q == 0] = 0
    return j, q


def unorm_weights(w: np.ndarray) -> np.ndarray:
    """(n, 4) uint16 normalized skin weights of float weights whose rows sum to 1: rounded, then the largest of
    each row corrected so the row sums to exactly 65535."""
    q = np.rint(np.clip(np.asarray(w, np.float64), 0.0, 1.0) * USHORT_MAX).astype(np.int64)
    rows = np.arange(len(q))
    top = np.argmax(q, axis=1)
    q[rows, top] += USHORT_MAX - q.sum(axis=1)
    return q.astype(np.uint16)
