"""Atomic output: write to a temporary file beside the target, rename only on success.

Temporary names say whose they are: ``.NAME.part-PID-XXXXXX.EXT`` beside the target, and
``fapstream-PID-...`` folders in the system temp directory. A process killed with SIGKILL cannot
remove its own; the next write to the same target (:func:`atomic_path`, :func:`check_writable_folder`)
and the next per-run folder (:func:`run_folder`) remove those whose process is gone.

A write that fails for a reason the user can act on (a full disk or quota, a file size limit, a folder the
process may not write: ``ENOSPC``, ``EDQUOT``, ``EFBIG``, ``EACCES``, ...) is one :class:`FapstreamError`
naming the target, with the temporary removed and the target as it was (:func:`write_error`).
:func:`atomic_paths` is the same for several files that are one output (a ``.gltf`` and its ``.bin``): all
are written first, then all replaced, and a failure leaves every old file as it was.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import secrets
import shutil
import tempfile
from typing import Iterator

from ..errors import FapstreamError

_PART = re.compile(r"\.part-(\d+)-[0-9a-f]+")


def temp_path_for(target: str | os.PathLike) -> str:
    """A hidden temporary name in the target's folder that keeps the target's extension."""
    target = os.fspath(target)
    folder, base = os.path.split(os.path.abspath(target))
    stem, ext = os.path.splitext(base)
    return os.path.join(folder, f".{stem}.part-{os.getpid()}-{secrets.token_hex(3)}{ext}")


def process_alive(pid: int) -> bool:
    """True while process ``pid`` exists (this one, or another's we may not signal)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_leftovers(target: str | os.PathLike) -> list[str]:
    """Remove temporaries of ``target`` (files and folders) left by processes that are gone; returns what went."""
    folder, base = os.path.split(os.path.abspath(os.fspath(target)))
    stem = os.path.splitext(base)[0]
    removed = []
    for path in glob.glob(os.path.join(glob.escape(folder), f".{glob.escape(stem)}.part-*")):
        m = _PART.search(os.path.basename(path))
        if m is None or process_alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path)
            else:
                os.remove(path)
            removed.append(path)
    return removed


# errors of a write that say the file system is full, or the file too large for it (or for this process's limit)
_NO_ROOM = {errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)}


def write_error(target: str | os.PathLike, e: OSError, tmp: str | None = None) -> FapstreamError | None:
    """The one-line error for an OSError raised while writing ``target`` (through its temporary ``tmp``), or None
    when it is not about the write (an input that could not be read keeps its own error)."""
    target = os.fspath(target)
    reason = e.strerror or type(e).__name__
    if e.errno in _NO_ROOM:
        return FapstreamError(f"{target}: cannot write it: {reason.lower()} (expected room for the whole file on its "
                              "file system, within the file size limit); nothing was written")
    names = {os.path.abspath(n) for n in (e.filename, e.filename2) if isinstance(n, (str, bytes, os.PathLike))
             and os.fsdecode(n)}
    if tmp is not None and os.path.abspath(tmp) in names:
        return FapstreamError(f"{target}: cannot write it: {reason.lower()} (expected a folder this process may "
                              "write); nothing was written")
    return None


def check_writable_folder(target: str | os.PathLike) -> None:
    """Raise a clear error now if the target is a folder, or its folder is missing or not writable: a file is
    created there and removed (permission bits do not tell, for root, a read-only mount or a special folder)."""
    target = os.fspath(target)
    folder = os.path.dirname(os.path.abspath(target))
    if os.path.isdir(target):
        raise FapstreamError(f"{target}: is a folder; expected a file name to write")
    if not os.path.isdir(folder):
        raise FapstreamError(f"{target}: output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FapstreamError(f"{target}: output folder {folder} is not writable")
    probe = temp_path_for(target)
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError as e:
        raise FapstreamError(f"{target}: output folder {folder} is not writable ({e.strerror or e})") from None
    with contextlib.suppress(OSError):
        os.remove(probe)


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path to write; on success it replaces ``target``, on any error (the rename included) it
    is removed."""
    with atomic_paths(target) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_paths(*targets: str | os.PathLike) -> Iterator[tuple[str, ...]]:
    """Yield a temporary path per target; on success every target is replaced by its temporary, on any error
    every temporary is removed and every target left as it was (a target replaced before a later one failed
    is put back from a hard link to its old file). Errors of the write itself: :func:`write_error`."""
    targets = tuple(os.fspath(t) for t in targets)
    for t in targets:
        check_writable_folder(t)
        remove_leftovers(t)
    tmps = tuple(temp_path_for(t) for t in targets)
    olds: list[str | None] = []  # hard links to the old files, made just before they are replaced
    done = 0
    try:
        try:
            yield tmps
        except OSError as e:  # the file it names, else (a full disk) every file of the set
            err = next((w for t, tmp in zip(targets, tmps, strict=True) if e.errno not in _NO_ROOM
                        and (w := write_error(t, e, tmp))), None) or write_error(" and ".join(targets), e)
            if err is None:
                raise
            raise err from None
        for t, tmp in zip(targets, tmps, strict=True):
            if not os.path.exists(tmp):
                raise FapstreamError(f"{t}: nothing was written")
        for t, tmp in zip(targets, tmps, strict=True):
            olds.append(_keep_old(t) if len(targets) > 1 else None)
            try:
                os.replace(tmp, t)
            except OSError as e:
                raise FapstreamError(f"{t}: cannot replace it ({e.strerror})") from None
            done += 1
    except BaseException:
        for t, old in zip(targets[:done], olds[:done], strict=True):  # put back what was replaced: one set
            with contextlib.suppress(OSError):
                if old is not None:
                    os.replace(old, t)
                else:
                    os.remove(t)
        for tmp in tmps:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        raise
    finally:
        for old in olds:
            if old is not None:
                with contextlib.suppress(OSError):
                    os.remove(old)


def _keep_old(target: str) -> str | None:
    """A hard link to ``target``'s current file beside it (None if there is none, or links are not possible)."""
    if not os.path.isfile(target):
        return None
    old = temp_path_for(target)
    try:
        os.link(target, old)
    except OSError:
        return None
    return old


RUN_PREFIX = "fapstream-"


def run_folder(kind: str = "run") -> str:
    """A new per-run temporary folder ``fapstream-PID-KIND-XXXX`` (folders of dead processes are removed first)."""
    base = tempfile.gettempdir()
    for path in glob.glob(os.path.join(base, f"{RUN_PREFIX}*")):
        m = re.match(rf"{RUN_PREFIX}(\d+)-", os.path.basename(path))
        if m and not process_alive(int(m.group(1))):
            shutil.rmtree(path, ignore_errors=True)
    return tempfile.mkdtemp(prefix=f"{RUN_PREFIX}{os.getpid()}-{kind}-")


@contextlib.contextmanager
def temporary_run_folder(kind: str = "run") -> Iterator[str]:
    """A per-run folder removed on every exit the process can catch (SIGKILL's leftovers go with the next run)."""
    path = run_folder(kind)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)
