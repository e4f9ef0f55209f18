"""Where rigs and banks come from, by name: the words ``--rig`` and ``--bank`` take.

Rigs: ``default`` (the built-in head), ``ict`` (ICT-FaceKit, the copy shipped in the package), ``ict:PATH``
(other ICT-FaceKit files), ``dir:PATH`` (a folder of meshes with one topology and an FP map), and an avatar
file: a path ending in ``.glb``, ``.gltf`` or ``.vrm`` (any case; :mod:`fapstream.importers.avatar`).

Banks: a bank file ``PATH.npz``, or a rig word optionally followed by ``@RECIPES``: ``default``
(the built-in head with the default key-expression recipes), ``default@rig`` (one entry per action
unit), ``ict`` / ``ict@rig`` / ``ict:PATH`` / ``ict:PATH@rig``, ``dir:PATH`` (its meshes as entries),
``dir:PATH@FILE.yaml``, or ``AVATAR.glb`` (one entry per morph target, as ``AVATAR.glb@rig``).
:class:`BankSpec` parses such a value once; built banks are cached on disk, keyed by their inputs.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from ..errors import BankError, ConfigError
from ..face.rig import Rig
from ..importers import AVATAR_SUFFIXES
from ..util.cache import cached, digest
from .bank import FORMAT_VERSION, Bank, build_bank
from .recipes import BUILTIN, RIG, load_recipes

BANK_CACHE_KIND = "bank"  # cache files are bank-KEY.npz (see fapstream.util.cache.cached)
BANK_FILE_SUFFIX = ".npz"
_RIG_EXPECTED = "expected default, ict, ict:PATH, dir:PATH or an avatar file (.glb, .gltf, .vrm)"
_BANK_EXPECTED = ("expected a .npz bank file, default, default@rig, ict[@rig], ict:PATH[@rig], "
                  "dir:PATH[@RECIPES.yaml] or an avatar file (.glb, .gltf, .vrm)[@rig]")


def _default_rig(path: str = "") -> Rig:
    """The built-in head (``path`` is unused: the word ``default`` has none)."""
    from ..head.build import default_rig

    return default_rig()


def _ict_rig(path: str) -> Rig:
    """ICT-FaceKit files at ``path``; the copy shipped in the package for the word ``ict`` (no path)."""
    from ..importers.ict import load_ict_rig, shipped_archive

    return load_ict_rig(path or shipped_archive())


def _dir_rig(path: str) -> Rig:
    """A folder of meshes with an FP map at ``path``."""
    from ..importers.meshdir import load_mesh_dir

    return load_mesh_dir(path)


def _avatar_rig(path: str) -> Rig:
    """A glTF or VRM avatar file at ``path``."""
    from ..importers.avatar import load_avatar_rig

    return load_avatar_rig(path)


# the kind of a rig word (the text before ':', or a word alone) -> its loader, given the text after ':' (for an
# avatar: the whole word, a path)
RIG_SOURCES: dict[str, Callable[[str], Rig]] = {"default": _default_rig, "ict": _ict_rig, "dir": _dir_rig,
                                                "avatar": _avatar_rig}
WORDS = ("default", "ict")  # rig words that stand alone: the faces shipped in the package
PATH_KINDS = ("avatar",)  # kinds written as a bare path (by its suffix), never as KIND:PATH


def is_avatar_path(word: str) -> bool:
    """Whether a rig word is an avatar file's path: it ends in .glb, .gltf or .vrm (any case) after a name."""
    return isinstance(word, str) and os.path.splitext(word)[1].lower() in AVATAR_SUFFIXES \
        and bool(os.path.basename(os.path.splitext(word)[0]))


def _split_rig(word: str) -> tuple[str, str] | None:
    """``(kind, path)`` of a rig word (``("default", "")``, ``("ict", "")``, ``("ict", PATH)``,
    ``("avatar", PATH)``, ...), or None if it is not one."""
    if word in WORDS:
        return word, ""
    kind, sep, path = word.partition(":")
    if sep and path and kind in RIG_SOURCES and kind != "default" and kind not in PATH_KINDS:
        return kind, path
    if is_avatar_path(word):
        return "avatar", word
    return None


