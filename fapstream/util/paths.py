"""No output may be an input or another output: one check every command runs before any work.

A command names its files by role (``{"stream": "in.fap", "audio": "a.wav"}`` as inputs, ``{"output":
"clip.gltf", "output buffer": "clip.bin", "manifest": "clip.gltf.json"}`` as outputs, side files included).
:func:`check_distinct` resolves each to its real path (symlinks and ``..`` resolved; a file that exists is
compared by device and inode, so hard links and case-insensitive names are the same file too) and fails with
one line naming both roles when two of them are the same file, so an output never overwrites what the run
reads or what it writes elsewhere. A numbered set of files (a PNG sequence, an OBJ export: :class:`Numbered`)
is compared name by name without listing the numbers: an input clashes with it when it lies in the pattern's
folder under a name the pattern writes (or, for a set that replaces its whole set, a name it removes).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Mapping, Union

from ..errors import ConfigError

FIELD = re.compile(r"%0?(\d*)d")  # the one number field of a frame pattern (f_%04d.png)


def real_path(path: str | os.PathLike) -> str:
    """The absolute path with symlinks resolved (a path that does not exist yet: its existing parent resolved)."""
    return os.path.normcase(os.path.realpath(os.fspath(path)))


@dataclass(frozen=True)
class Numbered:
    """The files a printf pattern names (``frames/f_%04d.png``): numbers 0..count-1, or, with count None, every
    name the pattern matches in its folder (what a writer that replaces its whole set writes or removes)."""

    pattern: str
    count: int | None = None

    def __post_init__(self):
        """Keep the pattern as a path string; it must hold one number field in its file name."""
        object.__setattr__(self, "pattern", os.fspath(self.pattern))
        if FIELD.search(os.path.basename(self.pattern)) is None:
            raise ConfigError(f"{self.pattern}: expected a file name pattern with one %d or %0Nd field")

    @property
    def folder(self) -> str:
        """The pattern's folder, as :func:`real_path` gives it."""
        return real_path(os.path.dirname(os.path.abspath(self.pattern)))

    def matches(self, name: str) -> bool:
        """Whether the file name ``name`` (no folder) is one of the set."""
        base = os.path.basename(self.pattern)
        m = FIELD.search(base)
        found = re.fullmatch(re.escape(os.path.normcase(base[: m.start()])) + r"(\d+)" +
                             re.escape(os.path.normcase(base[m.end():])), os.path.normcase(name))
        if found is None:
            return False
        if self.count is None:
            return True
        number = int(found.group(1))
        return number < self.count and os.path.normcase(base % number) == os.path.normcase(name)

    def existing(self) -> list[str]:
        """The files of the set that exist now (paths in the pattern's folder)."""
        folder = os.path.dirname(os.path.abspath(self.pattern))
        try:
            names = os.listdir(folder)
        except OSError:  # no folder yet: nothing of the set exists
            return []
        return [os.path.join(folder, n) for n in names if self.matches(n)]


PathMap = Mapping[str, Union[str, "os.PathLike", Numbered, None]]


def _key(path: str) -> tuple:
    """What identifies the file at ``path``: (device, inode) when it exists, else its real path."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):  # not there yet (or a name the OS refuses): only the name can clash
        return ("name", real_path(path))
    return ("file", st.st_dev, st.st_ino)


def _entries(files: PathMap) -> list[tuple[str, str | Numbered]]:
    return [(role, p if isinstance(p, Numbered) else os.fspath(p)) for role, p in files.items()
            if p is not None and p != ""]


def check_distinct(inputs: PathMap, outputs: PathMap) -> None:
    """ConfigError when an output is the same file as an input or as another output (None entries are skipped).

    ``inputs`` and ``outputs`` map a role (how the message names the file: ``"stream"``, ``"export_meshes"``) to a
    path, or (outputs) to a :class:`Numbered` set of files. Linear in the number of files named."""
    ins = _entries(inputs)
    outs = _entries(outputs)
    seen: dict[tuple, tuple[str, str, bool]] = {}  # file key -> (role, path, is an input)
    plain: list[tuple[str, str, bool]] = []  # (role, path, is an input): what a numbered set is compared with
    for role, path in ins:
        if isinstance(path, Numbered):
            raise ConfigError(f"{role} {path.pattern}: an input is one file, not a numbered set")
        key = _key(path)
        seen.setdefault(key, (role, path, True))
        plain.append((role, path, True))
    sets: list[tuple[str, Numbered]] = []
    for role, path in outs:
        if isinstance(path, Numbered):
            sets.append((role, path))
            continue
        key = _key(path)
        if key in seen:
            _clash(role, path, *seen[key])
        seen[key] = (role, path, False)
        plain.append((role, path, False))
    for i, (role, files) in enumerate(sets):
        folder = files.folder
        for other, path, is_input in plain:  # names the set writes, existing or not
            real = real_path(path)
            if os.path.dirname(real) == folder and files.matches(os.path.basename(real)):
                _clash(role, f"{files.pattern} (frame {os.path.basename(path)})", other, path, is_input)
        for entry in files.existing():  # existing names linked to an input or an output elsewhere
            found = seen.get(_key(entry))
            if found is not None:
                _clash(role, f"{files.pattern} (frame {os.path.basename(entry)})", *found)
        for other, earlier in sets[:i]:
            if earlier.folder == folder and os.path.normcase(os.path.basename(earlier.pattern)) == \
                    os.path.normcase(os.path.basename(files.pattern)):
                _clash(role, files.pattern, other, earlier.pattern, False)


def _clash(role: str, path: str, other: str, src: str, is_input: bool) -> None:
    if is_input:
        raise ConfigError(f"{role} {path}: is the {other} file this run reads ({src}); expected a different path, "
                          f"so the {other} file is not overwritten")
    raise ConfigError(f"{role} {path}: is also the {other} ({src}); expected a different path for each output")
