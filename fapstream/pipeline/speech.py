"""Playing timed phones: their FAP stream written where asked, and played with the speech as its sound.

What follows once phone timings are known (synthesised from text or recognised in a recording): the stream
goes to a .fap file (the ``fap`` argument, a ``.fap`` output, or a working folder when neither keeps it), and a
player output (video, images, glTF) is played from that stream with the audio as its sound. No output may be an
input or another output (:func:`check_speech_files`, which the commands also run before synthesis or recognition).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, replace
from typing import Iterable

from ..mpeg4.fapfile import FPS_RANGE
from ..speech.stream import write_phones_fap
from ..speech.timing import Phone
from ..util.atomic import temporary_run_folder
from .options import FieldWhere, PlayOptions, Where
from .outputs import is_fap_path
from .play import PlayResult, write_and_play

__all__ = ["INTENSITY_RANGE", "SpeechPlay", "check_fps", "check_intensity", "check_speech_files", "play_phones"]

INTENSITY_RANGE = (0.0, 2.0)  # 0: mumbled, 1: as spoken, 2: exaggerated


@dataclass(frozen=True)
class SpeechPlay:
    """What :func:`play_phones` wrote: the stream (None when it lived in a folder of its own), the play of a
    player output (None without one) and how many phones it carried."""

    fap: str | None
    play: PlayResult | None
    phones: int


def check_intensity(value, where: Where | None = None) -> float:
    """The articulation gain, checked to lie in :data:`INTENSITY_RANGE` (a ConfigError naming ``where``)."""
    lo, hi = INTENSITY_RANGE
    if not lo <= value <= hi:
        raise (where or FieldWhere("intensity")).error(f"expected {lo:g}..{hi:g}, got {value:g}")
    return float(value)


def check_fps(value, where: Where | None = None) -> float:
    """The stream's frame rate, checked to be a finite number in the .fap format's range (a ConfigError naming
    ``where``), before any synthesis or recognition."""
    lo, hi = FPS_RANGE
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise (where or FieldWhere("fps")).error(f"expected frames per second, {lo:g} to {hi:g}, got {value!r}")
    return float(value)


def check_speech_files(inputs: dict, output: str | os.PathLike | None, fap: str | os.PathLike | None = None,
                       wav: str | os.PathLike | None = None) -> None:
    """Before any work: no output of a speech run (``output`` and its side files, the ``fap`` stream, the
    synthesised ``wav``) is one of ``inputs`` (role -> path: the recording, a config file) or another output."""
    from ..util.paths import check_distinct

    outs: dict = {}
    if output is not None:
        output = os.fspath(output)
        if is_fap_path(output):
            outs["output"] = output
        else:
            from .outputs import output_for

            outs.update(output_for(output).files(output, 1))  # its side files (a .gltf's buffer) too
    outs["stream output"] = fap
    outs["audio output"] = wav
    check_distinct(inputs, outs)


def play_phones(phones: Iterable[Phone], audio: str | os.PathLike | None, output: str | os.PathLike | None = None,
                *, fap: str | os.PathLike | None = None, fps: float = 25.0, intensity: float = 1.0,
                options: PlayOptions | None = None, workdir: str | os.PathLike | None = None) -> SpeechPlay:
    """Write the FAP stream of ``phones`` to ``fap`` and to a ``.fap`` ``output``, and play a player ``output``
    with ``audio`` as its sound. Without ``fap`` or a ``.fap`` output the stream goes to ``workdir``
    (``speech.fap``; kept, so a caller can send it on) or to a temporary folder removed on return."""
    phones = list(phones)
    intensity = check_intensity(intensity)
    fps = check_fps(fps)
    output = None if output is None else os.fspath(output)
    fap = None if fap is None else os.fspath(fap)
    check_speech_files({"audio": audio}, output, fap)
    in_temp = workdir is None and not (fap or is_fap_path(output))  # nothing keeps the stream
    with contextlib.ExitStack() as stack:
        # (with a .fap to write and no workdir the stream needs no folder)
        folder = stack.enter_context(temporary_run_folder("speech")) if in_temp else os.fspath(workdir or "")
        player_options = replace(options or PlayOptions(), audio=None if audio is None else os.fspath(audio))
        stream, result = write_and_play(lambda path: write_phones_fap(path, phones, fps=fps, intensity=intensity),
                                        output, fap, player_options, folder, "speech.fap", always=True)
        kept = None if in_temp else stream
    return SpeechPlay(fap=kept, play=result, phones=len(phones))
