"""The ``fapplay`` command line: one module per command, each a thin layer over the library.

``fapplay FILE.fap -o clip.mp4`` plays a stream (:mod:`.play`); the other jobs are subcommands, one module each
(:mod:`.info`, :mod:`.bank`, :mod:`.encode`, :mod:`.evaluate` for ``eval``, :mod:`.batch`, :mod:`.check`,
:mod:`.serve`, :mod:`.send`, :mod:`.say`, :mod:`.lipsync`, :mod:`.track`), each with ``add_parser(subparsers)`` and
``run(args) -> exit code``; :mod:`.common` holds what they share. :func:`main` parses, dispatches and turns
errors into exit codes: called from Python it returns the code and never exits.

May import: everything of the library (:mod:`fapstream.errors`, ``util``, ``mpeg4``, ``bank``, ``solvers``,
``render``, ``gltf``, ``pipeline``, ``live``, ``speech``, ``track``); nothing but ``__main__`` imports it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..errors import FapstreamError
from ..util.text import one_line
from . import bank, batch, check, encode, evaluate, info, lipsync, say, send, serve, track
from .common import EPILOG_MAIN, Parser, play_options, setup_logging
from .play import play_parser
from .play import run as play_run

__all__ = ["INTERNAL_ERROR", "SUBCOMMANDS", "build_parser", "main", "play_options", "play_parser"]

INTERNAL_ERROR = 70  # EX_SOFTWARE
MESSAGE_CHARS = 300  # an internal error's message, cut to one line of this length
ERROR_CHARS = 1000  # a user error's line: long enough for any message, short enough when it quotes a binary file

# the subcommands, in the order of their help: each module has add_parser(subparsers) and run(args)
SUBCOMMANDS = {"eval": evaluate, "info": info, "bank": bank, "encode": encode, "batch": batch, "check": check,
               "serve": serve, "send": send, "say": say, "lipsync": lipsync, "track": track}


def build_parser() -> argparse.ArgumentParser:
    """The parser of the subcommands (``fapplay COMMAND ...``)."""
    p = Parser(prog="fapplay", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG_MAIN)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module in SUBCOMMANDS.values():
        module.add_parser(sub).set_defaults(run=module.run)
    return p


def _exit_code(e: SystemExit) -> int:
    """The exit code a SystemExit asks for, as the interpreter would give it (a message: printed, code 1)."""
    if e.code is None or isinstance(e.code, int):
        return int(e.code or 0)
    print(e.code, file=sys.stderr)
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fapplay``; returns the exit code (argparse's exits, --help and --version included)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] in SUBCOMMANDS:
            args = build_parser().parse_args(argv)
        else:
            args = play_parser().parse_args(argv)
            args.run = play_run
    except SystemExit as e:  # a usage error (printed, 2), --help or --version (0)
        return _exit_code(e)
    setup_logging(args.verbosity)
    try:
        return int(args.run(args) or 0)
    except FapstreamError as e:
        print(f"fapplay: error: {one_line(str(e), ERROR_CHARS)}", file=sys.stderr)  # one line, whatever it quotes
        return 2
    except KeyboardInterrupt:
        print("fapplay: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except SystemExit as e:  # SIGTERM during a render (128 + the signal)
        return _exit_code(e)
    except BaseException as e:  # the last resort: a bug, never a user's input (the fuzz tests hold it to that)
        if args.verbosity > 0:
            import traceback

            traceback.print_exc()
        lines = " / ".join(part.strip() for part in str(e).splitlines() if part.strip())  # a traceback's text too
        print(f"fapplay: internal error: {type(e).__name__}: {one_line(lines, MESSAGE_CHARS)}; run with --verbose "
              f"for the traceback", file=sys.stderr)
        return INTERNAL_ERROR
