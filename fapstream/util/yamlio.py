"""YAML loading that remembers where each value came from, so errors can name the file and line.

Files are untrusted input, so reading them is bounded (each limit is refused with the file and line):

- :data:`MAX_BYTES`: at most 16 MiB of UTF-8 text (read no further than that, whatever the file is);
- :data:`MAX_NODES`: at most 500,000 values, counting each alias as the values it repeats, so a
  "billion laughs" document (anchors of aliases of anchors) stops after that much work, not at the end;
- :data:`MAX_DEPTH`: at most 64 levels of nesting (deeper would exhaust Python's stack);
- integers of at most :data:`MAX_INT_DIGITS` (308) digits, so a float can hold them (Python itself
  refuses to parse past 4300 digits, with a ValueError that is no YAML error).
"""

from __future__ import annotations

import os
import re

import yaml
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.resolver import Resolver

from ..errors import ConfigError
from .text import one_line, short_repr, shorten

MAX_BYTES = 16 * 1024 * 1024
MAX_NODES = 500_000  # 10,000 jobs (the batch limit) of 50 values each
MAX_DEPTH = 64
MAX_INT_DIGITS = 308  # decimal digits; 10**308 is about the largest a float holds

try:  # libyaml's scanner and parser are twice as fast; the composing (and counting) stays in Python
    from yaml._yaml import CParser

    _PARSING: tuple = (CParser,)
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    _PARSING = (Reader, Scanner, Parser)


class LineDict(dict):
    """A mapping read from YAML; ``line_of(key)`` is the 1-based line of the key, ``line`` of the mapping."""

    line: int = 0
    key_lines: dict

    def line_of(self, key) -> int:
        """1-based line where ``key`` was written (the mapping's own line if unknown)."""
        return self.key_lines.get(key, self.line)


class LineList(list):
    """A sequence read from YAML; ``line_of(i)`` is the 1-based line of item ``i``."""

    line: int = 0
    item_lines: list

    def line_of(self, i: int) -> int:
        """1-based line where item ``i`` starts."""
        return self.item_lines[i] if 0 <= i < len(self.item_lines) else self.line


class _Limit(Exception):
    """A document past one of the limits: the message says what was expected, the mark where."""

    def __init__(self, message: str, mark):
        super().__init__(message)
        self.mark = mark


class _Loader(Composer, *_PARSING, SafeConstructor, Resolver):
    """SafeLoader's rules with every node counted as it is composed (aliases by the size of what they repeat)."""

    def __init__(self, stream: str):
        if len(_PARSING) == 1:
            _PARSING[0].__init__(self, stream)
        else:  # pragma: no cover - pure-Python PyYAML
            reader, scanner, parser = _PARSING
            reader.__init__(self, stream)
            scanner.__init__(self)
            parser.__init__(self)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self._nodes = 0  # values composed so far, aliases expanded
        self._depth = 0
        self._sizes: dict = {}  # anchored node -> its expanded size (absent while it is being composed)

    def _grow(self, n: int, mark) -> None:
        self._nodes += n
        if self._nodes > MAX_NODES:
            raise _Limit(f"expected at most {MAX_NODES:,} YAML values (each alias counted as the values it "
                         f"repeats), found more by this line", mark)

    def compose_node(self, parent, index):
        """Compose one node as PyYAML does, counting it (and refusing a document past the limits)."""
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            target = self.anchors.get(event.anchor)
            if target is not None:  # an undefined alias is PyYAML's own error
                size = self._sizes.get(target)
                if size is None:
                    raise _Limit(f"expected a finite document, found alias *{shorten(event.anchor)} inside the "
                                 "value it repeats", event.start_mark)
                self._grow(size, event.start_mark)
            return super().compose_node(parent, index)
        if self._depth >= MAX_DEPTH:
            raise _Limit(f"expected YAML nested at most {MAX_DEPTH} levels deep, found deeper nesting",
                         event.start_mark)
        before = self._nodes
        self._grow(1, event.start_mark)
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if getattr(event, "anchor", None) is not None:
            self._sizes[node] = self._nodes - before
        return node

    def construct_object(self, node, deep=False):
        """Construct as PyYAML does; a value its constructor cannot take (``!!float abc``) is an error at its line."""
        try:
            return super().construct_object(node, deep=deep)
        except _CONSTRUCTION_ERRORS as e:
            tag = str(node.tag).replace("tag:yaml.org,2002:", "!!")
            raise ConstructorError(None, None, f"not a valid {shorten(tag)} value ({one_line(e, 120)})",
                                   node.start_mark) from None


# what SafeConstructor's own constructors raise on values of an explicit tag they cannot take: !!float abc
# (ValueError), !!bool abc (KeyError), !!timestamp abc (AttributeError), !!map [1] (AttributeError)
_CONSTRUCTION_ERRORS = (ValueError, KeyError, AttributeError, TypeError, OverflowError)


