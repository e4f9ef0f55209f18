"""Outputs chosen by extension, from one table.

Each kind of output the player writes is an :class:`Output` registered for its extensions with
:func:`register`: it checks a target before anything is solved (:meth:`Output.check`, whose result
:func:`~fapstream.pipeline.prepare.prepare` keeps with the handler), says how many render processes it will
start (:meth:`Output.workers`, so the player writes the bank file for them only when needed), names every file
it writes (:meth:`Output.files`: a ``.gltf``'s buffer, a sequence's frames; what prepare keeps clear of the
inputs) and writes the solved frames (:meth:`Output.write`). Rendered outputs (the kinds of
:data:`fapstream.render.writers.KINDS`: ``.mp4`` and the other video containers, ``.gif``, ``.png`` — one frame,
or a contact sheet of a clip — and ``%04d.png`` sequences) share one handler over
:func:`fapstream.render.render_clip`, checked by :func:`fapstream.render.writers.check_target`; exporters
that write no pixels (an animated ``.glb``; ARKit-52 weights, ``.csv`` and ``.json``) register their own.
"""

from __future__ import annotations

import logging
import os
from typing import Callable

import numpy as np

from ..bank.arkit import CAPTURE_SUFFIXES
from ..errors import ConfigError
from ..gltf import GLTF_SUFFIXES, MESHOPT
from ..render.writers import SUFFIXES, audio_needs_video, check_target, output_kind, unknown_kind
from ..util.atomic import check_writable_folder
from ..util.paths import Numbered

log = logging.getLogger(__name__)


class Output:
    """One kind of output: checks its target, says its render processes, writes solved frames."""

    name = "?"
    phase = "render"  # what writing is called in timings and progress
    # whether frames may carry the residual step's smooth field (a per-frame displacement beyond bank weights)
    carries_field = True

    def check(self, path: str, n_frames: int, prepared):
        """Raise now (a one-line FapstreamError) if ``path`` cannot be written for this play; return what
        :meth:`write` needs of the check (``Prepared.target``), or None."""
        check_writable_folder(path)
        return None

    def check_prepared(self, path: str, prepared) -> None:
        """Raise now if the loaded bank or the solver cannot make this output (after :meth:`check`)."""

    def files(self, path: str, n_frames: int) -> dict:
        """Every file writing ``path`` makes, by role (a path, or a :class:`~fapstream.util.paths.Numbered` set):
        the output itself, and its side files."""
        return {"output": path}

    def workers(self, path: str, n_frames: int, requested: int | None) -> int:
        """How many render processes :meth:`write` starts besides this one (0: none)."""
        return 0

    def write(self, prepared, source, path: str, progress: Callable[[int], None] | None = None) -> int:
        """Write the solved frames of ``source`` to ``path``; returns the render processes used."""
        raise NotImplementedError


class RenderedOutput(Output):
    """Video, GIF, PNG (frame or contact sheet) and PNG sequences: rendered by :func:`fapstream.render.render_clip`."""

    name = "rendered"

    def check(self, path: str, n_frames: int, prepared):
        """The target as render_clip checks it (kind, folder, encoder, x264 options, audio); returns its
        :class:`~fapstream.render.writers.Target`."""
        o = prepared.options
        target = check_target(path, audio=o.audio, crf=o.crf, preset=o.preset)
        if o.weights_only:
            raise ConfigError(f"output {path}: the weights_only option makes a .glb or .gltf animation; a rendered "
                              "output needs the mesh")
        return target

    def files(self, path: str, n_frames: int) -> dict:
        """A ``%04d.png`` sequence: every name of the pattern in its folder (the frames written, and those of an
        earlier, longer render, which the sequence writer removes)."""
        return {"output": Numbered(path)} if output_kind(path) == "png-sequence" else {"output": path}

    def workers(self, path: str, n_frames: int, requested: int | None) -> int:
        """The processes render_clip starts (the same rule it applies); this process renders the first range."""
        from ..render.clip import resolve_workers

        return resolve_workers(requested, n_frames, output_kind(path))

    def write(self, prepared, source, path: str, progress: Callable[[int], None] | None = None) -> int:
        """Render every frame into ``path`` (the target prepare checked, if it is that one)."""
        from ..render.clip import render_clip

        b, o = prepared.bank, prepared.options
        target = prepared.target
        output = target if target is not None and target.path == path else path
        res = render_clip(source, b.faces, b.neutral, b.face_part, b.part_names, prepared.settings, output,
                          fps=prepared.fps, workers=o.workers, audio=o.audio, progress=progress, crf=o.crf,
                          preset=o.preset, frame_vertices=prepared.framing)
        return res.workers


