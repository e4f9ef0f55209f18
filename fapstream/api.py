"""The Python API: play a stream, or solve it frame by frame, with the options the command line has.

    import fapstream

    fapstream.play("samples/smile.fap", "smile.mp4", size="320x240")
    for frame in fapstream.solve("samples/smile.fap", bank="default"):
        frame.number, frame.time, frame.weights, frame.positions   # positions: (V, 3), posed

Options are the play options by their YAML key names (``fapstream.PlayOptions``; ``fapplay --help`` lists
them as flags), given as the same values a YAML file holds (``size="320x240"``, ``frames="10:11"``,
``camera={"yaw": 35}``) or as typed values (``size=(320, 240)``). Bad input raises the
:class:`~fapstream.errors.FapstreamError` subclass whose one-line message the command line prints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Iterator

import numpy as np

from .errors import ConfigError
from .pipeline.options import OPTIONS, PlayOptions
from .pipeline.play import PlayResult

__all__ = ["PlayResult", "SolvedFrame", "options", "play", "solve"]


def options(base: PlayOptions | None = None, **values) -> PlayOptions:
    """PlayOptions from keyword values by YAML key name over ``base``, each checked by its option's parser."""
    return _unchecked(base, **values).check()


def _unchecked(base: PlayOptions | None = None, **values) -> PlayOptions:
    """PlayOptions of ``values`` over ``base``, names checked; the values are checked once, by the play."""
    unknown = sorted(set(values) - set(OPTIONS))
    if unknown:
        raise ConfigError(f"unknown option{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}: "
                          f"expected one of {', '.join(OPTIONS)}")
    base = base if base is not None else PlayOptions()
    current = {f.name: getattr(base, f.name) for f in fields(base)}
    return PlayOptions(**{**current, **values})


def play(fap: str | os.PathLike, output: str | os.PathLike | None = None, *, progress=None, bank=None,
         **option_values) -> PlayResult:
    """Play the .fap file ``fap`` into ``output`` (the kind follows its extension: .mp4, .gif, .png, a
    ``%04d.png`` pattern, .glb/.gltf) and/or ``export_meshes``; returns what was done.

    ``bank`` is a bank word or file (an option like the others) or a loaded :class:`~fapstream.bank.bank.Bank`;
    ``progress(phase, done, total)`` is called as frames are solved and written. Without ``output`` nothing is
    rendered (``video`` defaults to False), so give ``export_meshes``.
    """
    from .bank.bank import Bank
    from .pipeline.play import play as run_play

    loaded = bank if isinstance(bank, Bank) else None
    if bank is not None and loaded is None:
        option_values["bank"] = bank
    option_values.setdefault("video", output is not None)
    return run_play(fap, output, _unchecked(**option_values), progress=progress, bank=loaded)


@dataclass(frozen=True)
class SolvedFrame:
    """One solved frame of :func:`solve`."""

    number: int  # output frame number (the first frame of the range is ``frames``' START, else 0)
    time: float  # seconds: number / the output frame rate
    weights: np.ndarray  # (R, K) bank weights: a row per face region of the solver's layout, a column per entry
    positions: np.ndarray  # (V, 3) float32 posed mesh (head and eye rotations applied), model units
    labels: tuple[str, ...]  # the bank entries, in the order of the weights' columns


def solve(fap: str | os.PathLike, bank="default", **option_values) -> Iterator[SolvedFrame]:
    """Solve the .fap file ``fap`` frame by frame against ``bank`` (a bank word, file or loaded Bank): an
    iterator of :class:`SolvedFrame`, read and solved as it is consumed, so a stream of any length never sits
    in memory. Takes the play options that matter for solving (``solver``, ``solver_options``, ``seed``,
    ``masked``, ``fps``, ``frames``, ``strict``); the frames' positions are what ``export_meshes`` writes.
    Everything is checked before the first frame is yielded."""
    from .bank.bank import Bank
    from .mpeg4.motion import FapToMotion
    from .pipeline.prepare import prepare

    loaded = bank if isinstance(bank, Bank) else None
    if loaded is None:
        option_values["bank"] = os.fspath(bank)
    prepared = prepare(fap, _unchecked(**option_values), bank=loaded, render=False)
    return _solved_frames(prepared, FapToMotion)


def _solved_frames(prepared, motion) -> Iterator[SolvedFrame]:
    bank, solver, opts = prepared.bank, prepared.solver, prepared.options
    conv = motion(bank.fp_ids, bank.fapu, masked=opts.masked, used=prepared.info.faps_used)
    labels = tuple(bank.labels)
    solver.reset()
    with prepared.fap_frames() as frames:
        for i, frame in enumerate(frames):
            sol = solver.solve(conv(frame))
            number = prepared.start + i
            yield SolvedFrame(number, number / prepared.fps, np.array(sol.weights, copy=True),
                              solver.positions(sol, np.float32), labels)
