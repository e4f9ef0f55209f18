"""SIGTERM and orphaned processes, handled in one way by the renderer's workers and the batch's pool.

A terminated render must clean up (atomic writers remove their temporary files, run folders go), so SIGTERM is
turned into ``SystemExit(128 + signal)``, which unwinds ``with`` and ``finally`` blocks. A worker whose parent
was killed cannot be told to stop, so it watches its parent: :func:`check_parent` between frames, or
:func:`watch_parent`, a thread that terminates the process's main thread once the parent is gone.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time

ORPHAN_GRACE_S = 10.0  # how long an orphaned process's job has to clean up before the process leaves anyway

_terminated: list[int] = []  # the signals that stopped this process's work, if any


def _exit_once(signum, frame):
    # once: a second SIGTERM during the cleanup must not interrupt the cleanup
    signal.signal(signum, signal.SIG_IGN)
    _terminated.append(signum)
    raise SystemExit(128 + signum)


def _exit_each(signum, frame):
    raise SystemExit(128 + signum)


def exit_on_sigterm(once: bool = True) -> None:
    """Make SIGTERM raise SystemExit in this process (call from its main thread).

    ``once``: later SIGTERMs are ignored, so nothing interrupts the cleanup, and :func:`terminated_by` tells the
    signal. A process pool's worker, which outlives the job it was running, passes False: each SIGTERM raises.
    """
    signal.signal(signal.SIGTERM, _exit_once if once else _exit_each)


def terminated_by() -> int | None:
    """The signal that stopped this process's work (see :func:`exit_on_sigterm`), or None."""
    return _terminated[-1] if _terminated else None


@contextlib.contextmanager
def terminate_raises():
    """Turn SIGTERM into SystemExit while the block runs, so cleanup runs (main thread, default handler only)."""
    installed = False
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        exit_on_sigterm()
        installed = True
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


class Orphaned(Exception):
    """This worker's parent process has gone away."""


def check_parent(parent: int) -> None:
    """Raise :class:`Orphaned` if this process's parent is no longer ``parent`` (it died; init adopted us)."""
    if os.getppid() != parent:
        raise Orphaned()


def watch_parent(parent: int, name: str, grace_s: float = ORPHAN_GRACE_S) -> threading.Thread:
    """Start a daemon thread that stops this process once its parent is no longer ``parent``.

    A killed batch process cannot stop its pool: without this its processes would wait for work forever. The
    thread sends SIGTERM to the main thread (with :func:`exit_on_sigterm` installed, the running job unwinds),
    then leaves with exit status 1 after ``grace_s``: a pool's worker loop would take that SystemExit for the
    job's error and wait for the next job, on pipes the other pool processes keep open.
    """
    thread = threading.Thread(target=_watch, args=(parent, grace_s), name=name, daemon=True)
    thread.start()
    return thread


def _watch(parent: int, grace_s: float) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    # sent to the main thread itself: a process-wide signal may land on another thread and leave the main one blocked
    signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
    time.sleep(grace_s)
    os._exit(1)


@contextlib.contextmanager
def stop_on_interrupt(enabled: bool = True):
    """Within the block, Ctrl-C (SIGINT) sets the yielded :class:`threading.Event` instead of raising, so a loop
    over an endless source (a camera) can end cleanly and keep what it made; a second Ctrl-C raises as usual.
    Outside the main thread, or with ``enabled`` false, the event is never set and SIGINT is left alone."""
    stop = threading.Event()
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