class PngOutput(RenderedOutput):
    """A ``.png``: the frame itself for a one-frame clip, a labelled contact sheet of a longer one (a
    ``%04d.png`` pattern is a sequence, rendered like a video)."""

    name = "png"

    def _sheet(self, path: str, n_frames: int) -> bool:
        return output_kind(path) == "png" and n_frames > 1

    def workers(self, path: str, n_frames: int, requested: int | None) -> int:
        """A sheet renders in this process."""
        return 0 if self._sheet(path, n_frames) else super().workers(path, n_frames, requested)

    def write(self, prepared, source, path: str, progress: Callable[[int], None] | None = None) -> int:
        """A sheet of SHEET_FRAMES frames spread over the clip, labelled with their output frame numbers; else as
        every rendered output."""
        if not self._sheet(path, len(source)):
            return super().write(prepared, source, path, progress)
        from ..render import Renderer, save_png
        from ..render.sheet import sheet_frames, tile

        b = prepared.bank
        picks = sheet_frames(len(source))
        with Renderer(b.faces, b.neutral, b.face_part, b.part_names, prepared.settings, prepared.framing) as r:
            images = [r.render(source.positions(i)) for i in picks]
        save_png(tile(images, [f"frame {prepared.start + i}" for i in picks], columns=4), path)
        return 1


class GltfOutput(Output):
    """An animated glTF 2.0 asset (``.glb``, or ``.gltf`` + ``.bin``): the bank as morph targets and joints, the
    solved frames as one animation over them (:mod:`fapstream.gltf`); ``weights_only`` leaves the mesh out. A
    clip with its mesh carries only the targets it moves, stored as ``gltf_encoding`` says."""

    name = "gltf"
    phase = "write"
    carries_field = False  # the animation is morph weights: the residual step stays in the bank's span

    def check(self, path: str, n_frames: int, prepared) -> None:
        """The folder, and options that need pixels or a displacement field glTF cannot carry."""
        super().check(path, n_frames, prepared)
        from ..solvers.base import SOLVERS

        o = prepared.options
        if SOLVERS[o.solver].adds_displacement:
            raise ConfigError(f"output {path}: the {o.solver} solver adds a displacement field per frame, which glTF "
                              "morph targets cannot carry; choose a bank solver (ga, ga-paper, nnls)")
        if str(o.solver_options.get("residual", "")).lower() == "full":
            raise ConfigError(f"output {path}: residual=full adds a smooth field per frame that glTF morph weights "
                              "cannot carry; use residual=auto (the bank-span step, in weights) or residual=bank")
        if o.audio is not None:
            raise audio_needs_video(path)
        if o.gltf_encoding == MESHOPT:  # gltfpack is there and can make this output (an avatar: check_prepared)
            from ..gltf.meshopt import check

            check(path, o.weights_only, avatar=False)

    def files(self, path: str, n_frames: int) -> dict:
        """The asset, and a ``.gltf``'s buffer beside it."""
        return {"output": path, "output buffer": buffer_path(path)}

    def check_prepared(self, path: str, prepared) -> None:
        """The bank has targets to export, in a layout the solver's weights play on; an avatar bank's file is
        still the one it was built from (before anything is solved)."""
        from ..gltf.avatar import avatar_meta, check_avatar_source
        from ..gltf.targets import target_layout

        target_layout(prepared.solver.bank, self._layout(prepared))
        if avatar_meta(prepared.solver.bank) is not None:
            check_avatar_source(prepared.solver.bank)
            if prepared.options.gltf_encoding == MESHOPT:
                from ..gltf.meshopt import check

                check(path, prepared.options.weights_only, avatar=True)

    @staticmethod
    def _layout(prepared) -> str:
        from ..gltf.targets import SPLIT, WHOLE

        return SPLIT if prepared.solver.R > 1 else WHOLE

    def write(self, prepared, source, path: str, progress: Callable[[int], None] | None = None) -> int:
        """Collect the solved records and write the asset."""
        from ..gltf.writer import Animation, write_gltf

        n = len(source)
        recs = [source.record(i) for i in range(n)]
        if progress is not None:
            progress(n)
        o = prepared.options
        anim = Animation(np.stack([r["weights"] for r in recs]), np.stack([r["head"] for r in recs]),
                         np.stack([r["eyes"] for r in recs]), np.stack([r["thrust"] for r in recs]), prepared.fps,
                         o.keyframes.upper())
        extras = {"input": os.path.abspath(prepared.fap), "bank_spec": prepared.bank_label, "solver": o.solver,
                  "solver_options": dict(o.solver_options), "seed": o.seed, "fps": prepared.fps,
                  "frames": [prepared.start, prepared.end], "masked": o.masked}
        write_gltf(path, prepared.solver.bank, anim, layout=self._layout(prepared), weights_only=o.weights_only,
                   extras=extras, encoding=o.gltf_encoding, used_targets=True)
        return 0


