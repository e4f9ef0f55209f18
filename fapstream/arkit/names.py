"""The one name table of ARKit-52: the canonical names, every spelling that names them, and how ICT-FaceKit's split
shapes combine.

- Canonical names are Apple's spelling (``eyeBlinkLeft``), in the column order of Live Link Face's CSV (not
  alphabetical: the eyes, the jaw, the mouth, the brows, the cheeks, the nose, the tongue).
- Spellings (compared case-insensitively): Apple's; Live Link Face's capitalised (``EyeBlinkLeft``); VRM "Perfect
  Sync" clip names (Apple's, often capitalised); MediaPipe's (Apple's, plus ``_neutral``, which is no ARKit shape:
  :func:`canonical` gives None and :func:`is_skipped` says to skip it quietly); ICT-FaceKit's (``eyeBlink_L`` /
  ``eyeBlink_R`` for the sided shapes, while ``jawLeft``, ``jawRight``, ``mouthLeft``, ``mouthRight`` keep their
  names: they say a direction, not a side).
- ICT-FaceKit splits two shapes by side: ``browInnerUp_L`` / ``browInnerUp_R`` and ``cheekPuff_L`` /
  ``cheekPuff_R``. The rule, both ways: reading into canonical names, one shape is the **mean of the sides given**
  (:func:`join_sides`); writing out, **each side is set to the shape's value** (:func:`split_sides`). A side and its
  whole shape in one set of names name the same shape twice (an error, as any other duplicate).
- Live Link Face's head and eye angle columns (radians): :data:`HEAD_ANGLES`, :data:`EYE_ANGLES`.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple, Sequence

import numpy as np

ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
    "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight", "jawForward", "jawRight", "jawLeft", "jawOpen", "mouthClose", "mouthFunnel",
    "mouthPucker", "mouthRight", "mouthLeft", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
    "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft",
    "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft",
    "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
)
N_ARKIT = len(ARKIT_NAMES)
INDEX: dict[str, int] = {n: i for i, n in enumerate(ARKIT_NAMES)}

# Live Link Face's angle columns, after the 52 shapes: the head's, then each eye's (radians)
HEAD_ANGLES: tuple[str, ...] = ("HeadYaw", "HeadPitch", "HeadRoll")
EYE_ANGLES: tuple[str, ...] = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                               "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
ANGLES: tuple[str, ...] = HEAD_ANGLES + EYE_ANGLES

# the shapes ICT-FaceKit splits by side, and their sides' names
SPLIT: dict[str, tuple[str, str]] = {"browInnerUp": ("browInnerUp_L", "browInnerUp_R"),
                                     "cheekPuff": ("cheekPuff_L", "cheekPuff_R")}
# names ending in Left/Right that say a direction, not a side: ICT-FaceKit keeps them as they are
DIRECTIONS = frozenset({"jawLeft", "jawRight", "mouthLeft", "mouthRight"})
# names in ARKit-style sets that are no ARKit shape and are skipped without a warning (MediaPipe's rest weight)
SKIPPED = frozenset({"_neutral"})


def livelink_name(name: str) -> str:
    """Live Link Face's spelling of a canonical name: its first letter capitalised (``EyeBlinkLeft``)."""
    return name[:1].upper() + name[1:]


def ict_names(name: str) -> tuple[str, ...]:
    """ICT-FaceKit's spelling of a canonical name: ``eyeBlink_L`` for sided shapes, both sides for a split shape,
    the name itself for the others."""
    if name in SPLIT:
        return SPLIT[name]
    for side, tag in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side) and name not in DIRECTIONS:
            return (name[: -len(side)] + tag,)
    return (name,)


def _spellings() -> tuple[dict[str, str], dict[str, str]]:
    table, sides = {}, {}
    for name in ARKIT_NAMES:
        table[name.lower()] = name
        for ict in ict_names(name):
            table[ict.lower()] = name
            if name in SPLIT:
                sides[ict.lower()] = ict
    return table, sides


_TABLE, _SIDES = _spellings()


def canonical(name: str) -> str | None:
    """The canonical ARKit name ``name`` spells (any case; a side of a split shape gives the whole shape), or None
    for a name that is no ARKit shape (``_neutral``, an unknown name)."""
    return _TABLE.get(name.lower()) if isinstance(name, str) else None


