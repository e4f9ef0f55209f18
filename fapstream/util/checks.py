"""Number and range checks, written once for play options, solver options, golden tolerances and server limits.

:func:`number` gives a value back as ``int`` or ``float`` when it is a finite number (a whole one for ``int``,
never a boolean) within its bounds, and otherwise raises an error that says what was expected and what was
found: ``expected a whole number in 1..64, got 0``. Where the error happened is the caller's to say: a prefix
(``solver ga: generations``), or a place in a YAML file whose ``error(message)`` adds the file and line.
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import ConfigError
from .text import short_repr


def expected_number(kind: type = float, lo: float | None = None, hi: float | None = None) -> str:
    """What :func:`number` expects, as messages say it: ``a whole number in 1..64``, ``a number >= 0``."""
    what = "a whole number" if kind is int else "a number"
    if lo is not None and hi is not None:
        return f"{what} in {_bound(lo)}..{_bound(hi)}"
    if lo is not None:
        return f"{what} >= {_bound(lo)}"
    if hi is not None:
        return f"{what} <= {_bound(hi)}"
    return what


def is_number(value: Any, kind: type = float) -> bool:
    """Whether ``value`` is a finite int or float (not a bool), and a whole one when ``kind`` is int."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if isinstance(value, int):  # as a float too when one is asked for: 2 ** 1024 has none
        return kind is int or value.bit_length() <= 1023
    return math.isfinite(value) and (kind is not int or value.is_integer())


def number(value: Any, kind: type = float, lo: float | None = None, hi: float | None = None, where: Any = None,
           text: bool = False) -> int | float:
    """``value`` as ``kind`` (int or float) if it is such a number within ``lo..hi`` (either bound may be None).

    Otherwise a ConfigError: ``where`` is a prefix for the message (``"port"``), an object whose ``error(message)``
    makes the exception (a YAML place), or None. ``text``: a string such as ``"8"`` is read as a number too
    (values from a ``key=value`` text).
    """
    got = value
    if text and isinstance(value, str):
        try:
            got = float(value.strip())
        except ValueError:
            pass
        else:
            if kind is int and got.is_integer():
                got = int(got)
    if not (is_number(got, kind) and (lo is None or got >= lo) and (hi is None or got <= hi)):
        raise failure(where, f"expected {expected_number(kind, lo, hi)}, got {short_repr(value)}")
    return kind(got)


def failure(where: Any, message: str) -> Exception:
    """The exception for ``message`` at ``where`` (see :func:`number`)."""
    if hasattr(where, "error"):
        return where.error(message)
    return ConfigError(message if where is None else f"{where}: {message}")


def _bound(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"
