"""``fapplay encode MESHES.npz -o anim.fap``: a mesh sequence on a bank's topology as a FAP stream."""

from __future__ import annotations

import argparse

from .common import BANK_HELP, add_verbosity, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``encode`` parser."""
    p = sub.add_parser("encode", help="turn a mesh sequence into a FAP stream",
                       description="Encode a mesh sequence on a bank's topology as a standard FAP 2.1 stream: each "
                                   "linear FAP is its feature point's displacement along the FAP's axis in FAPU; head "
                                   "and eyeball rotations are estimated from the rigid motion.",
                       epilog="examples:\n  fapplay smile.fap --no-video --export-meshes smile.npz\n"
                              "  fapplay encode smile.npz --bank default -o smile_again.fap",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("meshes", help=".npz with positions (frames x vertices x 3) and optionally fps")
    p.add_argument("--bank", default="default", help=BANK_HELP + " [default]")
    p.add_argument("-o", "--output", required=True, help=".fap file to write")
    p.add_argument("--fps", type=float, help="frame rate [the file's fps, else 25]")
    p.add_argument("--no-rotations", action="store_true", help="do not estimate head/eye rotations")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Encode and write the stream."""
    from ..bank.encode import encode_file

    n = encode_file(args.meshes, args.bank, args.output, fps=args.fps, rotations=not args.no_rotations)
    print_summary(args, f"wrote {args.output}: {n} frames")
    return 0
