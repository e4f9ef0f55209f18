"""The FAP encoder: meshes on a bank's topology become an MPEG-4 FAP stream.

Each linear FAP's value is its feature point's displacement along the FAP's axis divided by its
FAPU, rounded to whole units as the standard text format writes them. Where the sequence moves
rigidly (a head turn), the rotation is estimated first (Kabsch on the skull's vertices, about the
bank's pivot), written as head pitch/yaw/roll, and removed before the FP displacements are read.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ..face.pose import head_angles, rigid_rotation, rotation_matrix
from ..mpeg4.fapfile import FapFrame
from ..mpeg4.fapu import AU_RAD
from ..mpeg4.motion import MotionToFap
from .bank import Bank


class FapEncoder:
    """Turns vertex positions (V, 3) on a bank's topology into FAP frames."""

    def __init__(self, bank: Bank, rotations: bool = True, rigid_vertices: np.ndarray | None = None):
        self.bank = bank
        self._linear = MotionToFap(bank.fp_ids, bank.fapu)
        self.faps = self._linear.faps
        self.rotations = rotations
        self.rigid = rigid_vertices if rigid_vertices is not None else default_rigid_vertices(bank)

    def fap_values(self, disp_fp: np.ndarray) -> dict[int, float]:
        """FAP values (whole FAPU) of FP displacements ``disp_fp`` (P, 3), model units."""
        # unidirectional FAPs keep negative values too (real files have them, and clamping would
        # tell the player a jaw that moved back did not move)
        v = np.round(self._linear.values(disp_fp))
        return {f.number: float(x) for f, x in zip(self.faps, v, strict=True)}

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
                pivot = self.bank.head_pivot
                pos = (pos - pivot) @ R + pivot
                values.update({num: float(a) for num, a in zip((48, 49, 50), angles, strict=True)})
        if self.rotations and self.bank.eye_vertices:
            for side, (yaw_fap, pitch_fap) in (("L", (23, 25)), ("R", (24, 26))):
                idx = self.bank.eye_vertices.get(side)
                if idx is None or len(idx) < 3:
                    continue
                E = rigid_rotation(self.bank.neutral[idx], pos[idx])
                pitch, yaw, _ = head_angles(E)
                y, p = np.round(yaw / AU_RAD), np.round(pitch / AU_RAD)
                if y or p:
                    values[yaw_fap], values[pitch_fap] = float(y), float(p)
        disp = pos[self.bank.fp_vertex] - self.bank.fp_neutral
        values.update(self.fap_values(disp))
        return FapFrame.from_values(number, values)

    def frames(self, positions) -> "Iterator[FapFrame]":
        """FAP frames of a sequence of vertex positions (F, V, 3), numbered from 0."""
        for i, p in enumerate(positions):
            yield self.frame(i, p)


def encode_file(meshes: str, bank: Bank | str, output: str, fps: float | None = None, rotations: bool = True) -> int:
    """Encode a mesh sequence (.npz with ``positions`` F x V x 3, optional ``fps``, and ``rig_to_file`` where the
    meshes lie in an avatar file's world, as an avatar bank's export writes them) as a FAP 2.1 file.

    ``bank`` is a Bank or a bank spec (loaded here, after the output is known to be neither the meshes nor the
    bank's file). The archive is checked before anything is read (:mod:`fapstream.util.npzio`) and streamed a
    frame at a time, so its size does not matter; non-finite positions or fps are an error naming the file and
    member."""
    import os

    from ..errors import FapstreamError
    from ..mpeg4.fapfile import FPS_RANGE, write_fap
    from ..util.atomic import check_writable_folder
    from ..util.npzio import Npz
    from ..util.paths import check_distinct
    from .sources import BankSpec, load_bank

    spec = None if isinstance(bank, Bank) else BankSpec.parse(bank)
    # a spec names at most one file (the bank file, or a recipes file)
    check_distinct({"meshes": meshes, "bank": (spec.files() or [None])[0] if spec is not None else None},
                   {"output": output})
    if not os.path.isfile(meshes):
        raise FapstreamError(f"{meshes}: no such mesh file")
    check_writable_folder(output)
    bank = bank if spec is None else load_bank(spec)
    with Npz(meshes, "mesh sequence", streamed=("positions",)) as z:
        if "positions" not in z:
            raise FapstreamError(f"{meshes}: expected an array 'positions' (frames x vertices x 3)")
        m = z.check("positions", kinds="f")
        if len(m.shape) != 3 or m.shape[1:] != (bank.V, 3):
            raise FapstreamError(f"{meshes}: positions are {m.shape}; the bank {bank.name!r} needs "
                                 f"(frames, {bank.V}, 3) in its vertex order")
        if fps is None and "fps" in z:
            value = z.array("fps", kinds="fiu", shape=())
            fps = float(value)
            if not (np.isfinite(fps) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
                raise z.error("fps", f"expected a frame rate in {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g}, got {value!r}")
        elif fps is not None and not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
            raise FapstreamError(f"fps: expected a frame rate in {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g}, got {fps!r}")
        fps = 25.0 if fps is None else fps
        # meshes exported from an avatar bank lie in the avatar file's world: back to the bank's axes first
        to_rig = None
        if "rig_to_file" in z:
            to_file = z.array("rig_to_file", kinds="f", shape=(4, 4)).astype(np.float64)
            if not np.isfinite(to_file).all() or abs(np.linalg.det(to_file[:3, :3])) < 1e-12:
                raise z.error("rig_to_file", "expected an invertible 4x4 transform")
            to_rig = np.linalg.inv(to_file)
        enc = FapEncoder(bank, rotations=rotations)

        def frames():
            for i, p in enumerate(z.rows("positions")):
                if not np.isfinite(p).all():
                    raise z.error("positions", f"frame {i} holds NaN or infinite coordinates")
                p = np.asarray(p, dtype=np.float64)
                if to_rig is not None:
                    p = p @ to_rig[:3, :3].T + to_rig[:3, 3]
                yield enc.frame(i, p)

        try:
            return write_fap(output, frames(), fps, name=os.path.basename(output), nframes=m.shape[0])
        except ValueError as e:  # a value the .fap format cannot hold (beyond its documented range)
            raise FapstreamError(f"{meshes}: {e}") from None


def default_rigid_vertices(bank: Bank) -> np.ndarray:
    """Vertices that move only with the head: no bank entry moves them and they follow the head
    rotation fully (not the neck below the pivot); the skull, in practice."""
    keep = bank.head_follow >= 1.0
    for idx in bank.eye_vertices.values():
        keep[idx] = False
    moved = np.abs(bank.disp).max(axis=0).max(axis=1) if bank.K else np.zeros(bank.V)
    still = moved < 1e-6 * max(float(moved.max()), 1e-12)
    sel = keep & still
    return np.flatnonzero(sel) if sel.sum() >= 10 else np.flatnonzero(keep)
