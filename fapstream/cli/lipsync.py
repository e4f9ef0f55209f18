"""``fapplay lipsync RECORDING.wav``: phone timings recognised in a recording (aligned to a transcript when one
is given), played as for ``say`` with the recording as the sound."""

from __future__ import annotations

import argparse

from ..errors import ConfigError
from .common import play_speech, speech_outputs


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``lipsync`` parser."""
    p = sub.add_parser("lipsync", help="lip-sync a recording: phone timings recognised from the audio",
                       description="Recognise phone timings in a recording with PocketSphinx (pip install "
                                   "'fapstream[speech]'): aligned to --text when given, free phone recognition "
                                   "otherwise; then visemes and lip FAPs as for fapplay say. A video output carries "
                                   "the recording as its sound.",
                       epilog="examples:\n  fapplay lipsync speech.wav --text \"the words spoken\" -o speech.fap\n"
                              "  fapplay lipsync speech.wav -o clip.mp4",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("audio", help="a WAV recording (any common rate and channel layout)")
    p.add_argument("--text", help="the transcript (alignment: much more accurate than recognition)")
    speech_outputs(p)
    return p


def run(args) -> int:
    """Recognise (or align), write and play."""
    from ..speech.recognise import align_or_recognise, recognise_phones
    from ..util.atomic import check_writable_folder, temporary_run_folder
    from .say import check_speech_args

    if args.text is not None and not args.text.strip():
        raise ConfigError("--text: the transcript is empty; expected the words spoken (leave --text out for free "
                          "phone recognition)")
    check_speech_args(args, {"recording": args.audio, "config": args.config})
    for target in (args.output, args.fap):
        if target:
            check_writable_folder(target)
    phones = align_or_recognise(args.audio, args.text) if args.text is not None else recognise_phones(args.audio)
    with temporary_run_folder("lipsync") as tmp:
        play_speech(args, phones, args.audio, tmp)
    return 0
