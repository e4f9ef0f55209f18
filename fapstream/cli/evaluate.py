"""``fapplay eval``: compare the solvers on banks with known ground truth (or on the user's own sequence)."""

from __future__ import annotations

import argparse

from ..util.text import one_line
from .common import add_verbosity, load_bank


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``eval`` parser."""
    p = sub.add_parser("eval", help="compare the solvers on banks with known ground truth",
                       description="Compare the solvers: leave-one-out on each bank, a ground-truth sequence "
                                   "(accuracy and jitter), warm start, seconds per frame; for each rig, a rig bank "
                                   "(one entry per unit) and a key-expression bank. Targets are FAP-encoded.",
                       epilog="examples:\n  fapplay eval\n"
                              "  fapplay eval --rig default --rig ict:ICT-FaceKit/FaceXModel --json eval.json "
                              "--plot fitness.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", action="append", help="rig to evaluate (repeatable) [default]")
    p.add_argument("--truth", metavar="MESHES.npz", help="evaluate on your own ground-truth sequence instead "
                   "(positions: frames x vertices x 3 on the bank's topology, e.g. from --export-meshes)")
    p.add_argument("--bank", help="with --truth: the bank to solve with [default]")
    p.add_argument("--frames", type=int, default=120, help="length of the ground-truth sequence [120]")
    p.add_argument("--seed", type=int, default=0, help="random seed [0]")
    p.add_argument("--no-loo", action="store_true", help="skip leave-one-out")
    p.add_argument("--seed-check", type=seed_list, metavar="SEEDS",
                   help="instead: the default against the old default on each sequence drawn with each of these "
                        "seeds (comma-separated, e.g. 0,1,2,3,4): error ratios, their mean and worst, jitter")
    p.add_argument("--json", help="write the results as JSON")
    p.add_argument("--plot", help="write the GA fitness-over-generations plot (PNG)")
    add_verbosity(p)
    return p


def seed_list(text: str) -> list[int]:
    """Seeds from a comma-separated list (argparse type), at most MAX_SEEDS of them."""
    from ..solvers.evaluate import MAX_SEEDS

    if text.count(",") >= MAX_SEEDS:  # before parsing a huge list
        raise argparse.ArgumentTypeError(f"expected at most {MAX_SEEDS} seeds, got {text.count(',') + 1}")
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        seeds = []
    if not seeds or any(x < 0 for x in seeds):
        raise argparse.ArgumentTypeError(f"expected comma-separated non-negative integers, got {one_line(text, 80)}")
    return seeds


def run(args) -> int:
    """Run the evaluation asked for and print its table."""
    from ..solvers.evaluate import check_frames, check_plot_path, run_evaluation, seed_check, truth_evaluation
    from ..util.paths import check_distinct
    from ..util.progress import Progress

    # before any work: the bounds, the plot's kind, and no output over the truth or the other output
    check_frames(args.frames, "--frames")
    check_plot_path(args.plot)
    check_distinct({"truth": args.truth}, {"json": args.json, "plot": args.plot})
    progress = Progress(enabled=False if args.verbosity < 0 else None)
    if args.truth:
        _, text = truth_evaluation(args.truth, load_bank(args.bank or "default"), seed=args.seed,
                                   json_path=args.json)
        print(text)
        return 0
    if args.seed_check:
        _, text = seed_check(args.rig or ["default"], args.seed_check, frames=args.frames, json_path=args.json,
                             progress=progress)
        print(text)
        return 0
    _, text = run_evaluation(args.rig or ["default"], frames=args.frames, seed=args.seed, loo=not args.no_loo,
                             json_path=args.json, plot_path=args.plot, progress=progress)
    print(text)
    return 0
