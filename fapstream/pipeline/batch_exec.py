"""Running batch jobs: :func:`run_job` (one job, in whichever process runs it) and the executors that call it.

:func:`run_local` runs jobs in a ``spawn`` process pool on this machine (never ``fork``: a process that forked
after GL was set up has an unusable context); a pool process that dies fails only the job that killed it.
:func:`run_dask` runs them on a :mod:`dask.distributed` cluster. A job's own failure is caught where it runs and
comes back in its :class:`~fapstream.pipeline.batch_report.JobResult`; the other jobs still run.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing as mp
import os
import socket
import threading
import time
import traceback
from dataclasses import dataclass, replace
from typing import Callable

from ..errors import FapstreamError
from ..util.jsonio import write_json
from ..util.optional import require
from ..util.signals import exit_on_sigterm, watch_parent
from ..util.text import one_line
from .batch_report import JobResult
from .batch_resume import file_fingerprint, job_input_files
from .config import Job
from .provenance import manifest_path_for

log = logging.getLogger("fapstream.pipeline.batch")

# a dask worker runs tasks in threads; the renderer allows one GL context per process, so jobs there take turns
_GL_LOCK = threading.Lock()


@dataclass
class JobSpec:
    """What a worker needs to run one job (picklable)."""

    job: Job
    render: bool = True  # False: the output is current (a resumed batch); only the golden check runs
    update_goldens: bool = False
    log_level: int = logging.WARNING  # log records at or above this go back to the caller
    batch_path: str = ""


class _Collect(logging.Handler):
    def __init__(self, level):
        super().__init__(level)
        self.lines: list[str] = []

    def emit(self, record):
        """Keep the record's message."""
        try:
            self.lines.append(record.getMessage())
        except Exception:  # a malformed log call must not fail the job
            pass


@contextlib.contextmanager
def _captured_logs(level: int):
    """Collect fapstream's log records for the result, so they reach the user with the job's name on them."""
    logger = logging.getLogger("fapstream")
    handler = _Collect(level)
    saved = (logger.handlers[:], logger.level, logger.propagate)
    logger.handlers[:] = [handler]
    logger.setLevel(level)
    logger.propagate = False
    try:
        yield handler.lines
    finally:
        logger.handlers[:], logger.level, logger.propagate = saved


def describe_failure(exc: BaseException) -> str:
    """The cause of a job's failure in one line (fapstream's own errors already name their file and line)."""
    text = one_line(str(exc))
    if isinstance(exc, FapstreamError):
        return text or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _prepare_folders(job: Job) -> None:
    """Create output folders (batch files write under out/...); the player itself wants them to exist."""
    for target in (job.output, job.options.export_meshes):
        if target:
            os.makedirs(os.path.dirname(os.path.abspath(target)), exist_ok=True)


def _record_batch_info(manifest_path: str, spec: JobSpec) -> None:
    """Add what resuming needs (input fingerprints) to the manifest the player wrote."""
    with open(manifest_path, encoding="utf-8") as fh:
        manifest = json.load(fh)
    job = spec.job
    manifest["batch"] = {"file": spec.batch_path, "job": job.name, "index": job.index,
                         "inputs": {p: file_fingerprint(p) for p in job_input_files(job)}}
    write_json(manifest_path, manifest)


def run_job(spec: JobSpec) -> JobResult:
    """Run one batch job in this process and report it; a failure of the job is returned, never raised."""
    job = spec.job
    t0 = time.perf_counter()
    res = JobResult(job.index, job.name, "ok" if spec.render else "skipped", job.input, job.output,
                    job.options.export_meshes, worker=_worker_name())
    with _GL_LOCK, _captured_logs(spec.log_level) as lines:
        try:
            opts = job.options
            if mp.current_process().daemon and opts.workers != 1:
                # daemonic processes (dask's workers) may not start the player's render processes
                opts = replace(opts, workers=1)
            if spec.render:
                from .play import play

                _prepare_folders(job)
                played = play(job.input, job.output, opts)
                res.frames = played.frames
                if played.manifest_path:
                    res.manifest = played.manifest_path
                    _record_batch_info(played.manifest_path, spec)
            else:
                res.manifest = manifest_path_for(job.output or job.options.export_meshes)
                with contextlib.suppress(OSError, ValueError):
                    with open(res.manifest, encoding="utf-8") as fh:
                        res.frames = json.load(fh).get("frames")
            if job.golden:
                from .goldens import check_frames

                checked = check_frames(job.input, job.golden, frames=job.golden_frames,
                                       tolerance=job.tolerance or None, update=spec.update_goldens, options=opts)
                res.golden = checked.to_json()
                if not checked.passed:
                    res.status = "failed"
                    res.error = f"golden check failed: {checked.summary()}"
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as e:
            res.status = "failed"
            res.error = describe_failure(e)
            if not isinstance(e, FapstreamError):  # fapstream's own errors say where and what; others need the trace
                log.debug("%s failed:\n%s", job.name, traceback.format_exc())
        res.warnings = list(lines)
    res.seconds = time.perf_counter() - t0
    return res


