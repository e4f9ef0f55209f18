"""``fapplay encode MESHES.npz -o anim.fap``: a mesh sequence on a bank's topology as a FAP stream; ``fapplay encode
capture.csv --bank ict -o anim.fap``: an ARKit-52 capture (Live Link Face CSV, named weights in CSV or JSON) as one."""

from __future__ import annotations

import argparse
import logging
import os

from .common import BANK_HELP, add_verbosity, print_summary

log = logging.getLogger("fapstream.cli")


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``encode`` parser."""
    p = sub.add_parser("encode", help="turn a mesh sequence or an ARKit capture into a FAP stream",
                       description="Encode a mesh sequence on a bank's topology as a standard FAP 2.1 stream: each "
                                   "linear FAP is its feature point's displacement along the FAP's axis in FAPU; head "
                                   "and eyeball rotations are estimated from the rigid motion. An ARKit-52 capture "
                                   "(.csv: Live Link Face or named weights; .json: named weights per frame, "
                                   "MediaPipe's too) is made into meshes through an ARKit-named bank first (ict, "
                                   "ict@rig, an avatar), with its head and eye angles, at its own frame rate.",
                       epilog="examples:\n  fapplay smile.fap --no-video --export-meshes smile.npz\n"
                              "  fapplay encode smile.npz --bank default -o smile_again.fap\n"
                              "  fapplay encode take.csv --bank ict -o take.fap",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("meshes", help=".npz with positions (frames x vertices x 3) and optionally fps, or an ARKit "
                                  "capture (.csv, .json)")
    p.add_argument("--bank", default="default", help=BANK_HELP + " [default]")
    p.add_argument("-o", "--output", required=True, help=".fap file to write")
    p.add_argument("--fps", type=float, help="frame rate [the file's, else 25 for meshes and 60 for a capture]")
    p.add_argument("--no-rotations", action="store_true", help="do not encode head/eye rotations")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Encode and write the stream."""
    from ..bank.arkit import CAPTURE_SUFFIXES, encode_capture
    from ..bank.encode import encode_file

    if os.path.splitext(args.meshes)[1].lower() in CAPTURE_SUFFIXES:
        done = encode_capture(args.meshes, args.bank, args.output, fps=args.fps, rotations=not args.no_rotations)
        for warning in done.warnings:
            log.warning("%s", warning)
        print_summary(args, f"wrote {args.output}: {done.frames} frames at {done.fps:g} fps (meshes through bank "
                            f"{done.source_bank})")
        return 0
    n = encode_file(args.meshes, args.bank, args.output, fps=args.fps, rotations=not args.no_rotations)
    print_summary(args, f"wrote {args.output}: {n} frames")
    return 0
