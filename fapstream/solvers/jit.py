"""Which implementation of the solver kernels and the mesh blend this process runs: numba's compiled code
(:mod:`.kernels`, :mod:`fapstream.bank.blend`) or their bit-identical numpy mirrors (:mod:`.kernels_np`).

Numba compiles the kernels on first use (seconds on a fresh install: README, "Speed and memory"), which would
otherwise be paid on a user's very first play. ``FAPSTREAM_KERNELS`` chooses:

- ``auto`` (the default): the compiled kernels when numba's on-disk cache already holds them (checked
  without compiling anything); otherwise the numpy mirrors for the whole of this process, while one
  detached, low-priority process compiles the kernels into the cache for the runs that follow;
- ``compiled``: compile in this process what the cache does not hold (benchmarks and tests use this);
- ``numpy``: the mirrors, without importing numba.

The choice is made once per process, on first use (:func:`kernels`). Both paths give bit-identical
results, so which one ran never shows in an output.

"The cache holds them" is answered in two steps. A compile that succeeds leaves a marker file named after
a hash of the kernels' sources and numba's version; with no marker the answer is no, without importing
numba (which alone takes a fraction of a second). With a marker, numba's cache is asked for each kernel's
signature (loading them, compiling nothing), so a cache numba itself finds stale (a touched source,
another CPU) also answers no. Only one background compile runs per cache folder at a time: it holds an
exclusive ``flock`` on a lock file there for as long as it runs, which the system releases however the
process ends. A compile that fails leaves a ``.failed`` file with its traceback and is not retried for
the same sources (``FAPSTREAM_KERNELS=compiled`` shows the error).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import logging
import os
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

from ..errors import ConfigError

log = logging.getLogger(__name__)

ENV = "FAPSTREAM_KERNELS"
MODES = ("auto", "compiled", "numpy")
LOCK_NAME = "fapstream-kernels.lock"

_lock = threading.RLock()
_chosen: dict = {}  # "path": "compiled" | "numpy", "module": the kernel module, "why": a sentence (replaced whole)


def mode() -> str:
    """The requested mode from ``FAPSTREAM_KERNELS``: auto, compiled or numpy."""
    value = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if value not in MODES:
        raise ConfigError(f"{ENV}={value!r}: expected one of {', '.join(MODES)}")
    return value


def kernels():
    """The kernel module this process runs (:mod:`.kernels` or :mod:`.kernels_np`; chosen on first call)."""
    chosen = _chosen or _decide()
    return chosen["module"]


def path() -> str:
    """Which kernels this process runs, ``compiled`` or ``numpy`` (choosing them if not yet done)."""
    return (_chosen or _decide())["path"]


def reason() -> str:
    """Why this process runs the kernels it does (one sentence, for logs and reports)."""
    return (_chosen or _decide())["why"]


def use(which: str) -> None:
    """Make this process run the ``compiled`` kernels (compiling what the cache lacks) or the ``numpy``
    mirrors from now on, whatever was chosen before (tests and benchmarks compare the two)."""
    from ..bank import blend

    if which not in ("compiled", "numpy"):
        raise ValueError(f"kernels must be compiled or numpy, got {which!r}")
    with _lock:
        if which == "compiled":
            compile_into_cache()
        blend.use(which)
        _set(which, "chosen by jit.use")


def _decide() -> dict:
    from ..bank import blend

    with _lock:
        if _chosen:
            return _chosen
        m = mode()
        if m == "compiled":
            compile_into_cache()
            return _set("compiled", "FAPSTREAM_KERNELS=compiled")
        if m == "numpy":
            return _set("numpy", "FAPSTREAM_KERNELS=numpy")
        if importlib.util.find_spec("numba") is None:
            return _set("numpy", "numba is not installed")
        try:
            marker = marker_path()
        except OSError as e:
            return _set("numpy", f"no writable kernel cache folder ({e})")
        if marker.is_file() and _load_compiled(blend):
            return _set("compiled", f"numba's cache holds the kernels ({marker.parent})")
        with contextlib.suppress(OSError):
            marker.unlink()  # no marker, or numba found its cache stale: it is not warm
        pid = start_background_compile()
        return _set("numpy", "numba's cache is cold; " + (
            f"compiling it in the background (pid {pid})" if pid else "a background compile is running or failed"))


def _load_compiled(blend) -> bool:
    """Load every compiled kernel and the blend from numba's cache; False (nothing compiled) if any is missing."""
    try:
        from . import kernels as nb

        found = nb.load_cached()
        if found is None:
            # this numba cannot be asked without compiling: trust the marker, compiling loads from the cache
            nb.compile_all()
            blend.use("compiled")
            return True
        if found and blend.compiled(load_only=True) is not None:
            blend.use("compiled")
            return True
    except Exception:  # a broken numba install: the mirrors give the same results
        log.debug("kernels: loading the compiled kernels failed", exc_info=True)
    return False


