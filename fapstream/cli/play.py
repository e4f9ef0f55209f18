"""``fapplay FILE.fap -o OUT``: play a stream (the main job, so it has no subcommand name)."""

from __future__ import annotations

import argparse

from .. import __version__
from ..errors import ConfigError
from .common import EPILOG_MAIN, Parser, add_verbosity, play_options, print_summary


def play_parser() -> argparse.ArgumentParser:
    """The parser of ``fapplay FILE.fap -o OUT [options]``."""
    p = Parser(
        prog="fapplay", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG_MAIN,
        description="Play an MPEG-4 FAP stream on a face: each frame is solved against an expression bank "
                    "(a genetic algorithm by default) and rendered offscreen. The output format follows the "
                    "extension: .mp4, .gif, .png (one frame) or a pattern such as frames/f_%04d.png.")
    p.add_argument("file", help=".fap file to play")
    p.add_argument("-o", "--output", help="what to write: video or image (.mp4, .gif, .png, a %%04d.png pattern), an "
                   "animated glTF (.glb, .gltf) or ARKit-52 weights (.csv Live Link Face, .json)")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (keys mirror these flags; "
                   "flags override the file)")
    from ..pipeline.options import add_flags

    add_flags(p, "play")
    p.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    p.add_argument("--version", action="version", version=f"fapstream {__version__}")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Play, with a progress bar on a terminal, and print the one-line summary."""
    from ..pipeline.play import play
    from ..util.progress import Progress

    opts = play_options(args)
    if opts.video and not args.output:
        raise ConfigError("no output: give -o clip.mp4 (or --no-video with --export-meshes)")
    progress = Progress(enabled=False if (args.no_progress or args.verbosity < 0) else None)
    try:
        res = play(args.file, args.output, opts, progress=progress, inputs={"config": args.config})
    finally:
        progress.finish()
    what = res.output or opts.export_meshes
    shown = sorted((k for k in res.seconds if k not in ("prepare", "total")), key=lambda k: k != "solve")
    phases = ", ".join(f"{k} {res.seconds[k]:.1f} s" for k in shown)
    rate = res.frames / max(res.seconds["total"], 1e-9)
    print_summary(args, f"wrote {what}: {res.frames} frames ({res.frames / res.fps:.2f} s at {res.fps:g} fps) in "
                        f"{res.seconds['total']:.1f} s ({phases}; {rate:.1f} frames/s), "
                        f"solver {opts.solver}, bank {opts.bank}")
    return 0
