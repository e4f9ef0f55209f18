"""The ``fapplay`` command line: a thin layer over the library.

``fapplay FILE.fap -o clip.mp4`` plays a stream; the other jobs are subcommands (``info``, ...).
"""

from __future__ import annotations

import argparse
import os
import json
import logging
import sys
from typing import Callable, Sequence

from . import __version__
from .errors import ConfigError, FapstreamError
from .render.gl import CHOICES as GL_CHOICES

log = logging.getLogger("fapstream")

EPILOG_MAIN = """\
other commands (fapplay COMMAND --help for each):
  fapplay info FILE.fap [--json]          summarise a .fap stream
  fapplay bank build|info|preview|export  build, inspect, preview and export expression banks
  fapplay encode MESHES.npz -o anim.fap   turn a mesh sequence into a FAP stream
  fapplay batch JOBS.yaml                 render many jobs from a YAML file
  fapplay check FILE.fap --golden DIR     compare rendered frames with reference PNGs
  fapplay eval                            compare the solvers on the built-in and ICT banks
  fapplay serve [FILE.fap|-|tcp:PORT]     play frames live to browser viewers
  fapplay say "text" -o clip.mp4          speak text (espeak-ng) and play the face saying it
  fapplay lipsync speech.wav -o clip.mp4  lip-sync a recording (PocketSphinx)

examples:
  fapplay samples/smile.fap -o smile.mp4
  fapplay samples/speech.fap -o speech.mp4 --audio speech.wav --size 1280x720
  fapplay samples/blink_turn.fap -o turn.gif --size 320x240 --fps 12.5
  fapplay samples/surprise.fap -o still.png --frames 30:31 --camera yaw=35
  fapplay samples/visemes.fap -o frames/v_%04d.png --bank ict:ICT-FaceKit/FaceXModel
  fapplay samples/smile.fap --no-video --export-meshes smile.npz
  fapplay samples/smile.fap -o smile.mp4 --config configs/default.yaml --seed 3
"""


class _Parser(argparse.ArgumentParser):
    """argparse with the project's one-line errors (``fapplay: error: ...``, exit 2) instead of usage dumps."""

    def error(self, message: str):
        """Print one line and exit 2."""
        command = self.prog.removeprefix("fapplay").strip()
        self.exit(2, f"fapplay: error: {command + ': ' if command else ''}{message} (see {self.prog} --help)\n")


def _setup_logging(verbosity: int) -> None:
    # default: warnings only (the commands print their own one-line summary); -v: everything
    level = logging.ERROR if verbosity < 0 else logging.WARNING if verbosity == 0 else logging.DEBUG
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
    from .mpeg4.info import fap_info

    logging.getLogger("fapstream").setLevel(logging.ERROR)  # the summary lists the warnings itself
    info = fap_info(args.file, strict=args.strict)
    if args.json:
        print(json.dumps(info.to_json(), indent=2))
    else:
        print(info.to_text())
    return 0


# -- bank ------------------------------------------------------------------------------------------
def _bank_help() -> str:
    from .pipeline.options import OPTIONS

    return OPTIONS["bank"].help.removesuffix(" [default]")


BANK_HELP = _bank_help()