def _mapping(loader: _Loader, node: yaml.MappingNode) -> LineDict:
    loader.flatten_mapping(node)
    out = LineDict()
    out.line = node.start_mark.line + 1
    out.key_lines = {}
    for knode, vnode in node.value:
        key = loader.construct_object(knode, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(None, None, "unhashable key", knode.start_mark) from None
        if key in out:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {short_repr(key)}", knode.start_mark)
        out[key] = loader.construct_object(vnode, deep=True)
        out.key_lines[key] = knode.start_mark.line + 1
    return out


def _sequence(loader: _Loader, node: yaml.SequenceNode) -> LineList:
    out = LineList(loader.construct_object(n, deep=True) for n in node.value)
    out.line = node.start_mark.line + 1
    out.item_lines = [n.start_mark.line + 1 for n in node.value]
    return out


# YAML 1.1 reads 30:31 as a base-60 number (1831): a frame range would silently become a frame. Ints
# and floats are resolved here without the sexagesimal forms, so `frames: 30:31` stays text.
_INT, _FLOAT = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT, _FLOAT)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    _INT, re.compile(r"^(?:[-+]?0b[0-1_]+|[-+]?0[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$"),
    list("-+0123456789"))
_Loader.add_implicit_resolver(
    _FLOAT, re.compile(r"^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)?|[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def _int(loader: _Loader, node: yaml.ScalarNode) -> int:
    text = loader.construct_scalar(node)
    digits = len(text.lstrip("+-").replace("_", ""))
    if digits > MAX_INT_DIGITS:
        raise _Limit(f"expected an integer of at most {MAX_INT_DIGITS} digits, found one of {digits:,}",
                     node.start_mark)
    try:
        return SafeConstructor.construct_yaml_int(loader, node)
    except ValueError:
        raise ConstructorError(None, None, f"expected an integer, got {short_repr(text)}", node.start_mark) from None


_Loader.add_constructor(_INT, _int)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _sequence)


def load_yaml(path: str | os.PathLike, text: str | None = None):
    """Parse a YAML file (or ``text`` named ``path``) into LineDict/LineList values; errors name file and line."""
    path = os.fspath(path)
    if text is None:
        text = read_text(path)
    elif len(text) > MAX_BYTES:
        line = text.count("\n", 0, MAX_BYTES) + 1
        raise ConfigError(f"{path}:{line}: expected at most {_mib(MAX_BYTES)} of YAML, found {_mib(len(text))}")
    loader = None
    try:
        loader = _Loader(text)  # PyYAML's own reader checks the characters already here
        return loader.get_single_data()
    except _Limit as e:
        raise ConfigError(f"{path}:{e.mark.line + 1}: {e}") from None
    except yaml.reader.ReaderError as e:  # a character YAML does not allow: it has a position, not a mark
        line = _line_at(text, e.position) if isinstance(e.position, int) else None
        where = f"{path}:{line}" if line else path
        shown = f"#x{e.character:04x}" if isinstance(e.character, int) else short_repr(e.character)
        raise ConfigError(f"{where}: expected printable text, found character {shown} ({e.reason})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else path
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{where}: invalid YAML ({one_line(problem, 200)})") from None
    except _CONSTRUCTION_ERRORS as e:  # from the second half of a two-step constructor (!!set, !!omap), unmarked
        raise ConfigError(f"{path}: invalid YAML ({one_line(e, 200)})") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_text(path: str) -> str:
    """A file's UTF-8 text, at most :data:`MAX_BYTES`; ConfigError names the file (and the line of a bad byte)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)  # no further: the file may be huge or endless (a device, a pipe)
            if len(data) > MAX_BYTES:
                try:
                    size = os.fstat(fh.fileno()).st_size
                except OSError:
                    size = 0
                got = f"found {_mib(size)}" if size > MAX_BYTES else "found more"  # a device or pipe has no size
                line = data.count(b"\n") + 1  # where the limit is passed
                raise ConfigError(f"{path}:{line}: expected a YAML file of at most {_mib(MAX_BYTES)}, {got}")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise ConfigError(f"{path}:{line}: expected UTF-8 text, found byte 0x{data[e.start]:02x} at offset "
                          f"{e.start:,}") from None


def _line_at(text: str, position: int) -> int:
    """1-based line of a reader error's position: libyaml counts UTF-8 bytes, PyYAML's own reader characters."""
    if len(_PARSING) == 1 and not text.isascii():
        return text.encode("utf-8", "surrogatepass")[:position].count(b"\n") + 1
    return text.count("\n", 0, position) + 1


def _mib(n: int) -> str:
    return f"{n / (1024 * 1024):.1f} MiB" if n % (1024 * 1024) else f"{n // (1024 * 1024)} MiB"


def line_of(container, key) -> int | None:
    """Line of ``key`` in a LineDict/LineList, or None for plain containers."""
    f = getattr(container, "line_of", None)
    return f(key) if f else None


def load_yaml_text(text: str):
    """One YAML value from a short text (a flag's value), with the same number rules as files."""
    return load_yaml("<text>", text)
