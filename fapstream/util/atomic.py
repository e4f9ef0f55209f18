"""Atomic output: write to a temporary file beside the target, rename only on success."""

from __future__ import annotations

import contextlib
import os
import secrets
from typing import Iterator

from ..errors import FapstreamError


def temp_path_for(target: str | os.PathLike) -> str:
    """A hidden temporary name in the target's folder that keeps the target's extension."""
    target = os.fspath(target)
    folder, base = os.path.split(os.path.abspath(target))
    stem, ext = os.path.splitext(base)
    return os.path.join(folder, f".{stem}.part-{os.getpid()}-{secrets.token_hex(3)}{ext}")


def check_writable_folder(target: str | os.PathLike) -> None:
    """Raise a clear error now if the target's folder is missing or not writable."""
    folder = os.path.dirname(os.path.abspath(os.fspath(target)))
    if not os.path.isdir(folder):
        raise FapstreamError(f"{os.fspath(target)}: output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FapstreamError(f"{os.fspath(target)}: output folder {folder} is not writable")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path to write; on success it replaces ``target``, on any error it is removed."""
    check_writable_folder(target)
    tmp = temp_path_for(target)
    try:
        yield tmp
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    if not os.path.exists(tmp):
        raise FapstreamError(f"{os.fspath(target)}: nothing was written")
    os.replace(tmp, os.fspath(target))
