"""FAP frames to feature-point motion: the targets a solver fits, in model units.

A linear FAP moves one feature point along one axis by ``value * FAPU``; no two FAPs share an FP
axis, so a frame gives at most one value per FP component. The components a frame leaves open are
marked in ``FrameTargets.mask``.

What a FAP that the frame masks off means is not fixed by the text format. Three policies:

- ``zero`` (default): the FAP is at 0 (neutral) and that is a constraint. This is what Xface, the
  reference player, does, and what the files in the wild mean: Xface's writer masks a FAP off
  exactly when its value is 0, so "masked" in those files *is* "zero".
- ``hold``: the FAP keeps its last transmitted value (0 before the first), like the bitstream's
  "keep the previous value" mask type.
- ``free``: the component is unconstrained; the solver fills it in from the bank.

Under every policy a FAP that the stream never transmits at all (``used``, the stream's FAP set,
found by a first pass) is left free: the stream says nothing about it. Rotations are not solved,
so ``free`` holds their last value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from .fapfile import Expression, FapFrame, Viseme
from .faps import FAPS, LINEAR, N_FAPS
from .fapu import AU_RAD, Fapu

MASKED_POLICIES = ("zero", "hold", "free")
DEFAULT_MASKED = "zero"

HEAD_FAPS = (48, 49, 50)  # pitch, yaw, roll
EYE_FAPS = ((23, 25), (24, 26))  # (yaw, pitch) of the left and the right eyeball
PUPIL_FAPS = (29, 30)
TONGUE_ROLL_FAP = 47
THRUST_FAPS = (27, 28)  # left, right eyeball thrust


@dataclass
class FrameTargets:
    """Everything one frame asks of the face, in model units and radians.

    ``disp``/``mask`` rows follow ``fp_ids`` (the face's FPs, P of them).
    """

    number: int
    fp_ids: tuple[str, ...]
    disp: np.ndarray  # (P, 3) float64: FP displacement targets, model units, MPEG-4 axes
    mask: np.ndarray  # (P, 3) bool: components the frame constrains
    head: np.ndarray  # (3,) float64: head pitch, yaw, roll in radians (FAPs 48-50)
    eyes: np.ndarray  # (2, 2) float64: [left, right] x [yaw, pitch] in radians (FAPs 23-26)
    pupil: np.ndarray  # (2,) float64: left/right pupil dilation, model units (FAPs 29-30)
    tongue_roll: float  # radians (FAP 47)
    viseme: Viseme | None = None
    expression: Expression | None = None
    sent: np.ndarray | None = None  # (P, 3) bool: components whose FAP this very frame transmits
    # (2,) left/right eyeball thrust, +z, model units (FAPs 27-28)
    thrust: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def has_high_level(self) -> bool:
        """True when the frame selects visemes or expressions (FAP 1/2) that are not neutral."""
        return not _no_high_level(self.viseme, self.expression)

    @property
    def is_neutral(self) -> bool:
        """True when the frame asks for nothing but the neutral face."""
        return (not self.disp.any() and not self.head.any() and not self.eyes.any() and not self.pupil.any()
                and self.tongue_roll == 0 and _no_high_level(self.viseme, self.expression))


def _no_high_level(v: Viseme | None, e: Expression | None) -> bool:
    v_off = v is None or (v.select1 == 0 and (v.select2 == 0 or v.blend == 63))
    e_off = e is None or ((e.select1 == 0 or e.intensity1 == 0) and (e.select2 == 0 or e.intensity2 == 0))
    return v_off and e_off


def linear_faps(fp_ids: Sequence[str]) -> list:
    """The linear FAPs (table order) that move a feature point among ``fp_ids``."""
    have = set(fp_ids)
    return [f for f in FAPS if f.kind == LINEAR and f.fp in have]


def fap_components(fp_ids: Sequence[str]) -> np.ndarray:
    """(P, 3) bool: the FP components (rows in ``fp_ids`` order, axes x y z) some linear FAP moves."""
    index = {p: i for i, p in enumerate(fp_ids)}
    out = np.zeros((len(index), 3), bool)
    for f in linear_faps(fp_ids):
        out[index[f.fp], int(np.abs(f.direction).argmax())] = True
    return out


class MotionToFap:
    """FP displacements to linear FAP values: the inverse of :class:`FapToMotion`'s linear part, for one face (its
    FP ids and FAPU). ``skip``: FAP numbers never read (e.g. the eyeball thrusts 27-28, which only a mesh's
    eyeballs show)."""

    def __init__(self, fp_ids: Sequence[str], fapu: Fapu, skip: Iterable[int] = ()):
        index = {p: i for i, p in enumerate(fp_ids)}
        skip = set(skip)
        self.faps = [f for f in linear_faps(fp_ids) if f.number not in skip]
        self.numbers = np.array([f.number for f in self.faps], np.intp)
        self._rows = np.array([index[f.fp] for f in self.faps], np.intp)
        self._dirs = np.array([f.direction for f in self.faps], float).reshape(-1, 3)
        self._units = np.array([fapu.unit(f.unit) for f in self.faps])

    def values(self, disp: np.ndarray) -> np.ndarray:
        """(F,) FAP values in FAPU, unrounded, of FP displacements ``disp`` (P, 3) in model units (rows in
        ``fp_ids`` order); F follows :attr:`numbers`."""
        return np.einsum("fc,fc->f", disp[self._rows], self._dirs) / self._units


class FapToMotion:
    """Turns FAP frames into :class:`FrameTargets` for one face (its FP ids and FAPU).

    Stateful under ``hold``: feed frames in order, call :meth:`reset` between streams.
    """

    def __init__(self, fp_ids: Sequence[str], fapu: Fapu, masked: str = DEFAULT_MASKED,
                 used: Iterable[int] | None = None):
        if masked not in MASKED_POLICIES:
            raise ValueError(f"masked must be one of {', '.join(MASKED_POLICIES)}, got {masked!r}")
        self.fp_ids = tuple(fp_ids)
        self.fapu = fapu
        self.masked = masked
        index = {p: i for i, p in enumerate(self.fp_ids)}
        self.used = np.ones(N_FAPS, bool)
        if used is not None:
            self.used[:] = False
            for n in used:
                self.used[int(n) - 1] = True
        lin = linear_faps(index)
        # FAPs that move a point this face does not have: reported by the player, never solved
        self.unsupported = tuple(f.number for f in FAPS if f.kind == LINEAR and f.fp not in index)
        self._lin = np.array([f.index for f in lin], dtype=np.intp)
        self._lin_p = np.array([index[f.fp] for f in lin], dtype=np.intp)
        dirs = np.array([f.direction for f in lin], dtype=float).reshape(-1, 3)
        self._lin_axis = np.abs(dirs).argmax(axis=1)
        self._lin_scale = np.array([dirs[i, a] * fapu.unit(f.unit)
                                    for i, (f, a) in enumerate(zip(lin, self._lin_axis, strict=True))])
        self._pupil_scale = fapu.unit("IRISD")
        # the eyeballs move forward as rigid parts, whether or not the face maps their FPs (3.5, 3.6)
        self._thrust = np.array([n - 1 for n in THRUST_FAPS], dtype=np.intp)
        self._thrust_scale = np.array([FAPS[n - 1].direction[2] * fapu.unit(FAPS[n - 1].unit) for n in THRUST_FAPS])
        self.reset()

    @property
    def components(self) -> list[tuple[int, int, int, float]]:
        """(FAP number, FP row, axis, model units per FAP unit) of every linear FAP this face supports."""
        return [(int(i) + 1, int(p), int(a), float(s))
                for i, p, a, s in zip(self._lin, self._lin_p, self._lin_axis, self._lin_scale, strict=True)]

    def learn(self, mask: np.ndarray) -> None:
        """Count the FAPs of a frame's mask as used (a live stream learns its FAP set as frames arrive)."""
        self.used |= np.asarray(mask, bool)

    def reset(self) -> None:
        """Forget held values (start of a new stream)."""
        self._held = np.zeros(N_FAPS)
        self._held_viseme: Viseme | None = None
        self._held_expression: Expression | None = None

    def __call__(self, frame: FapFrame) -> FrameTargets:
        """The targets of one frame."""
        mask = np.asarray(frame.mask, bool)
        sent_values = np.where(mask, frame.values, 0.0)
        if self.masked == "zero":
            values = sent_values
            constrained = self.used.copy()
            rot_values = sent_values
        else:
            values = np.where(mask, frame.values, self._held)
            self._held = values
            rot_values = values
            constrained = self.used & (mask if self.masked == "free" else True)
            if self.masked == "free":
                values = sent_values

        P = len(self.fp_ids)
        disp = np.zeros((P, 3))
        cmask = np.zeros((P, 3), bool)
        sent = np.zeros((P, 3), bool)
        if self._lin.size:
            disp[self._lin_p, self._lin_axis] = values[self._lin] * self._lin_scale
            cmask[self._lin_p, self._lin_axis] = constrained[self._lin]
            sent[self._lin_p, self._lin_axis] = mask[self._lin]
        disp[~cmask] = 0.0

        head = np.array([rot_values[n - 1] for n in HEAD_FAPS]) * AU_RAD
        eyes = np.array([[rot_values[y - 1], rot_values[p - 1]] for y, p in EYE_FAPS]) * AU_RAD
        pupil = np.array([rot_values[n - 1] for n in PUPIL_FAPS]) * self._pupil_scale
        tongue_roll = float(rot_values[TONGUE_ROLL_FAP - 1] * AU_RAD)

        viseme, expression = frame.viseme, frame.expression
        if self.masked != "zero":
            viseme = viseme if mask[0] else self._held_viseme
            expression = expression if mask[1] else self._held_expression
            self._held_viseme, self._held_expression = viseme, expression
        thrust = np.where(constrained[self._thrust], values[self._thrust], 0.0) * self._thrust_scale
        return FrameTargets(frame.number, self.fp_ids, disp, cmask, head, eyes, pupil, tongue_roll,
                            viseme, expression, sent, thrust)


def stream_fap_set(frames: Iterable[FapFrame]) -> set[int]:
    """The FAP numbers that any frame of a stream transmits (the ``used`` set of :class:`FapToMotion`)."""
    seen = np.zeros(N_FAPS, bool)
    for fr in frames:
        seen |= np.asarray(fr.mask, bool)
    return {int(i) + 1 for i in np.flatnonzero(seen)}
