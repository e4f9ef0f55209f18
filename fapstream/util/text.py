"""Values and messages shown on one bounded line, without ever building the whole text first.

A YAML file can hold a value whose full ``repr()`` is gigabytes (aliases repeating aliases, one long
string), and an exception's text can span lines, yet a message must stay one short line. :func:`one_line`
escapes line breaks and control characters and cuts text to a limit; :func:`short_repr` is ``repr()``
cut the same way, walking containers lazily, so the cost is bounded by the limit, not by the value.

Text read from a file (a bank's name, a stream's name, a label) is shown through these, never raw: the
control characters they escape (C0, DEL, C1, line separators, bidirectional overrides) are what a
terminal acts on (escape sequences set the title, clear the screen) or what reorders a line as shown.
:func:`has_control` tells whether a text holds any, for boundaries that refuse them.
"""

from __future__ import annotations

import logging
from typing import Any, Iterator

SHOWN_CHARS = 80  # how much of a value a message shows
_BIG_INT_BITS = 4096  # repr() of larger ints is slow (and refused past 4300 digits): they are described instead


def short_repr(value: Any, limit: int = SHOWN_CHARS) -> str:
    """``repr(value)``, or its first ``limit - 3`` characters and ``...`` when it is longer (cost bounded by limit)."""
    out: list[str] = []
    size = 0
    pieces = _pieces(value, set(), limit)
    try:
        for piece in pieces:
            out.append(piece)
            size += len(piece)
            if size > limit:
                break
    finally:
        pieces.close()
    text = "".join(out)
    return text if len(text) <= limit else text[:max(0, limit - 3)] + "..."


def shorten(text: Any, limit: int = SHOWN_CHARS) -> str:
    """Text (a YAML key, a path) as :func:`one_line` cut to ``limit``; other values as :func:`short_repr`."""
    if not isinstance(text, str):
        return short_repr(text, limit)
    return one_line(text, limit)


# characters a terminal acts on or that break or reorder a line: C0, DEL, C1 (0x9b is a one-byte CSI), the line
# and paragraph separators and the bidirectional embeddings, overrides and isolates; shown escaped
_CONTROL = (*range(0, 32), *range(127, 160), 0x2028, 0x2029, *range(0x202A, 0x202F), *range(0x2066, 0x206A))
_LINE_BREAKERS = {c: f"\\x{c:02x}" if c < 256 else f"\\u{c:04x}" for c in _CONTROL}
_LINE_BREAKERS.update({ord(k): v for k, v in (("\n", "\\n"), ("\r", "\\r"), ("\t", "\\t"))})
_CONTROL_SET = frozenset(map(chr, _CONTROL))


def has_control(text: str) -> bool:
    """Whether ``text`` holds a character :func:`one_line` escapes (a control or bidirectional character)."""
    return not _CONTROL_SET.isdisjoint(text)


class OneLineFormatter(logging.Formatter):
    """A log formatter whose every record is one line with control characters escaped (:func:`one_line`): a log
    message may carry text from a file."""

    def format(self, record: logging.LogRecord) -> str:
        """The formatted record, escaped (a traceback, when there is one, keeps its lines)."""
        exc, stack = record.exc_info, record.stack_info
        record.exc_info = record.stack_info = None
        try:
            text = one_line(super().format(record))
        finally:
            record.exc_info, record.stack_info = exc, stack
        if exc or stack:
            record.exc_text = None
            full = super().format(record)
            text += full[full.index("\n"):] if "\n" in full else ""
        return text


def one_line(text: Any, limit: int | None = None) -> str:
    """``text`` with line breaks and other control characters escaped (``\\n``, ``\\x00``), cut to its first
    ``limit - 3`` characters and ``...`` when longer than ``limit``. Anything else is shown by ``str()``; an
    exception without a message by its type's name."""
    if not isinstance(text, str):
        text = str(text) or (type(text).__name__ if isinstance(text, BaseException) else "")
    if limit is None:
        return text.translate(_LINE_BREAKERS)
    text = text[: limit + 1].translate(_LINE_BREAKERS)  # escaping only lengthens: one past the limit is enough
    return text if len(text) <= limit else text[:max(0, limit - 3)] + "..."


def _pieces(value: Any, active: set, limit: int) -> Iterator[str]:
    if isinstance(value, (str, bytes, bytearray)):
        # a slice one past the limit is enough to know the repr is too long
        yield repr(value[:limit + 1]) if len(value) > limit + 1 else repr(value)
        return
    if isinstance(value, int) and not isinstance(value, bool):
        yield repr(value) if value.bit_length() <= _BIG_INT_BITS else f"<int of {value.bit_length()} bits>"
        return
    walk = next((w for base, w in _CONTAINERS if isinstance(value, base)), None)
    if walk is None:
        yield repr(value)[:limit + 1]  # scalars (float, None, dates, ...) have short reprs
        return
    if id(value) in active:  # a value that holds itself: shown as repr() shows it
        yield _SELF.get(type(value), "[...]" if isinstance(value, list) else "{...}")
        return
    active.add(id(value))
    try:
        yield from walk(value, active, limit)
    finally:
        active.discard(id(value))


def _list(value, active, limit):
    yield "["
    for i, item in enumerate(value):
        if i:
            yield ", "
        yield from _pieces(item, active, limit)
    yield "]"


def _tuple(value, active, limit):
    yield "("
    for i, item in enumerate(value):
        if i:
            yield ", "
        yield from _pieces(item, active, limit)
    yield ",)" if len(value) == 1 else ")"


def _dict(value, active, limit):
    yield "{"
    for i, (k, v) in enumerate(value.items()):
        if i:
            yield ", "
        yield from _pieces(k, active, limit)
        yield ": "
        yield from _pieces(v, active, limit)
    yield "}"


def _set(value, active, limit):
    if not value:
        yield "set()" if isinstance(value, set) else "frozenset()"
        return
    frozen = not isinstance(value, set)
    yield "frozenset({" if frozen else "{"
    for i, item in enumerate(value):
        if i:
            yield ", "
        yield from _pieces(item, active, limit)
    yield "})" if frozen else "}"


# subclasses (YAML's LineDict, LineList) are shown as their base: their own repr could be unbounded
_CONTAINERS = ((list, _list), (tuple, _tuple), (dict, _dict), (set, _set), (frozenset, _set))
_SELF = {tuple: "(...)"}
