"""JSON values and files, and file hashes: what manifests, summaries and golden descriptions are made of."""

from __future__ import annotations

import hashlib
import json
import os

from .atomic import atomic_path


def jsonable(obj):
    """``obj`` as plain JSON values: tuples become lists, numpy values their Python equivalents."""
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write ``data`` as indented JSON atomically (nothing at ``path`` until it is complete)."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
