"""One solved frame as a mesh: the bank blend, a solver's extra displacement, eye thrust, then the eye and
head rotations. Everything that turns a solution into vertex positions (a player's render source, glTF
checks, :meth:`~fapstream.solvers.base.Solver.positions`, the Python API, a capture's meshes) goes through
:func:`frame_positions`, so an exported mesh, a rendered frame and ``fapstream.solvers`` see the same numbers."""

from __future__ import annotations

import numpy as np

from ..face.pose import apply_pose
from .bank import Bank


def frame_positions(bank: Bank, weights: np.ndarray, head: np.ndarray | None = None, eyes: np.ndarray | None = None,
                    thrust: np.ndarray | None = None, displacement: np.ndarray | None = None,
                    dtype=np.float32) -> np.ndarray:
    """(V, 3) mesh of one solved frame: the blend of (R, K) ``weights`` (plus a solver's (V, 3)
    ``displacement``), eye thrust (2,) along z, then the eye (2, 2) and head (3,) rotations (radians)."""
    pos = bank.positions(np.asarray(weights), dtype)
    if displacement is not None:
        pos += displacement
    if thrust is not None and bank.eye_vertices and np.any(thrust):
        for side, dz in zip(("L", "R"), thrust, strict=True):
            if side in bank.eye_vertices:
                pos[bank.eye_vertices[side], 2] += dz
    head = np.zeros(3) if head is None else np.asarray(head, float)
    eyes = None if eyes is None else np.asarray(eyes, float)
    if not head.any() and (eyes is None or not eyes.any()):
        return pos.astype(dtype, copy=False)
    pos = apply_pose(pos, bank.head_pivot, head, eyes, bank.eye_vertices, bank.eye_centres,
                     bank.head_follow if head.any() else None, linear=bank.follow is not None)
    return pos.astype(dtype, copy=False)
