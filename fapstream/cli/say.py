"""``fapplay say TEXT``: speak text with espeak-ng and play the face saying it (or send it to a running serve)."""

from __future__ import annotations

import argparse
import os

from .common import flag, play_speech, print_summary, speech_outputs


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``say`` parser."""
    p = sub.add_parser("say", help="speak text with espeak-ng and play the face saying it",
                       description="Synthesise TEXT offline with espeak-ng (pip install 'fapstream[speech]'; GPL-3), "
                                   "turn the synthesiser's own phoneme timings into MPEG-4 visemes and lip FAPs with "
                                   "coarticulation, and play them with the sound.",
                       epilog="examples:\n  fapplay say \"Hello, I am a talking face.\" -o hello.mp4\n"
                              "  fapplay say \"Papa, fifi, mama, sushi.\" --fap papa.fap --wav papa.wav\n"
                              "  fapplay say \"Live now.\" --to ws://127.0.0.1:8765/ingest   # to a running serve",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("text", help="what to say")
    p.add_argument("--voice", default="en-us", help="espeak-ng voice [en-us]")
    p.add_argument("--rate", type=int, default=175, metavar="WPM", help="words per minute [175]")
    p.add_argument("--wav", metavar="OUT.wav", help="also write the synthesised audio")
    p.add_argument("--to", metavar="URL",
                   help="send the frames in real time: to a running fapplay serve (ws://HOST:PORT/ingest, the audio "
                        "too, for its viewers) or a Greta topic (stomp://HOST:PORT/topic/greta.FAP, frames only)")
    p.add_argument("--token", help="the server's token, with --to")
    speech_outputs(p)
    return p


def run(args) -> int:
    """Synthesise, write and play; then send to --to."""
    from ..speech.espeak import synthesize, write_wav
    from ..util.atomic import check_writable_folder, temporary_run_folder

    check_speech_args(args, {"config": args.config})
    for target in (args.output, args.fap, args.wav):
        if target:
            check_writable_folder(target)
    speech = synthesize(args.text, voice=args.voice, rate_wpm=args.rate)
    with temporary_run_folder("say") as tmp:
        wav = args.wav or os.path.join(tmp, "speech.wav")
        write_wav(wav, speech.samples, speech.rate)
        fap = play_speech(args, speech.phones, wav, tmp)
        if args.to:
            from ..live.send import send_stream, sends_audio

            n = send_stream(args.to, fap, wav, token=args.token)
            print_summary(args, f"sent {n} frames{' and the audio' if sends_audio(args.to) else ''} to {args.to}")
    return 0


def check_speech_args(args, inputs: dict) -> None:
    """What say and lipsync check before any synthesis or recognition: --fps and --intensity in range, and no
    output (-o and its side files, --fap, --wav) is an input (``inputs`` by role) or another output."""
    from ..pipeline.speech import check_fps, check_intensity, check_speech_files

    flag(check_fps, args.fps, "--fps")
    flag(check_intensity, args.intensity, "--intensity")
    check_speech_files(inputs, args.output, args.fap, getattr(args, "wav", None))
