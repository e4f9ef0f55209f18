"""A FAP stream solved against a bank, kept compactly: one small record per frame on disk.

Solving is sequential (the GA warm-starts from the previous frame) and cheap; rendering is the
bottleneck and runs in parallel. So the stream is solved first into a memory-mapped file of records
(bank weights per region and the rigid pose, a few hundred bytes a frame), whatever its length,
and renderers read the frames they need from it: peak memory does not grow with the clip.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..bank.bank import Bank
from ..face.pose import apply_pose
from ..mpeg4.fapfile import FapFrame
from ..mpeg4.faps import FAPS
from ..mpeg4.motion import FapToMotion, FrameTargets
from ..solve.base import Solver

log = logging.getLogger(__name__)


def record_dtype(R: int, K: int, P: int, with_targets: bool) -> np.dtype:
    """The per-frame record: region weights, head and eye rotations, eye thrust (and targets for rbf)."""
    fields = [("weights", np.float32, (R, K)), ("head", np.float32, (3,)), ("eyes", np.float32, (2, 2)),
              ("thrust", np.float32, (2,))]
    if with_targets:
        fields += [("disp", np.float32, (P, 3)), ("mask", np.bool_, (P, 3))]
    return np.dtype(fields)


@dataclass
class SolvedStream:
    """Where a solved stream lives: the bank file and the record file (both paths, so it pickles)."""

    bank_path: str
    records_path: str
    frames: int
    R: int
    K: int
    P: int
    with_targets: bool
    solver: str
    solver_options: dict

    def records(self, mode: str = "r") -> np.memmap:
        """The records as a memory map (F,) of :func:`record_dtype`."""
        return np.memmap(self.records_path, dtype=record_dtype(self.R, self.K, self.P, self.with_targets),
                         mode=mode, shape=(self.frames,))


def ignored_faps(bank: Bank, used: Iterable[int], movable: np.ndarray) -> dict[int, str]:
    """FAPs a stream uses that this bank cannot show, with the reason (reported once by the player)."""
    out = {}
    fp_row = {p: i for i, p in enumerate(bank.fp_ids)}
    for n in sorted(used):
        f = FAPS[n - 1]
        if f.kind == "linear" and n in (27, 28):
            if not bank.eye_vertices:
                out[n] = "the face has no separate eyeballs"
        elif f.kind == "linear":
            if f.fp not in fp_row:
                out[n] = f"the face has no feature point {f.fp}"
            elif not movable[fp_row[f.fp]]:
                out[n] = f"no bank entry moves feature point {f.fp}"
        elif f.kind == "rotation" and n in (23, 24, 25, 26) and not bank.eye_vertices:
            out[n] = "the face has no separate eyeballs"
        elif f.kind in ("scale", "tongue_roll"):
            out[n] = "not supported by the bank's rig"
        elif f.kind == "high_level" and not any(k.startswith("viseme" if n == 1 else "expression") for k in bank.select):
            out[n] = "the bank has no labelled visemes/expressions"
    return out


def solve_stream(bank: Bank, bank_path: str, solver: Solver, frames: Iterable[FapFrame], n_frames: int,
                 records_path: str, masked: str = "zero", used: Iterable[int] | None = None,
                 progress: Callable[[int], None] | None = None) -> SolvedStream:
    """Solve every frame in order and write the records; ``n_frames`` is how many ``frames`` yields."""
    conv = FapToMotion(bank.fp_ids, bank.fapu, masked=masked, used=used)
    with_targets = solver.name == "rbf"
    out = SolvedStream(bank_path, os.fspath(records_path), n_frames, solver.R, bank.K, bank.P, with_targets,
                       solver.name, {})
    rec = out.records("w+")
    thrust_rows = [bank.fp_ids.index(p) if p in bank.fp_ids else -1 for p in ("3.5", "3.6")]
    solver.reset()
    i = -1
    for i, frame in enumerate(frames):
        if i >= n_frames:
            raise ValueError(f"the stream yielded more than the {n_frames} frames announced")
        t: FrameTargets = conv(frame)
        sol = solver.solve(t)
        r = rec[i]
        r["weights"] = sol.weights
        r["head"] = t.head
        r["eyes"] = t.eyes
        r["thrust"] = [t.disp[p, 2] if p >= 0 else 0.0 for p in thrust_rows]
        if with_targets:
            r["disp"] = t.disp
            r["mask"] = t.mask
        if progress is not None:
            progress(i + 1)
    if i + 1 != n_frames:
        raise ValueError(f"the stream yielded {i + 1} frames, {n_frames} were announced")
    rec.flush()
    del rec
    return out


class StreamFrames:
    """A render frame source over a solved stream: ``positions(i)`` builds frame i's mesh on demand.

    Picklable (paths only); the bank and the records are opened lazily in whichever process renders.
    """

    def __init__(self, solved: SolvedStream, start: int = 0, stop: int | None = None):
        self.solved = solved
        self.start = start
        self.stop = solved.frames if stop is None else stop
        self._bank: Bank | None = None
        self._rec = None
        self._rbf = None

    def __getstate__(self):
        return {"solved": self.solved, "start": self.start, "stop": self.stop}

    def __setstate__(self, state):
        self.__init__(state["solved"], state["start"], state["stop"])

    def __len__(self) -> int:
        return self.stop - self.start

    @property
    def bank(self) -> Bank:
        """The bank (loaded on first use)."""
        if self._bank is None:
            self._bank = Bank.load(self.solved.bank_path)
        return self._bank

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) float32 vertex positions of frame i (relative to this source's start)."""
        if self._rec is None:
            self._rec = self.solved.records("r")
        r = self._rec[self.start + i]
        bank = self.bank
        pos = bank.positions(np.asarray(r["weights"]), np.float32)
        if self.solved.with_targets:
            pos += self._rbf_disp(r)
        if bank.eye_vertices and np.any(r["thrust"]):
            for side, dz in zip(("L", "R"), r["thrust"]):
                if side in bank.eye_vertices:
                    pos[bank.eye_vertices[side], 2] += dz
        head = np.asarray(r["head"], float)
        pos = apply_pose(pos, bank.head_pivot, head, np.asarray(r["eyes"], float), bank.eye_vertices,
                         bank.eye_centres, bank.head_follow if head.any() else None)
        return pos.astype(np.float32)

    def _rbf_disp(self, r) -> np.ndarray:
        from ..solve.base import make_solver

        if self._rbf is None:
            self._rbf = make_solver("rbf", self.bank)
        prob = self._rbf.problem_from(np.asarray(r["disp"], float), np.asarray(r["mask"], bool))
        if prob.M == 0:
            return np.zeros((self.bank.V, 3))
        return self._rbf._solve(prob)[1]

    def slice(self, start: int, stop: int) -> "StreamFrames":
        """The frames start..stop of this source, as a source of their own."""
        return StreamFrames(self.solved, self.start + start, self.start + stop)
