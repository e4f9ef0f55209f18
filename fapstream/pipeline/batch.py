"""Batch renders: every job of a YAML batch file (see :mod:`fapstream.pipeline.config`), locally or on a dask cluster.

The whole file is parsed and checked first (:func:`~fapstream.pipeline.config.load_batch` plus the golden folders
here), so a typo stops the batch before anything renders. Then each job runs :func:`run_job` in a worker
process: it plays the job with :func:`fapstream.pipeline.play.play` (outputs are atomic, so a failed job leaves
nothing at its output path), runs the job's golden check if it has one, and returns a small
:class:`JobResult`. A job's failure (corrupt .fap, a bank that does not load, undecodable audio, a render
error, a golden mismatch) is caught in the worker and reported; the other jobs still run.

Executors:

- ``local`` (default): a ``spawn`` process pool (never ``fork``: a process that forked after GL was set up
  has an unusable context). Each pool process renders one job at a time with one renderer (the renderer
  allows one GL context per process) and keeps its loaded banks between jobs. With ``jobs=None`` the
  pool has one process per CPU, capped by the number of jobs, and each job then renders in one
  process with llvmpipe's threads shared out; on 2 cores that was a third faster at 320x240 and as
  fast at 640x480 as one job at a time (measured: docs/batch.md). ``jobs=1`` runs the jobs one after another, each rendering with
  the player's own worker count.
- ``inline`` (Python API only): every job in the calling process, one after another; for tests and debugging.
- ``dask``: :mod:`dask.distributed`, to ``scheduler`` (an address such as ``tcp://host:8786``) or to a
  ``LocalCluster`` of small worker processes when no address is given. Paths must then be valid on the
  workers (a shared file system), and the workers need fapstream installed.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

from ..util.atomic import atomic_path
from .config import Batch, Job, check_paths, load_batch
from ..errors import ConfigError, FapstreamError
from ..util.jsonio import file_sha256, write_json
from ..util.text import shorten
from .options import RESUME_IGNORES, PlayOptions
from .provenance import manifest_path_for, versions

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask", "inline")  # inline: in this process, one job after another (tests, debugging)
SUMMARY_FORMAT = 1
# a dask worker runs tasks in threads; the renderer allows one GL context per process, so jobs there take turns
_GL_LOCK = threading.Lock()


@dataclass
class JobSpec:
    """What a worker needs to run one job (picklable)."""

    job: Job
    render: bool = True  # False: the output is current (--resume); only the golden check runs
    update_goldens: bool = False
    log_level: int = logging.WARNING  # log records at or above this go back to the caller
    batch_path: str = ""


@dataclass
class JobResult:
    """What one job did (small and picklable, returned by workers)."""

    index: int
    name: str
    status: str  # ok | failed | skipped
    input: str
    output: str | None
    export_meshes: str | None = None
    frames: int | None = None
    seconds: float = 0.0
    manifest: str | None = None
    error: str | None = None
    golden: dict | None = None  # CheckResult.to_json() of the job's golden check
    warnings: list[str] = field(default_factory=list)
    worker: str = ""

    @property
    def ok(self) -> bool:
        """True unless the job failed."""
        return self.status != "failed"

    @property
    def label(self) -> str:
        """``job 3 'name'``: how messages name the job."""
        return f"job {self.index} {self.name!r}"

    def message(self) -> str:
        """One line: the job, its input file unless the cause names it, and the cause (or the outcome)."""
        if self.status != "failed":
            return f"{self.label}: {self.status}"
        cause = self.error or "failed"
        where = "" if self.input in cause else f" ({_show_path(self.input)})"
        return f"{self.label}{where}: {cause}"

    def golden_status(self) -> str:
        """pass, FAIL, updated, or - (no golden check)."""
        if not self.golden:
            return "-"
        return {"fail": "FAIL"}.get(self.golden["status"], self.golden["status"])


# ------------------------------------------------------------------------------------------- fingerprints


def file_fingerprint(path: str) -> dict:
    """Size, mtime and SHA-256 of a file: how --resume tells whether an input changed."""
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": file_sha256(path)}


def job_input_files(job: Job) -> list[str]:
    """The files a job's output depends on: the .fap, the audio, and the bank's files (a bank file, a recipes
    file; the built-in head is covered by versions)."""
    from ..bank.sources import BankSpec

    out = [job.input]
    if job.options.audio:
        out.append(job.options.audio)
    out += BankSpec.parse(job.options.bank).files()
    return [os.path.abspath(p) for p in out]


def _same_file(recorded: dict | None, path: str) -> bool:
    if not isinstance(recorded, dict) or not os.path.isfile(path):
        return False
    st = os.stat(path)
    if st.st_size != recorded.get("size"):
        return False
    if st.st_mtime_ns == recorded.get("mtime_ns"):
        return True
    return file_sha256(path) == recorded.get("sha256")  # touched but unchanged (a fresh checkout, a copy)


def options_record(opts: PlayOptions) -> dict:
    """A job's options as the manifest records them, minus the ones that cannot change the output."""
    return opts.record(lambda o: o.output)


