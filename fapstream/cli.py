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
  fapplay bank build|info|preview    build, inspect and preview expression banks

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


# -- bank ------------------------------------------------------------------------------------------
BANK_HELP = ("a bank file (.npz) or a rig word: default (built-in head, default recipes), default@rig "
             "(one entry per action unit), ict:PATH[@rig], dir:PATH[@RECIPES.yaml]")


def _bank_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("bank", help="build, inspect and preview expression banks",
                       description="Build, inspect and preview expression banks.",
                       epilog="examples:\n  fapplay bank build --rig default -o head.npz\n"
                              "  fapplay bank build --rig ict:../ICT-FaceKit/FaceXModel --recipes rig -o ict_rig.npz\n"
                              "  fapplay bank info head.npz --json\n  fapplay bank preview default -o sheet.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bank_command", metavar="ACTION", required=True)
    b = bsub.add_parser("build", help="build a bank from a rig and recipes")
    b.add_argument("--rig", default="default", help="default, ict:PATH (ICT-FaceKit folder or archive) or dir:PATH "
                   "(a folder of meshes with one topology and fp.yaml)")
    b.add_argument("--recipes", default=None, help="recipe YAML, 'default', or 'rig' for one entry per shape "
                   "target (default: 'default' for default/ict rigs, 'rig' for dir: rigs)")
    b.add_argument("-o", "--output", required=True, help="bank file to write (.npz)")
    _add_verbosity(b)
    b.set_defaults(run=_bank_build)
    i = bsub.add_parser("info", help="describe a bank")
    i.add_argument("bank", help=BANK_HELP)
    i.add_argument("--json", action="store_true", help="print JSON (stable keys: vertices, faces, labels, fp, fapu, ...)")
    _add_verbosity(i)
    i.set_defaults(run=_bank_info)
    v = bsub.add_parser("preview", help="render a labelled contact sheet of every bank entry")
    v.add_argument("bank", help=BANK_HELP)
    v.add_argument("-o", "--output", required=True, help="PNG to write")
    v.add_argument("--cell", default="256x320", help="size of one cell, WxH (multiples of 16; default 256x320)")
    v.add_argument("--columns", type=int, default=8, help="cells per row (default 8)")
    v.add_argument("--yaw", type=float, default=0.0, help="camera yaw in degrees (35 for a 3/4 view)")
    v.add_argument("--gl", default="auto", choices=("auto", "egl", "osmesa"), help="OpenGL platform")
    _add_verbosity(v)
    v.set_defaults(run=_bank_preview)
    return p


def _bank_build(args) -> int:
    from .face.bank import build_bank
    from .face.recipes import RIG
    from .face.sources import load_rig

    rig = load_rig(args.rig)
    recipes = args.recipes or (RIG if args.rig.startswith("dir:") else "default")
    bank = build_bank(rig, recipes)
    bank.save(args.output)
    log.info("wrote %s: %d entries, %d vertices, %d feature points", args.output, bank.K, bank.V, bank.P)
    return 0


def _bank_info(args) -> int:
    from .face.inspect import bank_summary

    d = bank_summary(_load_bank(args.bank))
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"bank      {d['name']} ({d['kind']})\nvertices  {d['vertices']}\nfaces     {d['faces']}\n"
              f"entries   {len(d['labels'])}: {', '.join(d['labels'])}\n"
              f"FPs       {len(d['fp'])}: {', '.join(d['fp'])}\n"
              f"FAPU      " + ", ".join(f"{k}={v:.4g}" for k, v in d["fapu"].items()) + f" {d['units']}\n"
              f"regions   {', '.join(d['regions'])}\nparts     {', '.join(d['parts'])}\n"
              f"FAP 2     {d['fap2']}\nFAP 1     {d['fap1']}")
    return 0


def _bank_preview(args) -> int:
    from .face.preview import contact_sheet

    w, h = _size(args.cell, "--cell")
    contact_sheet(_load_bank(args.bank), args.output, cell=(w, h), columns=args.columns, yaw=args.yaw, gl=args.gl)
    log.info("wrote %s", args.output)
    return 0


def _load_bank(spec: str):
    from .face.sources import load_bank

    return load_bank(spec)


def _size(text: str, flag: str) -> tuple[int, int]:
    from .errors import ConfigError

    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"{flag}: expected WxH (e.g. 640x480), got {text!r}") from None
    if w <= 0 or h <= 0 or w % 16 or h % 16:
        raise ConfigError(f"{flag}: expected WxH with multiples of 16, got {text}")
    return w, h


SUBCOMMANDS: dict[str, tuple[Callable, Callable]] = {
    "info": (_info_parser, _info_run),
    "bank": (_bank_parser, None),
}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (subcommands)."""
    p = argparse.ArgumentParser(prog="fapplay", description="MPEG-4 facial animation player.",
                                epilog=EPILOG_MAIN, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"fapstream {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for make, run in SUBCOMMANDS.values():
        sp = make(sub)
        if run is not None:
            sp.set_defaults(run=run)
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