class ArkitOutput(Output):
    """ARKit-52 weights per frame: Live Link Face CSV (``.csv``: its 63 columns, timecodes in its style from the
    play's frame times) or named weights in JSON (``.json``), with the head and eye angles of FAPs 48-50 and 23-26
    (:mod:`fapstream.bank.arkit`). On an ARKit-named bank the weights are the solved entries' (one weight per
    entry, as whole-entry glTF targets take them: :meth:`~fapstream.gltf.targets.TargetLayout.weights`); a bank
    that names no ARKit shapes gets them from a fitted mapping: the same stream solved again on
    :data:`~fapstream.bank.arkit.FITTED_BANK` with the default solver (said in a log line)."""

    name = "arkit"
    phase = "write"
    carries_field = False  # weights only: the residual step stays in the bank's span

    def check(self, path: str, n_frames: int, prepared) -> None:
        """The folder, and options that need pixels."""
        super().check(path, n_frames, prepared)
        o = prepared.options
        if o.audio is not None:
            raise audio_needs_video(path)
        if o.weights_only:
            raise ConfigError(f"output {path}: the weights_only option makes a .glb or .gltf animation; ARKit weights "
                              "hold no mesh already")

    def check_prepared(self, path: str, prepared) -> None:
        """An ARKit-named bank solved one weight per entry, or the fitted mapping's bank and solver."""
        from ..bank.arkit import is_arkit

        solver = prepared.solver
        if not is_arkit(solver.bank):
            self._fitted_solver(prepared)
            return
        if solver.adds_displacement or solver.adds_field:
            raise ConfigError(f"output {path}: the {solver.name} solver adds a displacement field per frame, which "
                              "ARKit weights cannot carry; choose a bank solver (ga, ga-paper, nnls) and residual=auto "
                              "or residual=bank")
        if solver.R > 1:
            raise ConfigError(f"output {path}: ARKit weights are one per shape, but the solver blends {solver.R} face "
                              "regions; solve the whole face (regions=off, the default on a rig bank)")

    @staticmethod
    def _fitted_solver(prepared):
        from ..bank.arkit import FITTED_BANK
        from ..bank.sources import load_bank
        from ..solvers.base import make_solver
        from .options import PlayOptions

        o = prepared.options
        return make_solver(PlayOptions().solver, load_bank(FITTED_BANK), seed=o.seed, fields=False)

    def write(self, prepared, source, path: str, progress: Callable[[int], None] | None = None) -> int:
        """Collect the solved frames (or solve the fitted mapping) and write the weights atomically."""
        from ..arkit import write_livelink_csv, write_weights_json
        from ..bank.arkit import FITTED_BANK, is_arkit, missing_shapes, solved_capture
        from ..gltf.targets import WHOLE, target_layout

        n = len(source)
        bank = prepared.solver.bank
        if is_arkit(bank):
            recs = np.stack([source.record(i) for i in range(n)])
            how = f"bank {bank.name}"
        else:
            solver = self._fitted_solver(prepared)
            recs = self._solve(prepared, solver)
            how = (f"a fitted mapping: bank {bank.name} names no ARKit shapes, so the stream is solved again on "
                   f"{FITTED_BANK} (solver {solver.name})")
            bank = solver.bank
        layout = target_layout(bank, WHOLE)
        weights = np.zeros((n, bank.K), np.float32)
        weights[:, layout.entry] = layout.weights(recs["weights"])
        missing = missing_shapes(bank)
        if not is_arkit(prepared.solver.bank) or missing:
            log.warning("%s: ARKit weights from %s%s", path, how,
                        f"; no entry for {', '.join(missing)} (written as 0)" if missing else "")
        capture = solved_capture(bank, weights, recs["head"], recs["eyes"], prepared.fps, prepared.start)
        (write_weights_json if os.path.splitext(path)[1].lower() == ".json" else write_livelink_csv)(path, capture)
        if progress is not None:
            progress(n)
        return 0

    @staticmethod
    def _solve(prepared, solver) -> np.ndarray:
        """The output range's records solved on the fitted mapping's bank (head and eye angles included)."""
        from ..util.atomic import temporary_run_folder
        from .frames import new_stream, solve_into

        o = prepared.options
        with temporary_run_folder("arkit") as tmp:
            stream = new_stream(solver.bank, os.path.join(tmp, "bank.npz"), solver, prepared.n,
                                os.path.join(tmp, "records.bin"))
            with prepared.fap_frames() as frames:
                solve_into(stream, solver.bank, solver, frames, masked=o.masked, used=prepared.info.faps_used)
            rec = stream.records("r")
            out = np.array(rec)
            del rec
        return out