def _mapping(value) -> dict:
    return value if isinstance(value, dict) else {}  # a hand-edited manifest: the job then just runs again


def _recorded_frames(manifest: dict) -> int | None:
    n = manifest.get("frames")
    return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else None


def _has_sequence(job: Job) -> bool:
    from ..render.video import output_kind

    meshes = job.options.export_meshes
    return bool(job.output and output_kind(job.output) == "png-sequence") or bool(meshes and "%" in meshes)


def _output_files(job: Job, n: int):
    """(kind, path) of every file the job's outputs consist of, for ``n`` frames (lazily: ``n`` comes from a file)."""
    from ..render.video import output_kind

    if job.output:
        kind = output_kind(job.output)
        if kind == "png-sequence":
            folder, pattern = os.path.split(job.output)
            yield from (("png-frame", os.path.join(folder, pattern % i)) for i in range(n))
        else:
            yield kind, job.output
    target = job.options.export_meshes
    if target:
        if "%" in target:
            yield from (("obj-frame", target % i) for i in range(n))
        else:
            yield "npz", target


def _outputs_exist(job: Job, manifest: dict) -> bool:
    n = _recorded_frames(manifest)
    if n is None and _has_sequence(job):
        return False
    return all(os.path.isfile(path) for _, path in _output_files(job, n or 0))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the empty IEND chunk every complete PNG ends with


def output_problem(job: Job, manifest: dict) -> str | None:
    """None if every output of ``job`` is readable and holds the manifest's frames, else what is wrong with it."""
    # a 0-byte, truncated or unreadable output is rendered again, never skipped
    n = _recorded_frames(manifest)
    if n is None:
        return "manifest records no frame count"
    for kind, path in _output_files(job, n):
        problem = _file_problem(kind, path, n)
        if problem is not None:
            return f"output {_show_path(path)} {problem}"
    return None


def _file_problem(kind: str, path: str, frames: int) -> str | None:
    try:
        size = os.path.getsize(path)
    except OSError:
        return "is missing"
    if size == 0:
        return "is empty"
    try:
        if kind in ("video", "gif"):
            from ..render.video import probe_media

            got = probe_media(path).frames
        elif kind == "png":
            from PIL import Image

            with Image.open(path) as im:
                im.load()  # decodes every row: a truncated file fails here
            got = 1
        elif kind == "png-frame":
            with open(path, "rb") as fh:
                head = fh.read(len(_PNG_SIGNATURE))
                fh.seek(max(0, size - len(_PNG_END)))
                tail = fh.read()
            if head != _PNG_SIGNATURE or tail != _PNG_END:
                return "is not a complete PNG"
            return None
        elif kind == "npz":
            got = _npz_frames(path)
        else:  # an OBJ frame: text whose every line ends in a newline, so a file cut mid-line shows it
            with open(path, "rb") as fh:
                fh.seek(size - 1)
                return None if fh.read(1) == b"\n" else "is cut off (no newline at its end)"
    except Exception as e:  # whatever a damaged file makes a reader raise, the answer is the same: render again
        return f"is unreadable ({shorten(f'{type(e).__name__}: {_one_line(e)}', 160)})"
    if got != frames:
        return f"holds {got} of the {frames} frames the manifest records"
    return None


def _npz_frames(path: str) -> int:
    """Frames in an exported .npz (the first axis of positions), from the checked headers: no data is read."""
    from ..util.npzio import Npz

    # the headers are checked against the members' real sizes, so a cut-off member shows here too
    with Npz(path, "mesh export", streamed=("positions",)) as z:
        return int(z.member("positions").shape[0])