def _bank_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("bank", help="build, inspect, preview and export expression banks",
                       description="Build, inspect, preview and export (glTF) expression banks.",
                       epilog="examples:\n  fapplay bank build --rig default -o head.npz\n"
                              "  fapplay bank build --rig ict:../ICT-FaceKit/FaceXModel --recipes rig -o ict_rig.npz\n"
                              "  fapplay bank info head.npz --json\n  fapplay bank preview default -o sheet.png\n"
                              "  fapplay bank export default -o face.glb",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bank_command", metavar="ACTION", required=True, parser_class=_Parser)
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
    v = bsub.add_parser("preview", help="render a labelled contact sheet of every bank entry (or, with --regions, "
                        "the region layouts)")
    v.add_argument("bank", help=BANK_HELP)
    v.add_argument("-o", "--output", required=True, help="PNG to write")
    v.add_argument("--cell", default="256x320", help="size of one cell, WxH (multiples of 16; default 256x320)")
    v.add_argument("--columns", type=int, default=8, help="cells per row (default 8)")
    v.add_argument("--yaw", type=float, default=0.0, help="camera yaw in degrees (35 for a 3/4 view)")
    v.add_argument("--gl", default="auto", choices=GL_CHOICES, help="OpenGL platform")
    v.add_argument("--regions", nargs="?", const="all", default=None, metavar="LAYOUTS",
                   help="draw the region layouts on the neutral face instead (all, or a comma list of 4, 8, learned; "
                        "what --solver-option regions=... picks)")
    _add_verbosity(v)
    v.set_defaults(run=_bank_preview)
    from .gltf.targets import LAYOUTS, SPLIT

    e = bsub.add_parser("export", help="write a bank as a static glTF 2.0 asset (morph targets and joints)",
                        description="Write a bank as a glTF 2.0 asset for artists and engines: the neutral mesh with "
                                    "per-part materials, the bank entries as named morph targets and the head and eyes "
                                    "as a skin; no animation (a clip's animation plays on it by target name).")
    e.add_argument("bank", help=BANK_HELP)
    e.add_argument("-o", "--output", required=True, help="asset to write (.glb, or .gltf with a .bin beside it)")
    e.add_argument("--targets", default=SPLIT, choices=LAYOUTS,
                   help="split: one target per entry and face region (what region solvers animate; the default); "
                        "whole: one per entry (for artists; plays whole-face solutions only)")
    e.add_argument("--regions", default="auto", metavar="LAYOUT",
                   help="the region layout split targets use: auto (what the default solver plays on this bank, so "
                        "its clips play on the export), or a layout name (4, 6, 8, learned), as "
                        "--solver-option regions")
    _add_verbosity(e)
    e.set_defaults(run=_bank_export)
    return p


def _bank_export(args) -> int:
    from .gltf.writer import write_gltf
    from .util.atomic import check_writable_folder

    check_writable_folder(args.output)  # before loading (or building) the bank
    from .solve.base import region_layout

    bank = _load_bank(args.bank)
    layout = region_layout(bank, args.regions)  # None (a rig bank's auto): the bank file's own quadrants
    bank = bank.with_layout(layout) if layout is not None else bank
    size = write_gltf(args.output, bank, layout=args.targets, extras={"bank_spec": args.bank})
    _say(args, f"wrote {args.output}: {bank.K} entries as {args.targets} morph targets, {bank.V} vertices, "
               f"{size / 1e6:.1f} MB")
    return 0


def _bank_build(args) -> int:
    from .bank.bank import build_bank
    from .bank.sources import default_recipes, load_rig
    from .util.atomic import check_writable_folder

    check_writable_folder(args.output)  # before the build, not after it
    rig = load_rig(args.rig)
    recipes = args.recipes or default_recipes(args.rig)
    bank = build_bank(rig, recipes)
    bank.save(args.output)
    _say(args, f"wrote {args.output}: {bank.K} entries, {bank.V} vertices, {bank.P} feature points")
    return 0


def _bank_info(args) -> int:
    from .bank.summary import bank_summary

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
    from .bank.preview import contact_sheet
    from .pipeline.options import parse_size

    from .util.atomic import check_writable_folder

    if args.regions is not None:
        return _regions_preview(args)
    w, h = _flag(parse_size, args.cell, "--cell")
    check_writable_folder(args.output)  # before rendering every entry
    bank = _load_bank(args.bank)
    contact_sheet(bank, args.output, cell=(w, h), columns=args.columns, yaw=args.yaw, gl=args.gl)
    _say(args, f"wrote {args.output}: {bank.K} entries")
    return 0


def _regions_preview(args) -> int:
    from .bank.layouts import layout_names
    from .bank.preview import regions_picture
    from .util.atomic import check_writable_folder

    known = layout_names()
    names = known if args.regions == "all" else [n.strip() for n in args.regions.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ConfigError(f"--regions {args.regions}: expected all or a comma list of {', '.join(known)}")
    check_writable_folder(args.output)
    bank = _load_bank(args.bank)
    regions_picture(bank, args.output, names)
    _say(args, f"wrote {args.output}: region layouts {', '.join(names)}")
    return 0


def _load_bank(spec: str):
    from .bank.sources import load_bank

    return load_bank(spec)


# -- play (the main job) ----------------------------------------------------------------------------
def play_parser() -> argparse.ArgumentParser:
    """The parser of ``fapplay FILE.fap -o OUT [options]``."""
    p = _Parser(
        prog="fapplay", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG_MAIN,
        description="Play an MPEG-4 FAP stream on a face: each frame is solved against an expression bank "
                    "(a genetic algorithm by default) and rendered offscreen. The output format follows the "
                    "extension: .mp4, .gif, .png (one frame) or a pattern such as frames/f_%04d.png.")
    p.add_argument("file", help=".fap file to play")
    p.add_argument("-o", "--output", help="video or image to write (.mp4, .gif, .png, or a %%04d.png pattern)")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (keys mirror these flags; "
                   "flags override the file)")
    from .pipeline.options import add_flags

    add_flags(p, "play")
    p.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    p.add_argument("--version", action="version", version=f"fapstream {__version__}")
    _add_verbosity(p)
    return p


def play_options(args, command: str = "play"):
    """PlayOptions from parsed flags over an optional --config file (flags win; --camera and --solver-option merge)."""
    from dataclasses import replace

    from .pipeline.config import load_config
    from .pipeline.options import PlayOptions, from_flags

    opts = load_config(args.config) if args.config else PlayOptions()
    return replace(opts, **from_flags(args, opts, command))


def _flag(parse, value, flag):
    from .pipeline.options import FlagWhere

    return parse(value, FlagWhere(flag))


def _play_run(args) -> int:
    from .pipeline.play import play
    from .util.progress import Progress

    opts = play_options(args)
    if opts.video and not args.output:
        raise ConfigError("no output: give -o clip.mp4 (or --no-video with --export-meshes)")
    progress = Progress(enabled=False if (args.no_progress or args.verbosity < 0) else None)
    try:
        res = play(args.file, args.output, opts, progress=progress)
    finally:
        progress.finish()
    what = res.output or opts.export_meshes
    shown = sorted((k for k in res.seconds if k not in ("prepare", "total")), key=lambda k: k != "solve")
    phases = ", ".join(f"{k} {res.seconds[k]:.1f} s" for k in shown)
    _say(args, f"wrote {what}: {res.frames} frames ({res.frames / res.fps:.2f} s at {res.fps:g} fps) in "
               f"{res.seconds['total']:.1f} s ({phases}; {res.frames / max(res.seconds['total'], 1e-9):.1f} frames/s), "
               f"solver {opts.solver}, bank {opts.bank}")
    return 0


def _say(args, text: str) -> None:
    """The one-line summary of a command (not with --quiet)."""
    if args.verbosity >= 0:
        print(f"fapplay: {text}", file=sys.stderr)


# -- encode ----------------------------------------------------------------------------------------
def _encode_parser(sub) -> argparse.ArgumentParser:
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
    _add_verbosity(p)
    return p


def _encode_run(args) -> int:
    from .bank.encode import encode_file

    n = encode_file(args.meshes, _load_bank(args.bank), args.output, fps=args.fps, rotations=not args.no_rotations)
    _say(args, f"wrote {args.output}: {n} frames")
    return 0


# -- eval ------------------------------------------------------------------------------------------
def _eval_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("eval", help="compare the solvers on banks with known ground truth",
                       description="Compare the solvers: leave-one-out on each bank, a ground-truth sequence "
                                   "(accuracy and jitter), warm start, seconds per frame; for each rig, a rig bank "
                                   "(one entry per unit) and a key-expression bank. Targets are FAP-encoded.",
                       epilog="examples:\n  fapplay eval\n  fapplay eval --rig default --rig ict:ICT-FaceKit/FaceXModel "
                              "--json eval.json --plot fitness.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", action="append", help="rig to evaluate (repeatable) [default]")
    p.add_argument("--truth", metavar="MESHES.npz", help="evaluate on your own ground-truth sequence instead "
                   "(positions: frames x vertices x 3 on the bank's topology, e.g. from --export-meshes)")
    p.add_argument("--bank", help="with --truth: the bank to solve with [default]")
    p.add_argument("--frames", type=int, default=120, help="length of the ground-truth sequence [120]")
    p.add_argument("--seed", type=int, default=0, help="random seed [0]")
    p.add_argument("--no-loo", action="store_true", help="skip leave-one-out")
    p.add_argument("--seed-check", type=_seed_list, metavar="SEEDS",
                   help="instead: the default against the old default on each sequence drawn with each of these "
                        "seeds (comma-separated, e.g. 0,1,2,3,4): error ratios, their mean and worst, jitter")
    p.add_argument("--json", help="write the results as JSON")
    p.add_argument("--plot", help="write the GA fitness-over-generations plot (PNG)")
    _add_verbosity(p)
    return p


def _seed_list(text: str) -> list[int]:
    """Seeds from a comma-separated list (argparse type)."""
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        seeds = []
    if not seeds or any(x < 0 for x in seeds):
        raise argparse.ArgumentTypeError(f"expected comma-separated non-negative integers, got {text!r}")
    return seeds


def _eval_run(args) -> int:
    from .solve.evaluate import run_evaluation, seed_check, truth_evaluation

    if args.truth:
        _, text = truth_evaluation(args.truth, _load_bank(args.bank or "default"), seed=args.seed,
                                   json_path=args.json)
        print(text)
        return 0
    if args.seed_check:
        _, text = seed_check(args.rig or ["default"], args.seed_check, frames=args.frames, json_path=args.json)
        print(text)
        return 0
    _, text = run_evaluation(args.rig or ["default"], frames=args.frames, seed=args.seed, loo=not args.no_loo,
                             json_path=args.json, plot_path=args.plot)
    print(text)
    return 0


# -- batch -----------------------------------------------------------------------------------------
def _batch_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("batch", help="render many jobs from a YAML file",
                       description="Run every job of a YAML batch file (defaults: and jobs:, see docs/batch.md). "
                                   "The whole file is checked before anything renders; a failing job is reported "
                                   "with its cause and the others still run. Prints a summary table and writes it "
                                   "as JSON. Exit code 0 if every job succeeded (or was skipped), 1 if any failed, "
                                   "2 if the file is invalid.",
                       epilog="examples:\n  fapplay batch configs/batch_samples.yaml\n"
                              "  fapplay batch configs/batch_styles.yaml --resume --summary out/styles.json\n"
                              "  fapplay batch jobs.yaml --executor dask                  # a LocalCluster here\n"
                              "  fapplay batch jobs.yaml --executor dask --scheduler tcp://10.0.0.5:8786",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="batch file (.yaml)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: a process pool on this machine [local]; dask: a dask.distributed cluster")
    p.add_argument("--scheduler", metavar="ADDRESS", help="dask scheduler address (tcp://host:8786); without it "
                   "--executor dask starts a LocalCluster of --jobs worker processes")
    p.add_argument("--jobs", type=int, metavar="N", help="jobs run at once (local: pool processes [one per CPU, "
                   "at most the number of jobs]; dask LocalCluster: workers [2])")
    p.add_argument("--resume", action="store_true", help="skip jobs whose output and manifest match their config "
                   "(options, input files, library versions)")
    p.add_argument("--update-goldens", action="store_true", help="write the golden frames of jobs with golden: "
                   "instead of checking them")
    p.add_argument("--summary", metavar="PATH", help="where to write the JSON summary [the outputs' common folder "
                   "/ BATCH.summary.json]")
    from .pipeline.options import add_flags

    add_flags(p, "batch")
    _add_verbosity(p)
    return p


def _batch_run(args) -> int:
    import os

    from .pipeline.batch import default_summary_path, run_batch, show_paths, write_summary
    from .pipeline.config import load_batch

    from .pipeline.options import from_flags

    batch = load_batch(args.file)
    overrides = from_flags(args, batch.defaults, "batch")
    total = len(batch.jobs)
    seen = [0]

    def on_result(r) -> None:
        """Print a finished job's line (and its warnings) as it comes in."""
        seen[0] += 1
        if args.verbosity < 0:
            return
        for w in r.warnings:
            print(f"fapplay: {r.label}: {show_paths(w)}", file=sys.stderr)
        if r.status == "failed":
            what = f"FAILED {show_paths(r.message())}"
        else:
            frames = "" if r.frames is None else f", {r.frames} frames"
            golden = f", golden {r.golden_status()}" if r.golden else ""
            what = (f"{r.label}: {r.status}{frames}{golden} in {r.seconds:.1f} s -> "
                    f"{show_paths(r.output or r.export_meshes or '-')}")
        print(f"fapplay: [{seen[0]}/{total}] {what}", file=sys.stderr, flush=True)

    level = logging.ERROR if args.verbosity < 0 else logging.WARNING if args.verbosity == 0 else logging.DEBUG
    report = run_batch(batch, executor=args.executor, jobs=args.jobs, scheduler=args.scheduler, resume=args.resume,
                       update_goldens=args.update_goldens, overrides=overrides, on_result=on_result, log_level=level)
    summary = args.summary or default_summary_path(batch)
    write_summary(report, summary)
    if args.verbosity >= 0:
        print(report.table(), flush=True)
    for r in report.failed:
        print(f"fapplay: failed: {show_paths(r.message())}", file=sys.stderr)
    c = report.counts()
    _say(args, f"{c['ok'] + c['skipped']} of {total} jobs ok ({c['skipped']} skipped), {c['failed']} failed, in "
               f"{report.seconds:.1f} s; summary {show_paths(os.path.abspath(summary))}")
    return 1 if report.failed else 0


# -- check -----------------------------------------------------------------------------------------
def _check_parser(sub) -> argparse.ArgumentParser:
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
    from .pipeline.options import add_flags

    add_flags(p, "check")
    _add_verbosity(p)
    return p


def _check_run(args) -> int:
    from .pipeline.goldens import check_frames, parse_frame_list
    from .pipeline.config import parse_tolerance

    opts = play_options(args, "check")
    frames = None
    if args.check_frames is not None:
        try:
            frames = parse_frame_list(args.check_frames)
        except ConfigError as e:
            raise ConfigError(f"--{e}") from None
    tolerance = _flag(parse_tolerance, args.tolerance, "--tolerance") if args.tolerance else None
    res = check_frames(args.file, args.golden, frames=frames, tolerance=tolerance,
                       update=args.update, failure_dir=args.failures, options=opts)
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    elif args.verbosity >= 0 or not res.passed:
        print(res.report(), flush=True)
    if res.passed:
        _say(args, res.summary())
        return 0
    print(f"fapplay: check failed: {res.summary()}", file=sys.stderr)
    return 1


# -- serve -----------------------------------------------------------------------------------------
def _serve_parser(sub) -> argparse.ArgumentParser:
    from .live.pacing import QUEUE_FRAMES
    from .live.server import ServeConfig
    from .pipeline.options import add_flags

    d = ServeConfig()
    p = sub.add_parser("serve", help="play FAP frames live to browser viewers",
                       description="Solve FAP frames as they arrive and send them to viewers: open the printed URL "
                                   "in a browser. Frames come from SOURCE (a .fap file played at its frame rate, - "
                                   "for stdin, tcp:PORT for a plain TCP socket on 127.0.0.1) and from WebSocket "
                                   "senders on /ingest (.fap text: an optional header, a mask line and a value line "
                                   "per frame). Ctrl-C ends the session (and writes --record).",
                       epilog="examples:\n  fapplay serve samples/speech.fap --loop\n"
                              "  cat samples/smile.fap | fapplay serve -\n"
                              "  fapplay serve tcp:9000 --record session.mp4\n"
                              "  fapplay serve --host 0.0.0.0 --token s3cret   # reachable from other machines",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", nargs="?", help="a .fap file, - (stdin) or tcp:PORT [none: /ingest only]")
    p.add_argument("--host", default=d.host, help=f"address to listen on [{d.host}; anything else needs --token]")
    p.add_argument("--port", type=int, default=d.port, help=f"port [{d.port}; 0 = any free port]")
    p.add_argument("--token", help="a secret every client must send (?token=... or the X-Fapstream-Token header)")
    p.add_argument("--loop", action="store_true", help="play a .fap SOURCE again and again")
    p.add_argument("--record", metavar="OUT.fap|OUT.mp4|OUT.glb",
                   help="write what was played when the session ends (.fap: the frames received, re-timed to a "
                        "regular rate; any player output is rendered from that)")
    p.add_argument("--max-viewers", type=int, default=d.max_viewers, help=f"viewers at once [{d.max_viewers}]")
    p.add_argument("--max-senders", type=int, default=d.max_senders, help=f"senders at once [{d.max_senders}]")
    p.add_argument("--max-message", type=int, default=d.max_message,
                   help=f"bytes of one /ingest text message [{d.max_message}]")
    p.add_argument("--max-audio", type=int, default=d.max_audio,
                   help=f"bytes of one audio clip a sender hands to the viewers [{d.max_audio}]")
    p.add_argument("--queue", type=int, default=QUEUE_FRAMES,
                   help=f"frames a sender may run ahead of playback before it waits [{QUEUE_FRAMES}]")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    add_flags(p, "serve")
    _add_verbosity(p)
    return p


def _serve_run(args) -> int:
    from .live.server import ServeConfig
    from .live.session import serve

    opts = play_options(args, "serve")
    config = ServeConfig(host=args.host, port=args.port, token=args.token, max_viewers=args.max_viewers,
                         max_senders=args.max_senders, max_message=args.max_message, max_audio=args.max_audio,
                         queue_frames=args.queue)

    def ready(url):
        hint = f"?token={args.token}" if args.token else ""
        print(f"fapplay: serving {args.source or '/ingest only'} at {url}{hint} (Ctrl-C to stop)", file=sys.stderr,
              flush=True)

    stats = serve(args.source, opts, config, loop=args.loop, record=args.record, on_ready=ready)
    lat = stats["latency_ms"]
    rec = f"; recorded {stats['record']}" if stats["record"] else ""
    _say(args, f"served {stats['frames']} frames, latency median {lat['median']} ms, p99 {lat['p99']} ms, "
               f"{stats['errors']} bad input(s){rec}")
    return 0


# -- say / lipsync ---------------------------------------------------------------------------------
def _speech_outputs(p: argparse.ArgumentParser) -> None:
    """The flags say and lipsync share: what to write, the stream's rate and articulation, the face."""
    from .pipeline.options import add_flags

    p.add_argument("-o", "--output", help="a player output (clip.mp4, clip.glb, sheet.png, ...), or a .fap")
    p.add_argument("--fap", metavar="OUT.fap", help="also write the FAP stream")
    p.add_argument("--fps", type=float, default=25.0, help="frame rate of the stream [25]")
    p.add_argument("--intensity", type=float, default=1.0, help="articulation, 0 (mumbled) .. 2 (exaggerated) [1]")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    add_flags(p, "say")
    _add_verbosity(p)


def _say_parser(sub) -> argparse.ArgumentParser:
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
    p.add_argument("--to", metavar="ws://HOST:PORT/ingest",
                   help="send the frames to a running fapplay serve in real time, and the audio for its viewers")
    p.add_argument("--token", help="the server's token, with --to")
    _speech_outputs(p)
    return p


def _lipsync_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("lipsync", help="lip-sync a recording: phone timings recognised from the audio",
                       description="Recognise phone timings in a recording with PocketSphinx (pip install "
                                   "'fapstream[speech]'): aligned to --text when given, free phone recognition "
                                   "otherwise; then visemes and lip FAPs as for fapplay say. A video output carries "
                                   "the recording as its sound.",
                       epilog="examples:\n  fapplay lipsync speech.wav --text \"the words spoken\" -o speech.fap\n"
                              "  fapplay lipsync speech.wav -o clip.mp4",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("audio", help="a WAV recording (any common rate and channel layout)")
    p.add_argument("--text", help="the transcript (alignment: much more accurate than recognition)")
    _speech_outputs(p)
    return p


def _speech_play(args, phones, wav: str, tmp: str) -> int:
    """Write the stream (--fap, a .fap -o) and play it with ``wav`` as its sound (a player -o)."""
    from dataclasses import replace

    from .pipeline.play import play
    from .speech.stream import write_phones_fap

    if not args.output and not args.fap and not getattr(args, "to", None) and not getattr(args, "wav", None):
        raise ConfigError("nothing to write: give -o OUT, --fap OUT.fap" +
                          (", --wav OUT.wav or --to URL" if hasattr(args, "to") else ""))
    if not 0.0 <= args.intensity <= 2.0:
        raise ConfigError(f"--intensity: expected 0..2, got {args.intensity:g}")
    fap = args.fap or (args.output if args.output and args.output.lower().endswith(".fap") else
                       os.path.join(tmp, "speech.fap"))
    write_phones_fap(fap, phones, fps=args.fps, intensity=args.intensity)
    if args.fap and args.output and args.output.lower().endswith(".fap") and args.output != args.fap:
        write_phones_fap(args.output, phones, fps=args.fps, intensity=args.intensity)
    if args.output and not args.output.lower().endswith(".fap"):
        opts = play_options(args, "say")
        res = play(fap, args.output, replace(opts, audio=wav))
        _say(args, f"wrote {args.output}: {res.frames} frames ({res.frames / res.fps:.2f} s) with its sound, "
                   f"{len(phones)} phones")
    if getattr(args, "to", None):
        from .live.send import send_stream

        n = send_stream(args.to, fap, wav, token=args.token)
        _say(args, f"sent {n} frames and the audio to {args.to}")
    return 0


def _say_run(args) -> int:
    from .speech.espeak import synthesize, write_wav
    from .util.atomic import temporary_run_folder

    for target in (args.output, args.fap, args.wav):
        if target:
            from .util.atomic import check_writable_folder

            check_writable_folder(target)
    speech = synthesize(args.text, voice=args.voice, rate_wpm=args.rate)
    with temporary_run_folder("say") as tmp:
        wav = args.wav or os.path.join(tmp, "speech.wav")
        write_wav(wav, speech.samples, speech.rate)
        return _speech_play(args, speech.phones, wav, tmp)


def _lipsync_run(args) -> int:
    from .speech.recognise import align, recognise_phones
    from .util.atomic import check_writable_folder, temporary_run_folder

    for target in (args.output, args.fap):
        if target:
            check_writable_folder(target)
    phones = align(args.audio, args.text) if args.text else recognise_phones(args.audio)
    with temporary_run_folder("lipsync") as tmp:
        return _speech_play(args, phones, args.audio, tmp)


SUBCOMMANDS: dict[str, tuple[Callable, Callable | None]] = {
    "eval": (_eval_parser, _eval_run),
    "info": (_info_parser, _info_run),
    "bank": (_bank_parser, None),
    "encode": (_encode_parser, _encode_run),
    "batch": (_batch_parser, _batch_run),
    "check": (_check_parser, _check_run),
    "serve": (_serve_parser, _serve_run),
    "say": (_say_parser, _say_run),
    "lipsync": (_lipsync_parser, _lipsync_run),
}


def build_parser() -> argparse.ArgumentParser:
    """The parser of the subcommands (``fapplay COMMAND ...``)."""
    p = _Parser(prog="fapplay", formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=EPILOG_MAIN)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for make, run in SUBCOMMANDS.values():
        sp = make(sub)
        if run is not None:
            sp.set_defaults(run=run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fapplay``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:
        args = build_parser().parse_args(argv)
    else:
        args = play_parser().parse_args(argv)
        args.run = _play_run
    _setup_logging(args.verbosity)
    try:
        return int(args.run(args) or 0)
    except FapstreamError as e:
        from .util.text import one_line

        print(f"fapplay: error: {one_line(str(e))}", file=sys.stderr)  # one line, whatever a value held
        return 2
    except KeyboardInterrupt:
        print("fapplay: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except SystemExit:
        raise
    except BaseException as e:  # the last resort: a bug, never a user's input (the fuzz tests hold it to that)
        if args.verbosity > 0:
            import traceback

            traceback.print_exc()
        print(f"fapplay: internal error: {type(e).__name__}: {_one_line(str(e))}; run with --verbose for the traceback",
              file=sys.stderr)
        return INTERNAL_ERROR


INTERNAL_ERROR = 70  # EX_SOFTWARE


def _one_line(text: str, limit: int = 300) -> str:
    line = " / ".join(part.strip() for part in text.splitlines() if part.strip())
    return line if len(line) <= limit else line[: limit - 3] + "..."


if __name__ == "__main__":
    sys.exit(main())
