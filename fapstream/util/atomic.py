"""Atomic output: write to a temporary file beside the target, rename only on success.

Temporary names say whose they are: ``.NAME.part-PID-XXXXXX.EXT`` beside the target, and
``fapstream-PID-...`` folders in the system temp directory. A process killed with SIGKILL cannot
remove its own; the next write to the same target (:func:`atomic_path`, :func:`check_writable_folder`)
and the next per-run folder (:func:`run_folder`) remove those whose process is gone.
"""

from __future__ import annotations

import contextlib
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


def check_writable_folder(target: str | os.PathLike) -> None:
    """Raise a clear error now if the target is a folder, or its folder is missing or not writable."""
    target = os.fspath(target)
    folder = os.path.dirname(os.path.abspath(target))
    if os.path.isdir(target):
        raise FapstreamError(f"{target}: is a folder; expected a file name to write")
    if not os.path.isdir(folder):
        raise FapstreamError(f"{target}: output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FapstreamError(f"{target}: output folder {folder} is not writable")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path to write; on success it replaces ``target``, on any error (the rename included) it
    is removed."""
    check_writable_folder(target)
    remove_leftovers(target)
    tmp = temp_path_for(target)
    try:
        yield tmp
        if not os.path.exists(tmp):
            raise FapstreamError(f"{os.fspath(target)}: nothing was written")
        try:
            os.replace(tmp, os.fspath(target))
        except OSError as e:
            raise FapstreamError(f"{os.fspath(target)}: cannot replace it ({e.strerror})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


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