def is_skipped(name: str) -> bool:
    """True for names that are no ARKit shape and are left out without a warning (MediaPipe's ``_neutral``)."""
    return isinstance(name, str) and name.lower() in SKIPPED


def split_side(name: str) -> str | None:
    """ICT-FaceKit's side name (``browInnerUp_L``) when ``name`` spells one side of a split shape, else None."""
    return _SIDES.get(name.lower()) if isinstance(name, str) else None


class Columns(NamedTuple):
    """Where each canonical shape is in a list of names: ``sources[i]`` are the positions naming ARKIT_NAMES[i]
    (empty: missing; two: both sides of a split shape), ``unknown`` the names that are no ARKit shape (skipped ones
    left out), ``missing`` the canonical names nothing names."""

    sources: tuple[tuple[int, ...], ...]
    unknown: tuple[str, ...]
    missing: tuple[str, ...]


def resolve(names: Sequence[str]) -> Columns:
    """The canonical shape of each name. ValueError names two names that name one shape (two spellings of one
    shape, or a split shape's side beside the whole shape)."""
    found: dict[int, list[tuple[int, str | None]]] = {}
    unknown = []
    for pos, name in enumerate(names):
        shape = canonical(name)
        if shape is None:
            if not is_skipped(name):
                unknown.append(name)
            continue
        side = split_side(name)
        for other_pos, other_side in found.get(INDEX[shape], []):
            if side is None or other_side is None or side == other_side:
                raise ValueError(f"{names[other_pos]!r} and {name!r} both name {shape}")
        found.setdefault(INDEX[shape], []).append((pos, side))
    sources = tuple(tuple(p for p, _ in found.get(i, [])) for i in range(N_ARKIT))
    missing = tuple(n for n, s in zip(ARKIT_NAMES, sources, strict=True) if not s)
    return Columns(sources, tuple(unknown), missing)


def join_sides(values: Sequence) -> np.ndarray:
    """One shape's weight from the weights of the names given for it: their mean (a split shape's sides; a single
    name is its own value)."""
    return np.mean(np.stack([np.asarray(v, dtype=np.float64) for v in values]), axis=0)


def split_sides(name: str, value):
    """``{ICT name: value}`` for one canonical shape: a split shape's sides both get the shape's value."""
    return {ict: value for ict in ict_names(name)}


def gather(values: np.ndarray, columns: Columns) -> np.ndarray:
    """(F, 52) canonical weights from (F, K) weights named as :func:`resolve` read them: missing shapes 0, split
    sides joined by :func:`join_sides`."""
    values = np.asarray(values, dtype=np.float64)
    out = np.zeros((values.shape[0], N_ARKIT))
    single = [(i, src[0]) for i, src in enumerate(columns.sources) if len(src) == 1]
    if single:  # a name alone is its own value (join_sides of one): copied at once
        shapes, positions = zip(*single, strict=True)
        out[:, list(shapes)] = values[:, list(positions)]
    for i, src in enumerate(columns.sources):
        if len(src) > 1:
            out[:, i] = join_sides([values[:, p] for p in src])
    return out


def to_canonical(named: Mapping[str, float]) -> tuple[dict[str, float], tuple[str, ...]]:
    """``{canonical name: weight}`` of the ARKit shapes a ``{name: weight}`` mapping names (any spelling, split sides
    joined), and the names that are no ARKit shape (skipped ones left out). ValueError as :func:`resolve`."""
    names = list(named)
    columns = resolve(names)
    out = {ARKIT_NAMES[i]: float(join_sides([named[names[p]] for p in src]))
           for i, src in enumerate(columns.sources) if src}
    return out, columns.unknown


def to_ict(weights: Mapping[str, float]) -> dict[str, float]:
    """``{ICT-FaceKit name: weight}`` from ``{canonical name: weight}``: a split shape's sides both get its value."""
    out: dict[str, float] = {}
    for name, value in weights.items():
        if name not in INDEX:
            raise ValueError(f"{name!r} is no canonical ARKit name")
        out.update(split_sides(name, value))
    return out