def resume_reason(job: Job, now_versions: dict) -> str | None:
    """None if the job's complete output and manifest match its config (--resume may skip it), else why it runs."""
    target = job.output or job.options.export_meshes
    mpath = manifest_path_for(target)
    try:
        with open(mpath, encoding="utf-8") as fh:
            manifest = json.load(fh)
    except FileNotFoundError:
        return "no manifest"
    except (OSError, ValueError) as e:
        return f"unreadable manifest ({e})"
    if not isinstance(manifest, dict):
        return "unreadable manifest (not a JSON object)"
    if not _outputs_exist(job, manifest):
        return "output missing"
    if manifest.get("input") != os.path.abspath(job.input):
        return "input changed"
    old = dict(_mapping(manifest.get("options")))
    for k in RESUME_IGNORES:
        old.pop(k, None)
    new = options_record(job.options)
    if old != new:
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        return f"options changed ({', '.join(changed)})"
    if manifest.get("versions") != now_versions:
        return "library versions changed"
    recorded = _mapping(_mapping(manifest.get("batch")).get("inputs"))
    for path in job_input_files(job):
        if not _same_file(recorded.get(path), path):
            return f"{os.path.basename(path)} changed"
    # last: it reads the outputs (a video is decoded to count its frames)
    return output_problem(job, manifest)


# ------------------------------------------------------------------------------------------ the job itself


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


def _one_line(text: str) -> str:
    return " / ".join(part.strip() for part in str(text).splitlines() if part.strip())


def describe_failure(exc: BaseException) -> str:
    """The cause of a job's failure in one line (fapstream's own errors already name their file and line)."""
    return _one_line(exc) if isinstance(exc, FapstreamError) else f"{type(exc).__name__}: {_one_line(exc)}"


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _prepare_folders(job: Job) -> None:
    """Create output folders (batch files write under out/...); the player itself wants them to exist."""
    for target in (job.output, job.options.export_meshes):
        if target:
            os.makedirs(os.path.dirname(os.path.abspath(target)), exist_ok=True)


def _record_batch_info(manifest_path: str, spec: JobSpec) -> None:
    """Add what --resume needs (input fingerprints) to the manifest the player wrote."""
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
    # SIGTERM unwinds the job (atomic writers remove their temporary files) instead of killing it mid-write
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    threading.Thread(target=_watch_parent, args=(parent,), name="fapstream-batch-parent", daemon=True).start()


_ORPHAN_GRACE_S = 10.0


def _exit_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


def _watch_parent(parent: int) -> None:
    """A killed batch process cannot stop its pool: without this its processes would wait for work forever."""
    while os.getppid() == parent:
        time.sleep(0.5)
    # SIGTERM unwinds a running job (its writers remove their temporary files); sent to the main thread itself,
    # since a process-wide signal may land on another thread and leave the main one blocked
    signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
    # the pool's worker loop treats that SystemExit as the job's error and waits for the next job, on pipes the
    # other pool processes keep open: leave once the job has had time to clean up
    time.sleep(_ORPHAN_GRACE_S)
    os._exit(1)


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
                        for fut, s in running.items():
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
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ConfigError("--executor dask needs dask.distributed: pip install 'fapstream[dask]'") from None
    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout="20s"))
            except (OSError, TimeoutError) as e:
                raise FapstreamError(f"--scheduler {scheduler}: cannot connect ({e})") from None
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
                    on_result(_crashed(s, f"{type(e).__name__}: {_one_line(e)}"))
        except BaseException:
            client.cancel(list(futures))
            raise
    return address


# --------------------------------------------------------------------------------------------- a batch


@dataclass
class BatchReport:
    """The outcome of :func:`run_batch`: one result per job, in job order."""

    batch: str
    executor: str
    parallel: int | None
    results: list[JobResult]
    seconds: float
    started: str
    scheduler: str | None = None

    @property
    def failed(self) -> list[JobResult]:
        """Results of the jobs that failed."""
        return [r for r in self.results if r.status == "failed"]

    @property
    def ok(self) -> bool:
        """True when no job failed."""
        return not self.failed

    def counts(self) -> dict:
        """Jobs per status."""
        out = {"ok": 0, "skipped": 0, "failed": 0}
        for r in self.results:
            out[r.status] = out.get(r.status, 0) + 1
        return out

    def to_json(self) -> dict:
        """The summary JSON (see docs/batch.md)."""
        return {"format": SUMMARY_FORMAT, "batch": os.path.abspath(self.batch), "executor": self.executor,
                "scheduler": self.scheduler, "parallel": self.parallel, "started": self.started,
                "seconds": round(self.seconds, 3), "counts": self.counts(), "ok": self.ok,
                "jobs": [_result_json(r) for r in self.results]}

    def table(self) -> str:
        """The summary table: job, status, golden, frames, seconds, output."""
        rows = [("#", "job", "status", "golden", "frames", "seconds", "output")]
        for r in self.results:
            rows.append((str(r.index), r.name, r.status if r.status != "failed" else "FAILED", r.golden_status(),
                         "-" if r.frames is None else str(r.frames), f"{r.seconds:.2f}",
                         _show_path(r.output or r.export_meshes or "-")))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        right = {0, 4, 5}
        lines = ["  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths)))
                 .rstrip() for row in rows]
        return "\n".join(lines)


