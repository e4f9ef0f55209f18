"""Materials per face part: opaque, plausible colours for skin, lips, eyes, mouth and hair.

Colours are given in sRGB (what a colour picker shows); the shaders light in linear space and gamma-encode
their output, so they are linearised before use. Every shading uses ``color`` and ``roughness``, the fast
and pbr ones ``metallic`` too; the skin shading (``shaders/skin.frag``, the default) treats every part as a
dielectric and uses the look fields, which the renderer sends as one uniform set per part (``look.wrap``,
``look.specular``, ``look.ao``, ``look.glint``):

- ``subsurface`` 0..1 and ``scatter`` (three shares 0..1): how far light wraps past the terminator, per
  colour channel ``subsurface * scatter``; red wrapping furthest gives skin its warm shadow edge;
- ``specular`` 0..8: scale of the specular lobe (1 = a plain dielectric; below on skin, above on the eyes,
  whose small curved surfaces need a strong, slightly wide lobe to show a catchlight at video sizes);
- ``ao`` 0..1: how much the baked ambient occlusion (:mod:`.ao`) darkens the part; ``ao_group``: the parts
  that shadow each other in the bake (the mouth's inside is its own group, see :mod:`.ao`);
- ``glint``: a part that is not drawn as a surface (``visible`` false) but whose highlights the skin shading
  draws over what lies behind it, after every other part: the cornea, whose catchlight sits over the iris.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields, replace
from typing import Mapping

from ..errors import ConfigError

log = logging.getLogger("fapstream.render")


SKIN_SCATTER = (1.0, 0.55, 0.4)  # red scatters furthest under the skin


@dataclass(frozen=True)
class Material:
    """An opaque surface: sRGB colour (floats 0..1), roughness 0..1, metallic 0..1, whether it is drawn, and the
    skin shading's look fields (see the module's docstring)."""

    color: tuple[float, float, float]
    roughness: float = 0.6
    metallic: float = 0.0
    visible: bool = True
    subsurface: float = 0.0
    scatter: tuple[float, float, float] = SKIN_SCATTER
    specular: float = 1.0
    ao: float = 1.0
    ao_group: str = "outer"
    glint: bool = False

    def check(self, name: str = "?") -> "Material":
        """Validate; raise :class:`ConfigError` naming the part."""
        for f in ("color", "scatter"):
            v = getattr(self, f)
            if len(v) != 3 or not all(0.0 <= float(c) <= 1.0 for c in v):
                raise ConfigError(f"render.materials.{name}.{f}: {v!r} must be three floats in 0..1")
        for f, hi in (("roughness", 1.0), ("metallic", 1.0), ("subsurface", 1.0), ("ao", 1.0), ("specular", 8.0)):
            v = float(getattr(self, f))
            if not 0.0 <= v <= hi:
                raise ConfigError(f"render.materials.{name}.{f}: {v} must be in 0..{hi:g}")
        if not isinstance(self.ao_group, str) or not self.ao_group:
            raise ConfigError(f"render.materials.{name}.ao_group: {self.ao_group!r} must be a non-empty name")
        return self

    def linear_rgba(self) -> tuple[float, float, float, float]:
        """Base colour as linear RGBA for the shader."""
        return tuple(srgb_to_linear(c) for c in self.color) + (1.0,)

    def wrap(self) -> tuple[float, float, float]:
        """Per-channel diffuse wrap of the skin shading: ``subsurface * scatter``."""
        return tuple(float(self.subsurface) * float(c) for c in self.scatter)


def srgb_to_linear(c: float) -> float:
    """Linear value of an sRGB-encoded channel (0..1)."""
    c = float(c)
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


DEFAULT_MATERIALS: dict[str, Material] = {
    "skin": Material((0.84, 0.66, 0.57), roughness=0.55, subsurface=0.25, specular=0.8),
    "lips": Material((0.74, 0.42, 0.42), roughness=0.45, subsurface=0.35, specular=0.5),
    "brows": Material((0.30, 0.22, 0.16), roughness=0.85, subsurface=0.2, specular=0.3),
    "sclera": Material((0.93, 0.91, 0.88), roughness=0.42, subsurface=0.3, scatter=(1.0, 0.75, 0.7), specular=1.0),
    "iris": Material((0.40, 0.28, 0.17), roughness=0.36, specular=3.0),
    "pupil": Material((0.03, 0.03, 0.03), roughness=0.36, specular=1.0),
    # an opaque cornea would cover the iris: the skin shading draws only its catchlight
    "cornea": Material((0.95, 0.95, 0.95), roughness=0.36, visible=False, specular=4.0, glint=True),
    "teeth": Material((0.92, 0.89, 0.80), roughness=0.35, subsurface=0.3, scatter=(1.0, 0.9, 0.75), specular=0.8,
                      ao_group="inner"),
    "gums": Material((0.86, 0.55, 0.56), roughness=0.50, subsurface=0.4, specular=0.6, ao_group="inner"),
    "tongue": Material((0.72, 0.36, 0.40), roughness=0.45, subsurface=0.4, specular=0.6, ao_group="inner"),
    # mouth interior: dark, so the cavity reads as depth; a bag around the others, it shadows only itself
    "mouth": Material((0.16, 0.04, 0.05), roughness=0.90, subsurface=0.3, specular=0.3, ao_group="cavity"),
    "lashes": Material((0.08, 0.06, 0.05), roughness=0.80, specular=0.2),
    "hair": Material((0.24, 0.16, 0.10), roughness=0.70, subsurface=0.2, specular=0.6),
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
        for f in ("color", "scatter"):
            if f in v:
                v[f] = tuple(float(c) for c in v[f])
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