def load_rig(spec: str) -> Rig:
    """A rig by its word: ``default``, ``ict``, ``ict:PATH``, ``dir:PATH`` or an avatar file's path."""
    split = _split_rig(spec) if isinstance(spec, str) else None
    if split is None:
        raise ConfigError(f"rig {spec!r}: {_RIG_EXPECTED}")
    kind, path = split
    return RIG_SOURCES[kind](path)


def default_recipes(rig: str) -> str:
    """The recipes a rig word gets when none are named: the rig's own shapes for ``dir:`` and avatar files (one entry
    per morph target), else ``default``."""
    return RIG if rig.startswith("dir:") or _split_rig(rig) == ("avatar", rig) else "default"


def _is_recipes_file(recipes: str | None) -> bool:
    """Whether a recipes value is a YAML path rather than a word (``rig`` or a built-in set)."""
    return recipes is not None and recipes != RIG and recipes not in BUILTIN


def _resolve(path: str, base: str) -> str:
    """``path`` with ~ expanded, made absolute relative to the folder ``base``."""
    path = os.path.expanduser(path)
    if os.path.isabs(path):
        return path
    return os.path.normpath(os.path.join(os.path.abspath(os.path.expanduser(base)), path))


@dataclass(frozen=True)
class BankSpec:
    """A parsed --bank value: a bank file, or a rig word with recipes."""

    kind: str  # "file" or "rig"
    path: str | None = None  # the bank file (kind "file")
    rig: str | None = None  # "default", "ict:PATH", "dir:PATH" or an avatar path (kind "rig")
    recipes: str | None = None  # "default", "rig" or a recipes YAML path (kind "rig"; None -> the rig's default)

    def __post_init__(self):
        """Check the fields and fill in the rig's default recipes."""
        if self.kind == "file":
            if not isinstance(self.path, str) or not self.path.endswith(BANK_FILE_SUFFIX) or self.rig or self.recipes:
                raise ConfigError(f"bank file {self.path!r}: expected a path ending in {BANK_FILE_SUFFIX} "
                                  "and no rig or recipes")
        elif self.kind == "rig":
            if self.path is not None or not isinstance(self.rig, str) or _split_rig(self.rig) is None:
                raise ConfigError(f"bank rig {self.rig!r}: {_RIG_EXPECTED}")
            if not self.recipes:
                object.__setattr__(self, "recipes", default_recipes(self.rig))  # frozen: set once, here
            elif not isinstance(self.recipes, str):
                raise ConfigError(f"bank recipes {self.recipes!r}: expected default, rig or a recipes YAML path")
        else:
            raise ConfigError(f"bank spec kind {self.kind!r}: expected 'file' or 'rig'")

    @classmethod
    def parse(cls, text: str | os.PathLike | "BankSpec") -> "BankSpec":
        """Parse a --bank value (see the module docstring); ConfigError names the value and what is expected."""
        if isinstance(text, BankSpec):
            return text
        if isinstance(text, os.PathLike):
            text = os.fspath(text)
        if not isinstance(text, str):
            raise ConfigError(f"bank {text!r}: {_BANK_EXPECTED}")
        if text.endswith(BANK_FILE_SUFFIX):
            return cls("file", path=text)
        if text.startswith("default@"):  # the word holds no '@', so a recipes path may
            rig, recipes = "default", text[len("default@"):]
        else:  # the last '@' splits, so a rig path may hold '@' when the recipes are written out
            rig, sep, recipes = text.rpartition("@")
            if not sep or (is_avatar_path(text) and _split_rig(rig) is None):  # an avatar path holding '@'
                rig, recipes = text, ""
        if _split_rig(rig) is None:
            raise ConfigError(f"bank {text!r}: {_BANK_EXPECTED}")
        return cls("rig", rig=rig, recipes=recipes or None)

    def resolved(self, base: str) -> "BankSpec":
        """Paths (bank file, ict:/dir: rig, avatar file, recipes YAML) made absolute relative to the folder ``base``,
        ~ expanded."""
        if self.kind == "file":
            return BankSpec("file", path=_resolve(self.path, base))
        kind, path = _split_rig(self.rig)
        rig = self.rig if not path else _resolve(path, base) if kind in PATH_KINDS else f"{kind}:{_resolve(path, base)}"
        recipes = _resolve(self.recipes, base) if _is_recipes_file(self.recipes) else self.recipes
        return BankSpec("rig", rig=rig, recipes=recipes)

    def files(self) -> list[str]:
        """The files whose content decides the bank (for --resume): the bank file, or the recipes YAML if any."""
        if self.kind == "file":
            return [self.path]
        return [self.recipes] if _is_recipes_file(self.recipes) else []

    def load(self) -> Bank:
        """The bank (built banks are cached): :func:`load_bank` of this spec."""
        return load_bank(self)

    def __str__(self) -> str:
        """The canonical text: ``parse(str(spec)) == spec``; default recipes are left out where that is safe."""
        if self.kind == "file":
            return self.path
        if self.recipes == default_recipes(self.rig) and "@" not in self.rig:
            return self.rig
        return f"{self.rig}@{self.recipes}"