def _result_json(r: JobResult) -> dict:
    d = asdict(r)
    d["seconds"] = round(r.seconds, 3)
    return d


def _show_path(path: str) -> str:
    """A path relative to the working folder when it is inside it (shorter tables and messages)."""
    if path in ("-", "") or not os.path.isabs(path):
        return path
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def show_paths(text: str) -> str:
    """``text`` with absolute paths under the working folder shortened to relative ones."""
    cwd = os.getcwd().rstrip(os.sep) + os.sep
    return text.replace(cwd, "")


def default_summary_path(batch: Batch) -> str:
    """``<the outputs' common folder>/<batch file stem>.summary.json`` (beside the batch file if no output)."""
    stem = os.path.splitext(os.path.basename(batch.path))[0]
    folders = [os.path.dirname(os.path.abspath(t)) for j in batch.jobs
               for t in (j.output, j.options.export_meshes) if t]
    folder = os.path.commonpath(folders) if folders else os.path.dirname(os.path.abspath(batch.path))
    if folder == os.path.dirname(folder):  # the file-system root: outputs everywhere; keep it with the batch file
        folder = os.path.dirname(os.path.abspath(batch.path))
    return os.path.join(folder, f"{stem}.summary.json")


def write_summary(report: BatchReport, path: str) -> None:
    """Write the summary JSON atomically (creating its folder)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(report.to_json(), fh, indent=2)
        fh.write("\n")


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
            raise ConfigError(f"{where}.golden: no such folder {job.golden} (create the goldens with "
                              f"`fapplay batch {batch.path} --update-goldens` or `fapplay check --update`)")


def prepare(batch: Batch, overrides: dict | None = None) -> Batch:
    """The batch with ``overrides`` (e.g. gl, workers from the command line) applied to every job."""
    if not overrides:
        return batch
    jobs = [replace(j, options=replace(j.options, **overrides).check()) for j in batch.jobs]
    return replace(batch, jobs=jobs)


def run_batch(batch: Batch | str, executor: str = "local", jobs: int | None = None, scheduler: str | None = None,
              resume: bool = False, update_goldens: bool = False, overrides: dict | None = None,
              on_result: Callable[[JobResult], None] | None = None, log_level: int = logging.WARNING,
              _func: Callable[[JobSpec], JobResult] = run_job) -> BatchReport:
    """Run every job of a batch (a Batch or a batch file path) and report each; never stops at a failed job."""
    from ..render.clip import cpu_count

    if isinstance(batch, str):
        batch = load_batch(batch)
    if executor not in EXECUTORS:
        raise ConfigError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs: expected a whole number >= 1, got {jobs}")
    if scheduler and executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    batch = prepare(batch, overrides)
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
                           frames=_manifest_frames(job), manifest=manifest_path_for(job.output or
                                                                                     job.options.export_meshes)))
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
            run_local(specs, parallel, done, func=_func)
        elif executor == "inline":
            parallel = 1
            for s in specs:
                done(_func(s))
        else:
            parallel = jobs or 2
            address = run_dask(specs, done, scheduler=scheduler, workers=parallel)
    ordered = [results[j.index] for j in batch.jobs]
    return BatchReport(batch.path, executor, parallel, ordered, time.perf_counter() - t0, started,
                       scheduler or address if executor == "dask" else None)


def _manifest_frames(job: Job) -> int | None:
    with contextlib.suppress(OSError, ValueError):
        with open(manifest_path_for(job.output or job.options.export_meshes), encoding="utf-8") as fh:
            return json.load(fh).get("frames")
    return None
