"""Bank recipes: key expressions written as weights over action units, so one recipe set builds a
bank from any rig that provides those units (see ``fapstream/data/recipes/default.yaml``)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from importlib import resources
from typing import Mapping

from ..errors import BankError, ConfigError
from ..face.aus import split_name
from ..mpeg4.faps import EXPRESSIONS, VISEMES
from ..util.yamlio import line_of, load_yaml

log = logging.getLogger(__name__)

BUILTIN = ("default",)  # recipe sets shipped as package data
RIG = "rig"  # the recipe word for "one bank entry per shape target of the rig"


@dataclass
class Recipes:
    """A recipe set: expression label -> {shape name: weight}, plus the FAP 1/2 selections."""

    name: str
    expressions: dict[str, dict[str, float]]
    fap2: dict[int, str] = field(default_factory=dict)  # expression_select 1..6 -> label
    fap1: dict[int, str] = field(default_factory=dict)  # viseme_select 1..14 -> label
    source: str = ""


def builtin_path(name: str) -> str:
    """Path of a recipe set shipped with fapstream."""
    return str(resources.files("fapstream") / "data" / "recipes" / f"{name}.yaml")


def load_recipes(spec: str | os.PathLike = "default") -> Recipes:
    """Load a recipe set by built-in name (``default``) or YAML path; errors name the file and line."""
    spec = os.fspath(spec)
    path = builtin_path(spec) if spec in BUILTIN else spec
    if not os.path.isfile(path):
        raise ConfigError(f"recipes {spec!r}: no such file (built-in sets: {', '.join(BUILTIN)}, or '{RIG}')")
    doc = load_yaml(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("expressions"), dict):
        raise ConfigError(f"{path}:{line_of(doc, 'expressions') or 1}: expected a mapping with an "
                          "'expressions:' section of label: {{AU: weight, ...}}")
    unknown = set(doc) - {"version", "name", "expressions", "fap1", "fap2"}
    if unknown:
        k = sorted(unknown)[0]
        raise ConfigError(f"{path}:{line_of(doc, k)}: unknown key {k!r} "
                          "(expected version, name, expressions, fap1, fap2)")
    exprs: dict[str, dict[str, float]] = {}
    section = doc["expressions"]
    for label, weights in section.items():
        where = f"{path}:{line_of(section, label)}: expressions.{label}"
        if not isinstance(weights, dict) or not weights:
            raise ConfigError(f"{where}: expected a non-empty mapping of action unit -> weight")
        clean = {}
        for au, w in weights.items():
            if isinstance(w, bool) or not isinstance(w, (int, float)):
                raise ConfigError(f"{where}.{au}: expected a number, got {w!r}")
            clean[str(au)] = float(w)
        exprs[str(label)] = clean
    selects = {}
    for key, names, top in (("fap2", EXPRESSIONS, 6), ("fap1", VISEMES, 14)):
        sec = doc.get(key) or {}
        if not isinstance(sec, dict):
            raise ConfigError(f"{path}:{line_of(doc, key)}: {key}: expected a mapping of number -> label")
        out = {}
        for num, label in sec.items():
            where = f"{path}:{line_of(sec, num)}: {key}.{num}"
            if not isinstance(num, int) or not 1 <= num <= top:
                raise ConfigError(f"{where}: expected a number 1..{top} ({', '.join(names[1:])})")
            if label not in exprs:
                raise ConfigError(f"{where}: {label!r} is not one of the expressions above")
            out[num] = label
        selects[key] = out
    return Recipes(str(doc.get("name", os.path.basename(path))), exprs, selects["fap2"], selects["fap1"], path)


def resolve(weights: Mapping[str, float], targets: Mapping[str, object]) -> tuple[dict[str, float], list[str]]:
    """Map recipe weights onto a rig's target names; returns (weights per target, names the rig lacks).

    ``AU12`` means ``AU12_L + AU12_R`` on a rig with sides; ``AU12_L`` needs the sided target.
    """
    out: dict[str, float] = {}
    missing = []
    for name, w in weights.items():
        base, side = split_name(name)
        if name in targets:
            hits = [name]
        elif side is None and f"{base}_L" in targets and f"{base}_R" in targets:
            hits = [f"{base}_L", f"{base}_R"]
        else:
            missing.append(name)
            continue
        for h in hits:
            out[h] = out.get(h, 0.0) + w
    return out, missing


def check_resolvable(recipes: Recipes, targets: Mapping[str, object], rig_name: str) -> dict[str, dict[str, float]]:
    """Resolve every expression on a rig: missing units are skipped with a warning, and so are
    expressions left with no unit at all; fails only if nothing is left."""
    resolved = {}
    lacking: dict[str, list[str]] = {}
    dropped = []
    for label, weights in recipes.expressions.items():
        r, missing = resolve(weights, targets)
        for m in missing:
            lacking.setdefault(m, []).append(label)
        if r:
            resolved[label] = r
        else:
            dropped.append(label)
    for m, labels in sorted(lacking.items()):
        log.warning("rig %s has no %s; skipped in %s", rig_name, m, ", ".join(labels))
    if dropped:
        log.warning("rig %s lacks every unit of %s; those expressions are left out", rig_name, ", ".join(dropped))
    if not resolved:
        raise BankError(f"{recipes.source}: rig {rig_name!r} provides none of the units these recipes use")
    return resolved
