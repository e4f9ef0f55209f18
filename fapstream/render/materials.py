"""Materials per face part: opaque, plausible colours for skin, lips, eyes, mouth and hair.

Colours are given in sRGB (what a colour picker shows); pyrender's shader lights in linear space and
gamma-encodes its output, so they are linearised before use.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields, replace
from typing import Mapping

from ..errors import ConfigError

log = logging.getLogger("fapstream.render")


@dataclass(frozen=True)
class Material:
    """An opaque surface: sRGB colour (floats 0..1), roughness 0..1, metallic 0..1, and whether it is drawn."""

    color: tuple[float, float, float]
    roughness: float = 0.6
    metallic: float = 0.0
    visible: bool = True

    def check(self, name: str = "?") -> "Material":
        """Validate; raise :class:`ConfigError` naming the part."""
        if len(self.color) != 3 or not all(0.0 <= float(c) <= 1.0 for c in self.color):
            raise ConfigError(f"render.materials.{name}.color: {self.color!r} must be three floats in 0..1")
        for f in ("roughness", "metallic"):
            v = float(getattr(self, f))
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"render.materials.{name}.{f}: {v} must be in 0..1")
        return self

    def linear_rgba(self) -> tuple[float, float, float, float]:
        """Base colour as linear RGBA for the shader."""
        return tuple(srgb_to_linear(c) for c in self.color) + (1.0,)


def srgb_to_linear(c: float) -> float:
    """Linear value of an sRGB-encoded channel (0..1)."""
    c = float(c)
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


DEFAULT_MATERIALS: dict[str, Material] = {
    "skin": Material((0.84, 0.66, 0.57), roughness=0.62),
    "lips": Material((0.74, 0.42, 0.42), roughness=0.45),
    "brows": Material((0.30, 0.22, 0.16), roughness=0.85),
    "sclera": Material((0.93, 0.91, 0.88), roughness=0.30),
    "iris": Material((0.40, 0.28, 0.17), roughness=0.35),
    "pupil": Material((0.03, 0.03, 0.03), roughness=0.25),
    # an opaque cornea would cover the iris; a transparency pass is not worth its cost for a glint
    "cornea": Material((0.95, 0.95, 0.95), roughness=0.05, visible=False),
    "teeth": Material((0.92, 0.89, 0.80), roughness=0.35),
    "gums": Material((0.86, 0.55, 0.56), roughness=0.50),
    "tongue": Material((0.72, 0.36, 0.40), roughness=0.45),
    "mouth": Material((0.16, 0.04, 0.05), roughness=0.90),  # mouth interior: dark, so the cavity reads as depth
    "lashes": Material((0.08, 0.06, 0.05), roughness=0.80),
    "hair": Material((0.24, 0.16, 0.10), roughness=0.70),
}


def _coerce(name: str, value) -> Material:
    if isinstance(value, Material):
        return value.check(name)
    if isinstance(value, Mapping):
        known = {f.name for f in fields(Material)}
        unknown = set(value) - known
        if unknown:
            raise ConfigError(f"render.materials.{name}: unknown field(s) {', '.join(sorted(unknown))}; "
                              f"known: {', '.join(sorted(known))}")
        base = DEFAULT_MATERIALS.get(name, DEFAULT_MATERIALS["skin"])
        v = dict(value)
        if "color" in v:
            v["color"] = tuple(float(c) for c in v["color"])
        return replace(base, **v).check(name)
    raise ConfigError(f"render.materials.{name}: expected a Material or a mapping, got {type(value).__name__}")


def material_for(name: str, overrides: Mapping | None = None) -> Material:
    """The material a part name renders with: an override, else the default, else skin (unknown names)."""
    if overrides and name in overrides:
        return _coerce(name, overrides[name])
    if name in DEFAULT_MATERIALS:
        return DEFAULT_MATERIALS[name]
    log.debug("part %r has no material of its own; rendering it as skin", name)
    if overrides and "skin" in overrides:
        return _coerce("skin", overrides["skin"])
    return DEFAULT_MATERIALS["skin"]
