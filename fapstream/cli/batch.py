"""``fapplay batch JOBS.yaml``: run every job of a batch file, a line per finished job, a summary table and JSON."""

from __future__ import annotations

import argparse
import os
import sys

from .common import add_verbosity, log_level, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``batch`` parser."""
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
    from ..pipeline.options import add_flags

    add_flags(p, "batch")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Run the batch; 1 if any job failed."""
    from ..pipeline.batch import default_summary_path, run_batch, show_paths, write_summary
    from ..pipeline.config import load_batch
    from ..pipeline.options import from_flags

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

    report = run_batch(batch, executor=args.executor, jobs=args.jobs, scheduler=args.scheduler, resume=args.resume,
                       update_goldens=args.update_goldens, overrides=overrides, on_result=on_result,
                       log_level=log_level(args.verbosity))
    summary = args.summary or default_summary_path(batch)
    write_summary(report, summary)
    if args.verbosity >= 0:
        print(report.table(), flush=True)
    for r in report.failed:
        print(f"fapplay: failed: {show_paths(r.message())}", file=sys.stderr)
    c = report.counts()
    print_summary(args, f"{c['ok'] + c['skipped']} of {total} jobs ok ({c['skipped']} skipped), {c['failed']} "
                        f"failed, in {report.seconds:.1f} s; summary {show_paths(os.path.abspath(summary))}")
    return 1 if report.failed else 0
