"""``fapplay info FILE.fap``: summarise a .fap stream (text, or JSON as a stable interface)."""

from __future__ import annotations

import argparse
import json
import logging

from .common import add_verbosity


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``info`` parser."""
    p = sub.add_parser("info", help="summarise a .fap file", description="Summarise a .fap stream: version, "
                       "fps, frames, duration, FAPs used with their value ranges, and the reader's warnings.",
                       epilog="examples:\n  fapplay info samples/smile.fap\n  fapplay info anim.fap --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help=".fap file")
    p.add_argument("--json", action="store_true", help="print JSON (a stable interface: version, fps, frames, "
                   "duration_s, faps_used, warnings, ...)")
    p.add_argument("--strict", action="store_true", help="reject non-standard syntax instead of warning")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Print the summary."""
    from ..mpeg4.info import fap_info

    logging.getLogger("fapstream").setLevel(logging.ERROR)  # the summary lists the warnings itself
    info = fap_info(args.file, strict=args.strict)
    if args.json:
        print(json.dumps(info.to_json(), indent=2))
    else:
        print(info.to_text())
    return 0
