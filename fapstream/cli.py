"""The ``fapplay`` command line: a thin layer over the library.

``fapplay FILE.fap -o clip.mp4`` plays a stream; the other jobs are subcommands (``info``, ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Callable, Sequence

from . import __version__
from .errors import FapstreamError

log = logging.getLogger("fapstream")

EPILOG_MAIN = """\
subcommands:
  fapplay info FILE.fap [--json]     summarise a .fap stream

examples:
  fapplay info samples/smile.fap
  fapplay info samples/smile.fap --json
"""


def _setup_logging(verbosity: int) -> None:
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    if verbosity < 0:
        level = logging.ERROR
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("fapplay: %(message)s" if verbosity <= 0 else
                                           "fapplay: %(name)s: %(message)s"))
    root = logging.getLogger("fapstream")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _add_verbosity(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_const", const=-1, dest="verbosity", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_const", const=1, dest="verbosity", help="print debug detail")
    p.set_defaults(verbosity=0)


# -- info --------------------------------------------------------------------------------------------
def _info_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("info", help="summarise a .fap file", description="Summarise a .fap stream: version, "
                       "fps, frames, duration, FAPs used with their value ranges, and the reader's warnings.",
                       epilog="examples:\n  fapplay info samples/smile.fap\n  fapplay info anim.fap --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help=".fap file")
    p.add_argument("--json", action="store_true", help="print JSON (a stable interface: version, fps, frames, "
                   "duration_s, faps_used, warnings, ...)")
    p.add_argument("--strict", action="store_true", help="reject non-standard syntax instead of warning")
    _add_verbosity(p)
    return p


def _info_run(args) -> int:
    from .info import fap_info

    logging.getLogger("fapstream").setLevel(logging.ERROR)  # the summary lists the warnings itself
    info = fap_info(args.file, strict=args.strict)
    if args.json:
        print(json.dumps(info.to_json(), indent=2))
    else:
        print(info.to_text())
    return 0


SUBCOMMANDS: dict[str, tuple[Callable, Callable]] = {
    "info": (_info_parser, _info_run),
}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (subcommands)."""
    p = argparse.ArgumentParser(prog="fapplay", description="MPEG-4 facial animation player.",
                                epilog=EPILOG_MAIN, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"fapstream {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for make, run in SUBCOMMANDS.values():
        make(sub).set_defaults(run=run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fapplay``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "run", None) is None:
        parser.print_help()
        return 2
    _setup_logging(args.verbosity)
    try:
        return int(args.run(args) or 0)
    except FapstreamError as e:
        print(f"fapplay: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fapplay: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
