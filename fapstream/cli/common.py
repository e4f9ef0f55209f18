"""What the ``fapplay`` commands share: the parser with one-line errors, verbosity and logging, the one-line
summary, flag values parsed with the flag named, banks by spec, play options from flags over ``--config``, and
the output flags and playing step of ``say`` and ``lipsync``."""

from __future__ import annotations

import argparse
import logging
import sys

from ..errors import ConfigError
from ..util.text import OneLineFormatter, one_line

EPILOG_MAIN = """\
other commands (fapplay COMMAND --help for each):
  fapplay info FILE.fap [--json]          summarise a .fap stream
  fapplay bank build|info|preview|export  build, inspect, preview and export expression banks
  fapplay encode MESHES.npz -o anim.fap   turn a mesh sequence into a FAP stream
  fapplay batch JOBS.yaml                 render many jobs from a YAML file
  fapplay check FILE.fap --golden DIR     compare rendered frames with reference PNGs
  fapplay eval                            compare the solvers on the built-in and ICT banks
  fapplay serve [FILE.fap|-|tcp:PORT|stomp://HOST:PORT/topic/T]
                                          play frames live to browser viewers
  fapplay send FILE.fap --to URL          send a stream live (ws:// to fapplay serve, stomp:// to Greta)
  fapplay say "text" -o clip.mp4          speak text (espeak-ng) and play the face saying it
  fapplay lipsync speech.wav -o clip.mp4  lip-sync a recording (PocketSphinx)
  fapplay track VIDEO -o out.fap          track a face in video into a FAP stream (MediaPipe)

examples:
  fapplay samples/smile.fap -o smile.mp4
  fapplay samples/speech.fap -o speech.mp4 --audio speech.wav --size 1280x720
  fapplay samples/blink_turn.fap -o turn.gif --size 320x240 --fps 12.5
  fapplay samples/surprise.fap -o still.png --frames 30:31 --camera yaw=35
  fapplay samples/visemes.fap -o frames/v_%04d.png --bank ict:ICT-FaceKit/FaceXModel
  fapplay samples/smile.fap --no-video --export-meshes smile.npz
  fapplay samples/smile.fap -o smile.mp4 --config configs/default.yaml --seed 3
"""


class Parser(argparse.ArgumentParser):
    """argparse with the project's one-line errors (``fapplay: error: ...``, exit 2) instead of usage dumps."""

    def error(self, message: str):
        """Print one line and exit 2 (a SystemExit that :func:`fapstream.cli.main` turns into its return code)."""
        command = self.prog.removeprefix("fapplay").strip()
        self.exit(2, f"fapplay: error: {command + ': ' if command else ''}{message} (see {self.prog} --help)\n")


def log_level(verbosity: int) -> int:
    """The ``fapstream`` logger's level: warnings only by default (the commands print their own one-line
    summary), errors only with --quiet, everything with --verbose."""
    return logging.ERROR if verbosity < 0 else logging.WARNING if verbosity == 0 else logging.DEBUG


def setup_logging(verbosity: int) -> None:
    """The ``fapstream`` logger writes ``fapplay: message`` lines to stderr at :func:`log_level`."""
    handler = logging.StreamHandler(sys.stderr)
    # one line a record, control characters escaped: a message may quote text from a file
    handler.setFormatter(OneLineFormatter("fapplay: %(message)s" if verbosity <= 0 else
                                          "fapplay: %(name)s: %(message)s"))
    root = logging.getLogger("fapstream")
    root.handlers[:] = [handler]
    root.setLevel(log_level(verbosity))
    root.propagate = False


def add_verbosity(p: argparse.ArgumentParser) -> None:
    """-q / -v, as ``args.verbosity`` (-1, 0, 1)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_const", const=-1, dest="verbosity", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_const", const=1, dest="verbosity", help="print debug detail")
    p.set_defaults(verbosity=0)


def print_summary(args, text: str) -> None:
    """The one-line summary of a command (not with --quiet)."""
    if args.verbosity >= 0:
        print(f"fapplay: {one_line(text)}", file=sys.stderr)


def flag(parse, value, name: str):
    """``parse(value)`` with its errors naming the flag ``name`` (``--cell: expected ...``)."""
    from ..pipeline.options import FlagWhere

    return parse(value, FlagWhere(name))


def load_bank(spec: str):
    """The bank a spec names (default, a .npz, ict, ict:PATH, dir:PATH)."""
    from ..bank.sources import load_bank

    return load_bank(spec)


def _bank_help() -> str:
    from ..pipeline.options import OPTIONS

    return OPTIONS["bank"].help.removesuffix(" [default]")


BANK_HELP = _bank_help()


def play_options(args, command: str = "play"):
    """PlayOptions from parsed flags over an optional --config file (flags win; --camera and --solver-option merge)."""
    from dataclasses import replace

    from ..pipeline.config import load_config
    from ..pipeline.options import PlayOptions, from_flags

    opts = load_config(args.config) if args.config else PlayOptions()
    return replace(opts, **from_flags(args, opts, command))


# -- say and lipsync ---------------------------------------------------------------------------------
def speech_outputs(p: argparse.ArgumentParser) -> None:
    """The flags say and lipsync share: what to write, the stream's rate and articulation, the face."""
    from ..pipeline.options import add_flags

    p.add_argument("-o", "--output", help="a player output (clip.mp4, clip.glb, sheet.png, ...), or a .fap")
    p.add_argument("--fap", metavar="OUT.fap", help="also write the FAP stream")
    p.add_argument("--fps", type=float, default=25.0, help="frame rate of the stream [25]")
    p.add_argument("--intensity", type=float, default=1.0, help="articulation, 0 (mumbled) .. 2 (exaggerated) [1]")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    add_flags(p, "say")
    add_verbosity(p)


def play_speech(args, phones, wav: str, tmp: str) -> str:
    """Write the stream (--fap, a .fap -o) and play it with ``wav`` as its sound (a player -o); the stream's path
    (in ``tmp`` when no flag keeps it), for say's --to."""
    from ..pipeline.outputs import is_fap_path
    from ..pipeline.speech import check_intensity, play_phones

    if not args.output and not args.fap and not getattr(args, "to", None) and not getattr(args, "wav", None):
        raise ConfigError("nothing to write: give -o OUT, --fap OUT.fap" +
                          (", --wav OUT.wav or --to URL" if hasattr(args, "to") else ""))
    intensity = flag(check_intensity, args.intensity, "--intensity")
    player = args.output and not is_fap_path(args.output)
    opts = play_options(args, "say") if player else None
    done = play_phones(phones, wav, args.output, fap=args.fap, fps=args.fps, intensity=intensity, options=opts,
                       workdir=tmp)
    if done.play is not None:
        res = done.play
        print_summary(args, f"wrote {args.output}: {res.frames} frames ({res.frames / res.fps:.2f} s) with its sound, "
                            f"{done.phones} phones")
    return done.fap
