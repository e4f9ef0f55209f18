"""The on-disk cache (built heads, parsed imports, built banks): ``$FAPSTREAM_CACHE`` or ``~/.cache/fapstream``."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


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
