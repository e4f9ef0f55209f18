"""The on-disk cache (built heads, parsed imports, built banks): ``$FAPSTREAM_CACHE`` or ``~/.cache/fapstream``.

Every cache goes through :func:`cached`: the file ``cache_dir()/KIND-KEY.SUFFIX`` is loaded when it is
there and readable, otherwise the value is built and written atomically. The cache is only ever a
shortcut: a damaged, stale or unwritable cache costs a rebuild, never an error.

**Prebuilt entries**: the package ships a few entries a fresh install would otherwise build on its first play
(the built-in head, its bank, their ambient occlusion: ``scripts/make_prebuilt.py``), xz-compressed under
:data:`PREBUILT_DIR` with the same ``KIND-KEY.SUFFIX`` names. A missing cache file whose key has a prebuilt
entry is unpacked from it instead of built. Keys are made from the inputs' content, so an entry is found only
for exactly the inputs it was built from: a changed generator, bank code or recipe has another key and builds
as before (``tests/test_prebuilt.py`` fails until the entries are made again).
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import logging
import lzma
import os
import shutil
from pathlib import Path
from typing import Callable, TypeVar

from ..errors import FapstreamError
from .atomic import atomic_path

log = logging.getLogger(__name__)

T = TypeVar("T")

PREBUILT_DIR = Path(__file__).resolve().parent.parent / "data" / "prebuilt"
PREBUILT_SUFFIX = ".xz"
_NOTHING = object()


def cache_dir() -> Path:
    """The cache folder (created on first use)."""
    root = os.environ.get("FAPSTREAM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "fapstream")
    p = Path(root)
    p.mkdir(parents=True, exist_ok=True)
    return p


def digest(*parts: object) -> str:
    """A short stable hash of the given parts (strings, bytes or anything with a str)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else str(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


def cache_file(kind: str, key: str, suffix: str = ".npz") -> Path:
    """The cache file of ``kind`` under ``key``: ``cache_dir()/KIND-KEY.SUFFIX`` (OSError if no folder)."""
    for what, text in (("kind", kind), ("key", key)):
        if not text or "/" in text or os.sep in text or text.startswith("."):
            raise ValueError(f"cache {what} {text!r}: expected a non-empty file-name part without '/' or a leading '.'")
    return cache_dir() / f"{kind}-{key}{suffix}"


def cached(kind: str, key: str, build: Callable[[], T], save: Callable[[T, str], None],
           load: Callable[[Path], T], *, suffix: str = ".npz", prune: bool = False) -> T:
    """``load`` the cache file of ``kind``/``key`` if possible, else ``build`` it and ``save`` it atomically.

    ``load(path)`` must raise on a damaged or stale file (it is then rebuilt); ``save(value, tmp)`` writes
    to the temporary path it is given, renamed to the final name only once it returns. Exceptions
    from ``build`` propagate and leave no file. An unusable cache folder (missing, read-only, full)
    means building in memory. ``prune`` deletes the other files of this ``kind`` after a save (the
    older versions a changed key leaves behind); it never touches a longer kind such as ``KIND-x``,
    which is why a pruned key may not hold a '-'.
    """
    if prune and "-" in key:
        raise ValueError(f"cache key {key!r}: a pruned cache's key may not hold '-' (it would read as a longer kind)")
    try:
        path = cache_file(kind, key, suffix)
    except OSError as e:
        log.info("no usable cache folder for %s (%s): building in memory", kind, e)
        return build()
    if path.is_file():
        try:
            return load(path)
        except Exception as e:  # truncated, foreign or stale: the cache is a shortcut, so rebuild
            log.info("rebuilding %s cache %s (%s)", kind, path, e)
    value = _unpacked(kind, key, suffix, path, load)
    if value is not _NOTHING:
        if prune:
            _prune(path, kind, suffix)
        return value
    value = build()
    try:
        with atomic_path(path) as tmp:
            save(value, tmp)
    except (OSError, FapstreamError) as e:
        log.info("could not write %s cache %s (%s): keeping it in memory only", kind, path, e)
        return value
    except Exception as e:  # a bug in save must not cost the caller the value it already has
        log.warning("could not write %s cache %s (%s: %s)", kind, path, type(e).__name__, e)
        return value
    if prune:
        _prune(path, kind, suffix)
    return value


def prebuilt_file(kind: str, key: str, suffix: str = ".npz") -> Path:
    """Where the package's prebuilt entry of ``kind``/``key`` is (whether or not it exists)."""
    return PREBUILT_DIR / f"{kind}-{key}{suffix}{PREBUILT_SUFFIX}"


def _unpacked(kind: str, key: str, suffix: str, path: Path, load: Callable[[Path], T]):
    """The prebuilt entry of ``kind``/``key`` unpacked to the cache file ``path`` and loaded; ``_NOTHING`` when
    there is none, or it cannot be unpacked or loaded (then the caller builds, as without it)."""
    src = prebuilt_file(kind, key, suffix)
    if not src.is_file():
        return _NOTHING
    try:
        with atomic_path(path) as tmp, lzma.open(src) as fin, open(tmp, "wb") as fout:
            shutil.copyfileobj(fin, fout, 1 << 20)
        return load(path)
    except Exception as e:  # the prebuilt entry is a shortcut too
        log.info("not using the prebuilt %s entry %s (%s: %s)", kind, src.name, type(e).__name__, e)
        with contextlib.suppress(OSError):
            path.unlink()
        return _NOTHING


def _prune(keep: Path, kind: str, suffix: str) -> None:
    """Delete the cache files of ``kind`` other than ``keep`` (keys holding '-' belong to longer kinds)."""
    for old in keep.parent.glob(glob.escape(f"{kind}-") + "*" + glob.escape(suffix)):
        other_key = old.name[len(kind) + 1:len(old.name) - len(suffix)]
        if old != keep and other_key and "-" not in other_key:
            with contextlib.suppress(OSError):
                old.unlink()
