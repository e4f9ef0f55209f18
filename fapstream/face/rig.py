"""The face rig: a neutral mesh, named shape targets (action units), an FP map and the parts a renderer
and a player need. Every rig (the built-in head, ICT-FaceKit, a user's mesh set) becomes one of these;
banks are built from rigs.

Coordinates are MPEG-4 axes (x toward the face's own left, y up, z out of the face) in model units
(``Rig.units``, centimetres for the built-in head and ICT-FaceKit).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import BankError
from ..mpeg4.fdp import FP_IDS

# Part (material) names a renderer knows; a rig may use any subset, unknown names render as skin.
PART_NAMES = ("skin", "lips", "brows", "sclera", "iris", "pupil", "cornea", "teeth", "gums", "tongue", "mouth",
              "lashes", "hair")


@dataclass
class Rig:
    """A face rig. Arrays carry their shapes in the comments; V vertices, T triangles."""

    name: str
    neutral: np.ndarray  # (V, 3) float64: neutral vertex positions, model units
    faces: np.ndarray  # (T, 3) int32: triangles, indices into the vertices
    targets: dict[str, np.ndarray]  # shape name ("AU12_L") -> (V, 3) float32 displacement at full strength
    fp: dict[str, int]  # FDP id ("9.3") -> vertex index on the neutral mesh
    face_part: np.ndarray  # (T,) int16: index into part_names for each triangle
    part_names: tuple[str, ...]
    eye_vertices: dict[str, np.ndarray] = field(default_factory=dict)  # "L"/"R" -> vertex indices of the eyeball
    eye_centres: dict[str, np.ndarray] = field(default_factory=dict)  # "L"/"R" -> (3,) rotation centre
    pivot: np.ndarray | None = None  # (3,) head rotation centre (FP 7.1 where the rig has it)
    # (V,) share of a head turn each vertex follows, where the face's own file says (an avatar's skin on its head
    # bone); None: the player's neck rule (fapstream.face.pose.neck_weights)
    head_follow: np.ndarray | None = None
    skin_vertices: np.ndarray | None = None  # vertex indices of the face skin (the region errors are measured on)
    units: str = "cm"
    meta: dict = field(default_factory=dict)
    # the targets a one-entry-per-unit ("rig") bank uses: the rig's independent expression shapes,
    # without gaze/pupil shapes (the player rotates eyeballs) or combinations of other targets;
    # None means every target
    rig_bank: tuple[str, ...] | None = None

    @property
    def n_vertices(self) -> int:
        """Vertex count V."""
        return int(self.neutral.shape[0])

    def fp_positions(self) -> dict[str, np.ndarray]:
        """Neutral position of every mapped FP: ``{"9.3": (3,), ...}``."""
        return {k: self.neutral[v] for k, v in self.fp.items()}

    def vertex_part(self) -> np.ndarray:
        """(V,) int16: part index of each vertex (from the first triangle using it; -1 if unused)."""
        from ..util.geometry import vertex_parts  # scipy with it, only when asked: a cached rig loads without

        return vertex_parts(self.faces, self.face_part, self.n_vertices)

    def check(self) -> "Rig":
        """Validate shapes, indices and values; raise :class:`BankError` naming what is wrong."""
        V = self.n_vertices
        where = f"rig {self.name!r}"
        if self.neutral.ndim != 2 or self.neutral.shape[1] != 3 or V == 0:
            raise BankError(f"{where}: neutral must be (V, 3), got {self.neutral.shape}")
        if not np.isfinite(self.neutral).all():
            raise BankError(f"{where}: neutral mesh has non-finite coordinates")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise BankError(f"{where}: faces must be (T, 3) triangles, got {self.faces.shape}")
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= V):
            raise BankError(f"{where}: face indices must be in 0..{V - 1}")
        if self.face_part.shape != (len(self.faces),):
            raise BankError(f"{where}: face_part must be (T,) = ({len(self.faces)},), got {self.face_part.shape}")
        if self.face_part.size and (self.face_part.min() < 0 or self.face_part.max() >= len(self.part_names)):
            raise BankError(f"{where}: face_part indices must index part_names ({len(self.part_names)} names)")
        for k, d in self.targets.items():
            if d.shape != (V, 3):
                raise BankError(f"{where}: target {k!r} must be ({V}, 3), got {d.shape}")
            if not np.isfinite(d).all():
                raise BankError(f"{where}: target {k!r} has non-finite values")
        for pid, v in self.fp.items():
            if pid not in FP_IDS:
                raise BankError(f"{where}: {pid!r} is not an FDP feature point id")
            if not 0 <= int(v) < V:
                raise BankError(f"{where}: FP {pid} maps to vertex {v}, outside 0..{V - 1}")
        if self.rig_bank is not None:
            unknown = [t for t in self.rig_bank if t not in self.targets]
            if unknown:
                raise BankError(f"{where}: rig_bank names targets the rig lacks: {', '.join(unknown)}")
        if self.head_follow is not None:
            f = np.asarray(self.head_follow)
            if f.shape != (V,) or not np.isfinite(f).all() or f.min() < 0 or f.max() > 1:
                raise BankError(f"{where}: head_follow must be (V,) = ({V},) shares in 0..1")
        for side, idx in self.eye_vertices.items():
            if side not in ("L", "R") or side not in self.eye_centres:
                raise BankError(f"{where}: eye_vertices/eye_centres must use sides 'L'/'R' and match")
            if idx.size and (idx.min() < 0 or idx.max() >= V):
                raise BankError(f"{where}: eye {side} vertex indices out of range")
        return self
