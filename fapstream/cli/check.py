"""``fapplay check FILE.fap --golden DIR``: render chosen frames and compare them with golden PNGs (exit 1 on a
difference), or write the goldens."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import ConfigError
from .common import add_verbosity, flag, play_options, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``check`` parser."""
    p = sub.add_parser("check", help="compare rendered frames with reference PNGs",
                       description="Frame-regression test: render chosen frames of a .fap (only those; the stream is "
                                   "solved up to them) and compare them with golden PNGs DIR/frame_NNNN.png. "
                                   "Exit 0 if every frame matches, 1 if any differs (actual, expected and difference "
                                   "images are written to DIR/_failures/), 2 on an error. --update writes the "
                                   "goldens and DIR/golden.json (the options they were made with).",
                       epilog="examples:\n"
                              "  fapplay check samples/smile.fap --golden out/golden/smile --size 320x240 --update\n"
                              "  fapplay check samples/smile.fap --golden out/golden/smile --size 320x240\n"
                              "  fapplay check samples/smile.fap --golden out/golden/smile --size 320x240 "
                              "--camera yaw=30   # fails\n"
                              "  fapplay check anim.fap --golden goldens/anim --frames 0,10,20 "
                              "--tolerance pixel=4,fraction=0.001,mean=0.5",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help=".fap file")
    p.add_argument("--golden", required=True, metavar="DIR", help="folder of golden frames (frame_NNNN.png)")
    p.add_argument("--frames", dest="check_frames", metavar="N,N,...|START:END",
                   help="output frames to check [the goldens' frames; for new goldens 3 spread over the clip]")
    p.add_argument("--tolerance", metavar="pixel=8,fraction=0.002,mean=1.0",
                   help="per-channel levels a pixel may differ by, share of pixels allowed beyond that, and the "
                        "mean difference limit [pixel=8,fraction=0.002,mean=1.0]")
    p.add_argument("--update", action="store_true", help="write (overwrite) the goldens instead of comparing")
    p.add_argument("--failures", metavar="DIR", help="where failure images go [DIR/_failures]")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    from ..pipeline.options import add_flags

    add_flags(p, "check")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Check (or update) the goldens; 1 if a frame differs."""
    from ..pipeline.config import parse_tolerance
    from ..pipeline.goldens import check_frames, parse_frame_list

    opts = play_options(args, "check")
    frames = None
    if args.check_frames is not None:
        try:
            frames = parse_frame_list(args.check_frames)
        except ConfigError as e:
            raise ConfigError(f"--{e}") from None
    tolerance = flag(parse_tolerance, args.tolerance, "--tolerance") if args.tolerance else None
    res = check_frames(args.file, args.golden, frames=frames, tolerance=tolerance,
                       update=args.update, failure_dir=args.failures, options=opts)
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    elif args.verbosity >= 0 or not res.passed:
        print(res.report(), flush=True)
    if res.passed:
        print_summary(args, res.summary())
        return 0
    print(f"fapplay: check failed: {res.summary()}", file=sys.stderr)
    return 1
