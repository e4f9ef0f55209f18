"""YAML loading that remembers where each value came from, so errors can name the file and line."""

from __future__ import annotations

import os
import re

import yaml

from ..errors import ConfigError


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


class _Loader(yaml.SafeLoader):
    pass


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
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", knode.start_mark)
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
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _sequence)


def load_yaml(path: str | os.PathLike, text: str | None = None):
    """Parse a YAML file (or ``text`` named ``path``) into LineDict/LineList values; errors name file and line."""
    path = os.fspath(path)
    if text is None:
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except OSError as e:
            raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else path
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{where}: invalid YAML ({problem})") from None


def line_of(container, key) -> int | None:
    """Line of ``key`` in a LineDict/LineList, or None for plain containers."""
    f = getattr(container, "line_of", None)
    return f(key) if f else None


def load_yaml_text(text: str):
    """One YAML value from a short text (a flag's value), with the same number rules as files."""
    return load_yaml("<text>", text)
