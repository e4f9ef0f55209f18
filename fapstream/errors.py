"""Error types: every user-facing failure is one of these, with a message that names where and what."""

from __future__ import annotations

import os


class FapstreamError(Exception):
    """Base class of every error fapstream raises on purpose (bad input, bad config, missing backend)."""


class FapFormatError(FapstreamError, ValueError):
    """A .fap file could not be read: names the file, the line, what was found and what was expected."""

    def __init__(self, path: str | os.PathLike | None, line: int | None, found: str, expected: str):
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.found = found
        self.expected = expected
        where = self.path or "<stream>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: expected {expected}, found {found}")


class BankError(FapstreamError, ValueError):
    """An expression bank, rig or mesh set is unusable (wrong shapes, missing FPs, bad file)."""


class ConfigError(FapstreamError, ValueError):
    """A configuration value is wrong: the message names the field (YAML path and line where known)."""


class RenderError(FapstreamError, RuntimeError):
    """Rendering or encoding failed (no GL platform, no codec, unwritable output)."""


class MissingDependency(FapstreamError, ImportError):
    """An optional dependency a feature needs is not installed: the message names the pip command that adds it."""


class CaptureError(FapstreamError, ValueError):
    """A face capture (Live Link Face CSV, named ARKit weights in CSV or JSON) could not be read or written: names
    the file, the line (and column or field), what was found and what was expected."""

    def __init__(self, path: str | os.PathLike | None, line: int | None, found: str, expected: str,
                 field: str | None = None):
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.field = field
        self.found = found
        self.expected = expected
        where = self.path or "<capture>"
        if line is not None:
            where = f"{where}:{line}"
        if field is not None:
            where = f"{where}: {field}"
        super().__init__(f"{where}: expected {expected}, found {found}")
