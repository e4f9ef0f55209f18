"""A FAP stream solved against a bank, kept compactly: one small record per frame on disk.

Solving is sequential (the GA warm-starts from the previous frame) and cheap; rendering is the
bottleneck and runs in parallel. So frames are solved into a memory-mapped file of records (bank
weights per region, the residual field's coefficients and the rigid pose, a few kilobytes a frame),
whatever the stream's length,
and every renderer reads the frames it needs from it: peak memory does not grow with the clip.

Solving and rendering overlap: :class:`SolvedStream` carries a counter of the frames solved so far,
shared with the render processes, and :meth:`SolvedFrames.positions` waits until its frame is
solved. So render workers start (GL context, bank load, shaders) while the first frames are solved,
and render each frame as soon as it is.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from ..bank.bank import Bank
from ..bank.posed import frame_positions
from ..errors import FapstreamError
from ..mpeg4.fapfile import FapFrame
from ..mpeg4.faps import FAPS
from ..mpeg4.motion import THRUST_FAPS, FapToMotion, FrameTargets
from ..solvers.base import Solver, make_solver
from ..util.atomic import process_alive

log = logging.getLogger(__name__)

FAILED = -1  # the solved-frame counter's value once the solve has failed: waiting renderers stop


def record_dtype(R: int, K: int, P: int, with_targets: bool, with_coef: bool = False) -> np.dtype:
    """The per-frame record: region weights, head and eye rotations, eye thrust (and targets, for solvers that
    add a displacement; the residual field's coefficients (P, 3), for solvers that add one)."""
    fields_ = [("weights", np.float32, (R, K)), ("head", np.float32, (3,)), ("eyes", np.float32, (2, 2)),
               ("thrust", np.float32, (2,))]
    if with_targets:
        fields_ += [("disp", np.float32, (P, 3)), ("mask", np.bool_, (P, 3))]
    if with_coef:
        fields_ += [("coef", np.float32, (P, 3))]
    return np.dtype(fields_)


@dataclass
class SolvedStream:
    """Where a solved stream lives: the bank file and the record file (paths, so it pickles), and the counter
    of frames solved so far (shared with render processes; None once the stream is complete on disk)."""

    bank_path: str
    records_path: str
    frames: int
    R: int
    K: int
    P: int
    with_targets: bool
    solver: str
    solver_options: dict
    solved: object | None = field(default=None, repr=False)  # multiprocessing Value('q') or None = all solved
    owner: int = field(default_factory=os.getpid)  # the solving process: a waiting renderer stops if it is gone
    with_coef: bool = False  # records carry residual field coefficients (the solver's adds_field)
    layout: str = "4"  # the region layout the (R, K) weights blend with (Bank.with_layout)

    def records(self, mode: str = "r") -> np.memmap:
        """The records as a memory map (F,) of :func:`record_dtype`."""
        return np.memmap(self.records_path, dtype=record_dtype(self.R, self.K, self.P, self.with_targets,
                                                               self.with_coef),
                         mode=mode, shape=(self.frames,))

    def wait_for(self, i: int, poll_s: float = 0.002) -> None:
        """Block until frame i is solved; FapstreamError if the solve failed."""
        c = self.solved
        if c is None:
            return
        waited = 0.0
        while True:
            n = c.value
            if n > i:
                return
            if n == FAILED:
                raise FapstreamError("the stream's solve failed before this frame (see the error above)")
            time.sleep(poll_s)
            waited += poll_s
            if waited >= 0.5:  # a killed solver cannot mark the stream failed: a renderer must not wait forever
                waited = 0.0
                if not process_alive(self.owner):
                    raise FapstreamError("the process solving the stream is gone")


def ignored_faps(bank: Bank, used: Iterable[int], movable: np.ndarray) -> dict[int, str]:
    """FAPs a stream uses that this bank cannot show, with the reason (reported once by the player)."""
    out = {}
    fp_row = {p: i for i, p in enumerate(bank.fp_ids)}
    for n in sorted(used):
        f = FAPS[n - 1]
        if f.kind == "linear" and n in THRUST_FAPS:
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
        elif f.kind == "high_level" and not any(k.startswith("viseme" if n == 1 else "expression")
                                                for k in bank.select):
            out[n] = "the bank has no labelled visemes/expressions"
    return out


def new_stream(bank: Bank, bank_path: str, solver: Solver, n_frames: int, records_path: str,
               shared: bool = False) -> SolvedStream:
    """An empty solved stream of ``n_frames`` records (with a process-shared counter when ``shared``)."""
    counter = None
    if shared:
        import multiprocessing as mp

        counter = mp.get_context("spawn").Value("q", 0, lock=False)  # one writer; readers only compare
    out = SolvedStream(bank_path, os.fspath(records_path), n_frames, solver.R, bank.K, bank.P,
                       solver.adds_displacement, solver.name, dict(solver.options), counter,
                       with_coef=solver.adds_field, layout=solver.layout)
    out.records("w+").flush()
    return out


def solve_into(stream: SolvedStream, bank: Bank, solver: Solver, frames: Iterable[FapFrame], masked: str = "zero",
               used: Iterable[int] | None = None, progress: Callable[[int], None] | None = None,
               cancelled: Callable[[], bool] | None = None) -> SolvedStream:
    """Solve every frame in order into ``stream``'s records, advancing its counter as each is written; stop
    early (the counter marking the stream failed) once ``cancelled()`` says so."""
    conv = FapToMotion(bank.fp_ids, bank.fapu, masked=masked, used=used)
    n_frames = stream.frames
    rec = stream.records("r+")
    counter = stream.solved
    solver.reset()
    i = -1
    try:
        for i, frame in enumerate(frames):
            if cancelled is not None and cancelled():
                if counter is not None:
                    counter.value = FAILED
                return stream
            if i >= n_frames:
                raise ValueError(f"the stream yielded more than the {n_frames} frames announced")
            t: FrameTargets = conv(frame)
            sol = solver.solve(t)
            r = rec[i]
            r["weights"] = sol.weights
            r["head"] = t.head
            r["eyes"] = t.eyes
            r["thrust"] = t.thrust
            if stream.with_targets:
                r["disp"] = t.disp
                r["mask"] = t.mask
            if stream.with_coef:
                r["coef"] = 0.0 if sol.coef is None else sol.coef
            if counter is not None:
                counter.value = i + 1  # a shared file mapping: the record is visible before the count says so
            if progress is not None:
                progress(i + 1)
        if i + 1 != n_frames:
            raise ValueError(f"the stream yielded {i + 1} frames, {n_frames} were announced")
        rec.flush()
    except BaseException:
        if counter is not None:
            counter.value = FAILED
        raise
    finally:
        del rec
    return stream


class SolvedFrames:
    """A render frame source over a solved stream: ``positions(i)`` builds frame i's mesh on demand.

    Picklable (paths and the shared counter); the bank and the records are opened lazily in whichever
    process renders, unless the bank is given (this process already has it).
    """

    def __init__(self, solved: SolvedStream, start: int = 0, stop: int | None = None, bank: Bank | None = None):
        self.solved = solved
        self.start = start
        self.stop = solved.frames if stop is None else stop
        self._bank = bank
        self._rec = None
        self._displacer = None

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
        return self._bank.with_layout(self.solved.layout) if self.solved.R > 1 else self._bank

    def warm(self) -> None:
        """Load what rendering needs (the bank) before the first frame is asked for."""
        _ = self.bank

    def record(self, i: int):
        """Frame i's record (relative to this source's start), once it is solved."""
        self.solved.wait_for(self.start + i)
        if self._rec is None:
            self._rec = self.solved.records("r")
        return self._rec[self.start + i]

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) float32 vertex positions of frame i (relative to this source's start)."""
        r = self.record(i)
        extra = self._displacement(r) if self.solved.with_targets or self.solved.with_coef else None
        return frame_positions(self.bank, r["weights"], r["head"], r["eyes"], r["thrust"], extra)

    def _displacement(self, r) -> np.ndarray:
        if self._displacer is None:
            self._displacer = make_solver(self.solved.solver, self.bank, **self.solved.solver_options)
        out = np.zeros((self.bank.V, 3), np.float32)
        if self.solved.with_targets:
            out += self._displacer.displacement(np.asarray(r["disp"], float), np.asarray(r["mask"], bool))
        if self.solved.with_coef:
            out += self._displacer.field(np.asarray(r["coef"]), np.float32)
        return out

    def slice(self, start: int, stop: int) -> "SolvedFrames":
        """The frames start..stop of this source, as a source of their own."""
        return SolvedFrames(self.solved, self.start + start, self.start + stop, self._bank)

    def close(self) -> None:
        """Drop the record map (before its folder goes)."""
        self._rec = None
