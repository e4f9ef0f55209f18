"""The FAP encoder: meshes on a bank's topology become an MPEG-4 FAP stream.

Each linear FAP's value is its feature point's displacement along the FAP's axis divided by its
FAPU, rounded to whole units as the standard text format writes them. Where the sequence moves
rigidly (a head turn), the rotation is estimated first (Kabsch on the skull's vertices, about the
bank's pivot), written as head pitch/yaw/roll, and removed before the FP displacements are read.
"""

from __future__ import annotations

import numpy as np

from .face.bank import Bank
from .face.pose import head_angles, rigid_rotation, rotation_matrix
from .mpeg4.fapfile import FapFrame
from .mpeg4.faps import FAPS, LINEAR
from .mpeg4.fapu import AU_RAD


class FapEncoder:
    """Turns vertex positions (V, 3) on a bank's topology into FAP frames."""

    def __init__(self, bank: Bank, rotations: bool = True, rigid_vertices: np.ndarray | None = None):
        self.bank = bank
        index = {p: i for i, p in enumerate(bank.fp_ids)}
        self.faps = [f for f in FAPS if f.kind == LINEAR and f.fp in index]
        self._rows = np.array([index[f.fp] for f in self.faps], np.intp)
        self._dirs = np.array([f.direction for f in self.faps], float)
        self._units = np.array([bank.fapu.unit(f.unit) for f in self.faps])
        self.rotations = rotations
        self.rigid = rigid_vertices if rigid_vertices is not None else default_rigid_vertices(bank)

    def fap_values(self, disp_fp: np.ndarray) -> dict[int, float]:
        """FAP values (whole FAPU) of FP displacements ``disp_fp`` (P, 3), model units."""
        v = np.einsum("fc,fc->f", disp_fp[self._rows], self._dirs) / self._units
        return {f.number: float(np.round(x)) for f, x in zip(self.faps, v)}

    def frame(self, number: int, positions: np.ndarray) -> FapFrame:
        """One FAP frame from vertex positions (V, 3)."""
        values = {}
        pos = np.asarray(positions, float)
        if self.rotations:
            R = rigid_rotation(self.bank.neutral[self.rigid], pos[self.rigid])
            angles = np.round(head_angles(R) / AU_RAD)
            if angles.any():
                # undo the rotation about the pivot, as the player applies it, before reading the FPs
                R = rotation_matrix(*(angles * AU_RAD))
                pivot = self.bank.pivot if self.bank.pivot is not None else self.bank.neutral.mean(axis=0)
                pos = (pos - pivot) @ R + pivot
                values.update({num: float(a) for num, a in zip((48, 49, 50), angles)})
        disp = pos[self.bank.fp_vertex] - self.bank.fp_neutral
        values.update(self.fap_values(disp))
        return FapFrame.from_values(number, values)


def default_rigid_vertices(bank: Bank) -> np.ndarray:
    """Vertices that move only with the head: skin far above the mouth and behind the face, else all."""
    keep = np.ones(bank.V, bool)
    for idx in bank.eye_vertices.values():
        keep[idx] = False
    moved = np.abs(bank.disp).max(axis=0).max(axis=1) if bank.K else np.zeros(bank.V)
    still = moved < 1e-6 * max(float(moved.max()), 1e-12)
    sel = keep & still
    return np.flatnonzero(sel) if sel.sum() >= 10 else np.flatnonzero(keep)