# ------------------------------------------------------------------------------------------- executors


def _pool_init(lp_threads: int | None, parent: int) -> None:
    """Pool process start-up: share llvmpipe's threads out, and stop when the batch process goes away."""
    if lp_threads:
        os.environ.setdefault("LP_NUM_THREADS", str(lp_threads))
    # SIGTERM unwinds the job (atomic writers remove their temporary files) instead of killing it mid-write; the
    # process outlives the job (the pool's worker loop takes the SystemExit for the job's error), so every one raises
    exit_on_sigterm(once=False)
    watch_parent(parent, "fapstream-batch-parent")


def _crashed(spec: JobSpec, why: str) -> JobResult:
    job = spec.job
    return JobResult(job.index, job.name, "failed", job.input, job.output, job.options.export_meshes,
                     error=f"the worker process died while running this job ({why})")


def run_local(specs: list[JobSpec], parallel: int, on_result: Callable[[JobResult], None],
              func: Callable[[JobSpec], JobResult] = run_job) -> None:
    """Run specs in a spawn process pool of ``parallel`` processes, calling ``on_result`` as each finishes.

    A process that dies (a crash in GL or ffmpeg) breaks the pool: the jobs that were running are then re-run
    one at a time in a fresh pool, so the job that crashed is told apart and the others still finish.
    """
    # a process commits to one GL platform: jobs asking for different ones each get a fresh process
    per_job = len({s.job.options.gl for s in specs}) > 1
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from ..render.clip import cpu_count

    ctx = mp.get_context("spawn")
    lp_threads = max(1, cpu_count() // parallel) if parallel > 1 else None
    pending = list(specs)
    suspects: list[JobSpec] = []  # were running when a pool broke: each re-runs alone
    while pending or suspects:
        alone = bool(suspects)
        width = 1 if alone else parallel
        queue = suspects if alone else pending
        broke = False
        with ProcessPoolExecutor(width, mp_context=ctx, initializer=_pool_init, initargs=(lp_threads, os.getpid()),
                                 max_tasks_per_child=1 if per_job else None) as pool:
            running = {}
            try:
                while queue or running:
                    while queue and len(running) < width:
                        s = queue.pop(0)
                        running[pool.submit(func, s)] = s
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        s = running.pop(fut)
                        try:
                            on_result(fut.result())
                        except BrokenProcessPool:
                            broke = True
                            if alone:
                                on_result(_crashed(s, "it crashed the pool process"))
                            else:
                                suspects.append(s)
                    if broke:
                        for s in running.values():
                            if alone:
                                on_result(_crashed(s, "its pool process died"))
                            else:
                                suspects.append(s)
                        running.clear()
                        break
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        if broke:
            suspects.sort(key=lambda s: s.job.index)
            log.warning("a batch worker process died; re-running %d job(s) one at a time to find the one",
                        len(suspects))


def run_dask(specs: list[JobSpec], on_result: Callable[[JobResult], None], scheduler: str | None = None,
             workers: int = 2) -> str:
    """Run specs on a dask.distributed cluster (``scheduler`` address, or a small LocalCluster); returns its address."""
    distributed = require("distributed", "dask", "executor: dask", "dask.distributed")
    Client, LocalCluster, as_completed = distributed.Client, distributed.LocalCluster, distributed.as_completed
    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout="20s"))
            except (OSError, TimeoutError) as e:
                raise FapstreamError(f"scheduler {scheduler}: cannot connect ({one_line(e)})") from None
        else:
            # processes, one thread each: every worker gets its own GL context
            cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                       dashboard_address=None, silence_logs=logging.ERROR))
            client = stack.enter_context(Client(cluster))
        address = client.scheduler.address
        token = os.urandom(4).hex()
        futures = {client.submit(run_job, s, key=f"fapstream-job-{s.job.index}-{token}", pure=False): s
                   for s in specs}
        try:
            for fut in as_completed(futures):
                s = futures[fut]
                try:
                    on_result(fut.result())
                except Exception as e:  # the task itself catches job errors: this is a lost worker or the like
                    on_result(_crashed(s, describe_failure(e)))
        except BaseException:
            client.cancel(list(futures))
            raise
    return address
