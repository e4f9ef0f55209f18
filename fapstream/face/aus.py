"""The action-unit vocabulary shared by rigs and bank recipes (FACS numbering).

A rig's shape targets are named with these ids. Sided units carry ``_L`` (the face's own left, +x)
or ``_R``; a recipe may name a sided unit without a side (``AU12``) to mean both sides.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ActionUnit:
    """One FACS action unit."""

    id: str  # "AU12"
    name: str
    sided: bool  # the rig provides _L and _R variants


_TABLE = """
AU1  S inner brow raiser
AU2  S outer brow raiser
AU4  S brow lowerer
AU5  S upper lid raiser
AU6  S cheek raiser
AU7  S lid tightener
AU9  S nose wrinkler
AU10 S upper lip raiser
AU12 S lip corner puller
AU13 S sharp lip puller (cheek puffer)
AU14 S dimpler
AU15 S lip corner depressor
AU16 S lower lip depressor
AU17 M chin raiser
AU18 M lip pucker
AU20 S lip stretcher
AU22 M lip funneler
AU23 M lip tightener
AU24 M lip pressor
AU25 M lips part
AU26 M jaw drop
AU27 M mouth stretch
AU28 M lip suck
AU29 M jaw thrust
AU30 S jaw sideways (toward the side named)
AU34 S cheek puff
AU43 S eyes closed
"""


def _parse() -> dict[str, ActionUnit]:
    out = {}
    for line in _TABLE.strip().splitlines():
        au, kind, name = line.split(None, 2)
        out[au] = ActionUnit(au, name, kind == "S")
    return out


ACTION_UNITS: dict[str, ActionUnit] = _parse()
SIDES = ("L", "R")


def target_names() -> list[str]:
    """Every shape-target name a rig may provide: sided units as _L/_R, the others plain."""
    names = []
    for au in ACTION_UNITS.values():
        names += [f"{au.id}_{s}" for s in SIDES] if au.sided else [au.id]
    return names


def split_name(name: str) -> tuple[str, str | None]:
    """``"AU12_L"`` -> ``("AU12", "L")``; ``"AU26"`` -> ``("AU26", None)``."""
    if name[-2:] in ("_L", "_R"):
        return name[:-2], name[-1]
    return name, None