def buffer_path(path: str) -> str | None:
    """The side buffer a glTF asset at ``path`` writes: ``NAME.bin`` beside a ``.gltf`` (None for a ``.glb``), as
    :func:`fapstream.gltf.writer.write_gltf` names it."""
    stem, ext = os.path.splitext(os.fspath(path))
    return stem + ".bin" if ext.lower() == ".gltf" else None


OUTPUTS: dict[str, Output] = {}


def register(suffixes: tuple[str, ...], handler: Output) -> Output:
    """Make ``handler`` the output for paths ending in any of ``suffixes`` (lower case, with the dot)."""
    for s in suffixes:
        OUTPUTS[s.lower()] = handler
    return handler


register(tuple(s for s, kind in SUFFIXES.items() if kind != "png"), RenderedOutput())
register(tuple(s for s, kind in SUFFIXES.items() if kind == "png"), PngOutput())
register(GLTF_SUFFIXES, GltfOutput())
register(CAPTURE_SUFFIXES, ArkitOutput())


def is_fap_path(path: str | os.PathLike | None) -> bool:
    """True for a path that names a .fap stream (any case) rather than a player output."""
    return path is not None and os.fspath(path).lower().endswith(".fap")


def output_for(path: str | os.PathLike) -> Output:
    """The output handler of ``path`` by its extension; ConfigError listing the known ones."""
    path = os.fspath(path)
    handler = OUTPUTS.get(os.path.splitext(path)[1].lower())
    if handler is None:
        raise unknown_kind(path, OUTPUTS)
    return handler

