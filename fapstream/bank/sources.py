"""Where rigs and banks come from, by name: the words ``--rig`` and ``--bank`` take.

Rigs: ``default`` (the built-in head), ``ict:PATH`` (ICT-FaceKit files), ``dir:PATH`` (a folder of
meshes with one topology and an FP map).

Banks: a bank file ``PATH.npz``, or a rig word optionally followed by ``@RECIPES``: ``default``
(the built-in head with the default key-expression recipes), ``default@rig`` (one entry per action
unit), ``ict:PATH`` / ``ict:PATH@rig``, ``dir:PATH`` (its meshes as entries) or ``dir:PATH@FILE.yaml``.
Built banks are cached on disk, keyed by their inputs.
"""

from __future__ import annotations

import logging
import os
from functools import lru_cache

from ..util.cache import cache_dir, digest
from ..errors import BankError, ConfigError, FapstreamError
from .bank import FORMAT_VERSION, Bank, build_bank
from .recipes import RIG, load_recipes
from ..face.rig import Rig

log = logging.getLogger(__name__)


def load_rig(spec: str) -> Rig:
    """A rig by its word: ``default``, ``ict:PATH`` or ``dir:PATH``."""
    kind, _, path = spec.partition(":")
    if spec == "default":
        from ..head.build import default_rig

        return default_rig()
    if kind == "ict" and path:
        from ..importers.ict import load_ict_rig

        return load_ict_rig(path)
    if kind == "dir" and path:
        from ..importers.meshdir import load_mesh_dir

        return load_mesh_dir(path)
    raise ConfigError(f"rig {spec!r}: expected default, ict:PATH or dir:PATH")


def _split_bank_spec(spec: str) -> tuple[str, str]:
    rig, sep, recipes = spec.rpartition("@")
    if not sep:
        rig, recipes = spec, ""
    if not recipes:
        recipes = RIG if rig.startswith("dir:") else "default"
    return rig, recipes


def load_bank(spec: str | os.PathLike) -> Bank:
    """A bank by file path or rig word (see the module docstring); built banks are cached."""
    spec = os.fspath(spec)
    if spec.endswith(".npz"):
        if not os.path.isfile(spec):
            raise BankError(f"{spec}: no such bank file")
        return Bank.load(spec)
    rig_spec, recipes = _split_bank_spec(spec)
    if not (rig_spec == "default" or rig_spec.partition(":")[0] in ("ict", "dir")):
        raise ConfigError(f"bank {spec!r}: expected a .npz bank file, default, default@rig, ict:PATH[@rig] "
                          "or dir:PATH[@RECIPES.yaml]")
    return _built_bank(rig_spec, recipes)


@lru_cache(maxsize=4)
def _built_bank(rig_spec: str, recipes: str) -> Bank:
    rec = None if recipes == RIG else load_recipes(recipes)
    rig = load_rig(rig_spec)
    recipe_key = RIG if rec is None else open(rec.source, "rb").read()
    key = digest(FORMAT_VERSION, rig_fingerprint(rig), recipe_key, _code_version())
    path = cache_dir() / f"bank-{key}.npz"
    if path.is_file():
        try:
            return Bank.load(path)
        except BankError as e:
            log.info("rebuilding cached bank %s (%s)", path, e)
    bank = build_bank(rig, RIG if rec is None else rec)
    try:
        bank.save(path)
    except (OSError, FapstreamError) as e:  # a read-only cache is not fatal
        log.info("could not cache bank at %s: %s", path, e)
    return bank


def rig_fingerprint(rig: Rig) -> str:
    """A content hash of a rig (geometry, targets, FP map, parts): the cache key of banks built from it."""
    parts = [rig.name, rig.neutral.tobytes(), rig.faces.tobytes(), rig.face_part.tobytes(), repr(rig.part_names),
             repr(sorted(rig.fp.items()))]
    for k in sorted(rig.targets):
        parts += [k, rig.targets[k].tobytes()]
    for side in sorted(rig.eye_vertices):
        parts += [side, rig.eye_vertices[side].tobytes(), rig.eye_centres[side].tobytes()]
    parts += [repr(None if rig.pivot is None else rig.pivot.tolist()), repr(rig.rig_bank),
              b"" if rig.skin_vertices is None else rig.skin_vertices.tobytes()]
    return digest(*parts)


def _code_version() -> str:
    from .. import __version__
    from . import bank, recipes, regions

    return digest(__version__, *(open(m.__file__, "rb").read() for m in (bank, recipes, regions)))
