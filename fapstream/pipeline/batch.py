"""Batch renders: every job of a YAML batch file (see :mod:`fapstream.pipeline.config`), locally or on a dask cluster.

The whole file is parsed and checked first (:func:`~fapstream.pipeline.config.load_batch` plus the golden folders
here), so a typo stops the batch before anything renders. Then each job runs
:func:`~fapstream.pipeline.batch_exec.run_job` in a worker process: it plays the job with
:func:`fapstream.pipeline.play.play` (outputs are atomic, so a failed job leaves nothing at its output path), runs
the job's golden check if it has one, and returns a small :class:`JobResult`. A job's failure (corrupt .fap, a
bank that does not load, undecodable audio, a render error, a golden mismatch) is caught in the worker and
reported; the other jobs still run. With ``resume``, jobs whose outputs are current are skipped
(:mod:`.batch_resume`); the :class:`BatchReport` gives the table and summary JSON (:mod:`.batch_report`).

Executors (:mod:`.batch_exec`):

- ``local`` (default): a ``spawn`` process pool. Each pool process renders one job at a time with one renderer
  (the renderer allows one GL context per process) and keeps its loaded banks between jobs. With ``jobs=None``
  the pool has one process per CPU, capped by the number of jobs, and each job then renders in one process
  with llvmpipe's threads shared out (measured: docs/batch.md). ``jobs=1`` runs the jobs one after another,
  each rendering with the player's own worker count.
- ``dask``: :mod:`dask.distributed`, to ``scheduler`` (an address such as ``tcp://host:8786``) or to a
  ``LocalCluster`` of small worker processes when no address is given. Paths must then be valid on the
  workers (a shared file system), and the workers need fapstream installed.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import time
from dataclasses import replace
from typing import Callable

from ..errors import ConfigError
from ..util.checks import number
from ..util.text import short_repr, shorten
from .batch_exec import JobSpec, run_dask, run_job, run_local
from .batch_report import BatchReport, JobResult, default_summary_path, show_paths, write_summary
from .batch_resume import manifest_frames, output_problem, resume_reason
from .config import Batch, check_paths, load_batch
from .provenance import manifest_path_for, versions

# what other modules and tests use from here (the parts live in batch_exec, batch_report, batch_resume)
__all__ = ["EXECUTORS", "BatchReport", "JobResult", "JobSpec", "default_summary_path", "output_problem",
           "prepare_batch", "resume_reason", "run_batch", "run_dask", "run_job", "run_local", "show_paths",
           "validate_golden", "write_summary"]

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")


def validate_golden(batch: Batch, update: bool) -> None:
    """Golden settings that load_batch leaves open: checked before anything renders."""
    for job in batch.jobs:
        where = f"{batch.path}:{job.line}: jobs[{job.index}] ({job.name})"
        if job.golden is None:
            for k in ("golden_frames", "tolerance"):
                if getattr(job, k):
                    raise ConfigError(f"{where}.{k}: given without golden (a folder of reference frames)")
            continue
        if not update and not os.path.isdir(job.golden):
            raise ConfigError(f"{where}.golden: no such folder {job.golden} (write the goldens first, with the "
                              f"update_goldens option)")


def prepare_batch(batch: Batch, overrides: dict | None = None) -> Batch:
    """The batch with ``overrides`` (play options such as gl, workers) applied to every job, each job checked."""
    if not overrides:
        return batch
    jobs = [replace(j, options=replace(j.options, **overrides).check()) for j in batch.jobs]
    return replace(batch, jobs=jobs)


def run_batch(batch: Batch | str, executor: str = "local", jobs: int | None = None, scheduler: str | None = None,
              resume: bool = False, update_goldens: bool = False, overrides: dict | None = None,
              on_result: Callable[[JobResult], None] | None = None,
              log_level: int = logging.WARNING) -> BatchReport:
    """Run every job of a batch (a Batch or a batch file path) and report each; never stops at a failed job.

    ``executor``: one of :data:`EXECUTORS`; ``jobs``: pool processes (local) or workers of a LocalCluster (dask);
    ``scheduler``: a dask scheduler's address; ``resume``: skip jobs whose outputs are current; ``overrides``:
    play options for every job; ``on_result(result)`` is called as each job finishes.
    """
    from ..render.clip import cpu_count

    if isinstance(batch, str):
        batch = load_batch(batch)
    if executor not in EXECUTORS:
        raise ConfigError(f"executor: expected one of {', '.join(EXECUTORS)}, got {short_repr(executor)}")
    if jobs is not None:
        jobs = number(jobs, int, 1, None, "jobs")
    if scheduler and executor != "dask":
        raise ConfigError(f"scheduler {shorten(scheduler)}: a scheduler address needs executor: dask, "
                          f"got executor: {executor}")
    batch = prepare_batch(batch, overrides)
    check_paths(batch)  # again: overrides, or a Batch made in Python, may point outputs anywhere
    validate_golden(batch, update_goldens)
    t0 = time.perf_counter()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    results: dict[int, JobResult] = {}

    def done(r: JobResult) -> None:
        """Keep a finished job's result and pass it on."""
        results[r.index] = r
        if on_result is not None:
            on_result(r)

    specs = []
    current = versions() if resume else {}
    for job in batch.jobs:
        reason = resume_reason(job, current) if resume else "not resuming"
        if reason is None:
            log.info("%s: output is current, skipping the render", job.name)
        elif resume:
            log.info("%s: runs (%s)", job.name, reason)
        if reason is None and not job.golden:
            done(JobResult(job.index, job.name, "skipped", job.input, job.output, job.options.export_meshes,
                           frames=manifest_frames(job),
                           manifest=manifest_path_for(job.output or job.options.export_meshes)))
            continue
        specs.append(JobSpec(job, render=reason is not None, update_goldens=update_goldens, log_level=log_level,
                             batch_path=os.path.abspath(batch.path)))
    parallel = None
    address = None
    if specs:
        if executor == "local":
            parallel = jobs or max(1, min(cpu_count(), len(specs)))
            if parallel > 1:
                # several jobs at once already fill the CPUs: each renders in its own single process
                specs = [replace(s, job=replace(s.job, options=replace(s.job.options, workers=1)))
                         if s.job.options.workers is None else s for s in specs]
            run_local(specs, parallel, done)
        else:
            parallel = jobs or 2
            address = run_dask(specs, done, scheduler=scheduler, workers=parallel)
    ordered = [results[j.index] for j in batch.jobs]
    return BatchReport(batch.path, executor, parallel, ordered, time.perf_counter() - t0, started,
                       scheduler or address if executor == "dask" else None)