def load_bank(spec: str | os.PathLike | BankSpec) -> Bank:
    """A bank by file path or rig word (see the module docstring); built banks are cached."""
    spec = BankSpec.parse(spec)
    if spec.kind == "file":
        if not os.path.isfile(spec.path):
            raise BankError(f"{spec.path}: no such bank file")
        return Bank.load(spec.path)
    return _built_bank(spec.rig, spec.recipes)


@lru_cache(maxsize=4)
def _built_bank(rig_spec: str, recipes: str) -> Bank:
    """The bank of a rig word and recipes, from the disk cache (keyed by their content) or built."""
    rec = RIG if recipes == RIG else load_recipes(recipes)
    rig = load_rig(rig_spec)
    bank = cached(BANK_CACHE_KIND, bank_cache_key(rig, rec), lambda: build_bank(rig, rec),
                  lambda bank, tmp: bank.save(tmp), Bank.load)
    # the key leaves out where the rig and the recipes were read from (the same files elsewhere make the same bank;
    # a prebuilt bank was made in another checkout), so a cached bank may name another copy: it says where this
    # one was read from
    if isinstance(bank.meta, dict):
        rig_meta = bank.meta.get("rig_meta")
        if isinstance(rig_meta, dict):
            rig_meta.update({k: rig.meta[k] for k in PROVENANCE_KEYS if k in rig.meta})
        if rec != RIG and "recipes" in bank.meta:
            bank.meta["recipes"] = rec.source
    return bank


PROVENANCE_KEYS = ("source", "sources")  # rig metadata saying where it was read from


def bank_cache_key(rig: Rig, recipes) -> str:
    """The cache key of the bank :func:`~fapstream.bank.bank.build_bank` makes of ``rig`` with ``recipes`` (loaded
    recipes, or ``RIG``): the rig's content, the recipe file's bytes, the bank format and code."""
    recipe_key = RIG if recipes == RIG else open(recipes.source, "rb").read()
    return digest(FORMAT_VERSION, rig_fingerprint(rig), recipe_key, _code_version())


def rig_fingerprint(rig: Rig) -> str:
    """A content hash of a rig (geometry, targets, FP map, parts, metadata): the cache key of banks built from it.
    A bank keeps the rig's metadata (its contact rules, say), so that is part of the key, except where the rig
    was read from: the same files elsewhere make the same bank."""
    meta = {k: v for k, v in rig.meta.items() if k not in PROVENANCE_KEYS}
    parts = [rig.name, rig.neutral.tobytes(), rig.faces.tobytes(), rig.face_part.tobytes(), repr(rig.part_names),
             repr(sorted(rig.fp.items())), json.dumps(meta, sort_keys=True, default=str)]
    for k in sorted(rig.targets):
        parts += [k, rig.targets[k].tobytes()]
    for side in sorted(rig.eye_vertices):
        parts += [side, rig.eye_vertices[side].tobytes(), rig.eye_centres[side].tobytes()]
    parts += [repr(None if rig.pivot is None else rig.pivot.tolist()), repr(rig.rig_bank),
              b"" if rig.skin_vertices is None else rig.skin_vertices.tobytes(),
              b"" if rig.head_follow is None else np.asarray(rig.head_follow, np.float64).tobytes()]
    return digest(*parts)


def _code_version() -> str:
    from .. import __version__
    from . import bank, layouts, recipes, regions

    return digest(__version__, *(open(m.__file__, "rb").read() for m in (bank, layouts, recipes, regions)))