def _set(which: str, why: str) -> dict:
    global _chosen
    from ..bank import blend

    if which == "compiled":
        from . import kernels as module
    else:
        from . import kernels_np as module

        if blend.path() is None:
            blend.use("numpy")
    _chosen = {"path": which, "module": module, "why": why}
    log.info("kernels: %s (%s)", "compiled (numba)" if which == "compiled" else "numpy mirror", why)
    return _chosen


# -- the cache folder, its marker and lock -------------------------------------------------------------


def cache_folder() -> Path:
    """Where numba caches the kernels, and where the marker and the lock file go (created if missing)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        folder = Path(env)
    else:
        folder = Path(__file__).resolve().parent / "__pycache__"  # numba's own choice when writable
        probe = folder if folder.is_dir() else folder.parent
        if not os.access(probe, os.W_OK):
            from ..util.cache import cache_dir

            folder = cache_dir() / "numba"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def cache_key() -> str:
    """A hash of what the compiled kernels depend on: their sources, numba's and Python's versions."""
    from ..bank import blend

    h = hashlib.sha256(sys.version.encode())
    for source in (Path(__file__).with_name("kernels.py"), Path(blend.__file__)):
        h.update(source.read_bytes())
    for dist in ("numba", "llvmlite"):
        spec = importlib.util.find_spec(dist)
        if spec is not None and spec.origin:
            version = Path(spec.origin).with_name("_version.py")
            h.update(version.read_bytes() if version.is_file() else spec.origin.encode())
    return h.hexdigest()[:20]


def marker_path() -> Path:
    """The marker a successful compile of the current kernels leaves in the cache folder."""
    return cache_folder() / f"fapstream-kernels-{cache_key()}.ok"


def _failure_path() -> Path:
    return cache_folder() / f"fapstream-kernels-{cache_key()}.failed"


def compile_into_cache() -> None:
    """Compile (or load) every kernel and the blend into numba's cache in this process, then leave the marker."""
    from ..bank import blend
    from . import kernels as nb

    nb.compile_all()
    blend.use("compiled")
    try:
        _write(marker_path(), json.dumps({"numba": _numba_version(), "python": sys.version.split()[0],
                                          "time": time.time()}) + "\n")
        with contextlib.suppress(OSError):
            _failure_path().unlink()  # an earlier failure for these sources is no longer the news
    except OSError:  # an unwritable cache costs the next run a check, nothing else
        log.debug("kernels: could not write the cache marker", exc_info=True)


# -- the background compile ----------------------------------------------------------------------------


def start_background_compile() -> int | None:
    """Start one detached, low-priority process compiling the kernels into the cache and return its pid;
    None when one is already running (or the last one for these sources failed), or none could be started."""
    try:
        import fcntl
    except ImportError:  # no flock (not a POSIX system): no lock, so no background compile
        return None
    try:
        folder = cache_folder()
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return None  # a compile is running
        if marker_path().is_file() or _failure_path().is_file():
            return None
        env = dict(os.environ)
        # the child runs in the cache folder, so every path it is given must be absolute
        paths = [str(Path(__file__).resolve().parents[2])]
        paths += [os.path.abspath(p) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        env["PYTHONPATH"] = os.pathsep.join(paths)
        if env.get("NUMBA_CACHE_DIR"):
            env["NUMBA_CACHE_DIR"] = str(folder.resolve())
        env[ENV] = "compiled"
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
            env[var] = "1"
        code = f"import fapstream.solvers.jit as jit; jit._background_main({fd})"
        # the child inherits the locked descriptor: the lock is held for exactly as long as it runs
        proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, pass_fds=(fd,), start_new_session=True, env=env,
                                cwd=str(folder))
    except OSError:
        log.debug("kernels: could not start the background compile", exc_info=True)
        return None
    finally:
        os.close(fd)
    # a daemon thread reaps the child if it ends first (no zombie), and never holds up this process's exit;
    # if this process ends first the child is re-parented and reaped by init
    threading.Thread(target=proc.wait, name="fapstream-kernel-compile", daemon=True).start()
    log.info("kernels: compiling into %s in the background (pid %d)", folder, proc.pid)
    return proc.pid


def background_running() -> bool:
    """Whether a background compile holds the lock of this cache folder now."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(cache_folder() / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases a lock taken here
    return False


def wait_for_background(timeout: float = 600.0) -> bool:
    """Wait until no background compile runs in this cache folder; False if one still runs at ``timeout``."""
    end = time.monotonic() + timeout
    while background_running():
        if time.monotonic() >= end:
            return False
        time.sleep(0.1)
    return True


def _background_main(fd: int) -> None:
    """The background process: lowest priority, compile into the cache, record a failure; ``fd`` holds the lock."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # only ever the CPU nobody else wants
    except (AttributeError, OSError):
        with contextlib.suppress(OSError):
            os.nice(19)
    try:
        compile_into_cache()
    except Exception:
        with contextlib.suppress(OSError):
            _write(_failure_path(), traceback.format_exc())
        raise
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)


# -- helpers -------------------------------------------------------------------------------------------


def _write(target: Path, text: str) -> None:
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, target)


def _numba_version() -> str:
    import numba

    return numba.__version__
