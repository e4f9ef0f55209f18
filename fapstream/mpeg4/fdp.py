"""The 84 MPEG-4 FDP feature points (groups 2-11), by their ``group.index`` id.

Left and right are the face's own (the face's left is at +x in MPEG-4 axes).
"""

from __future__ import annotations

from dataclasses import dataclass

# id, side (L = face's left, R = face's right, M = midline), description
_POINTS = """
2.1   M  bottom of the chin
2.2   M  middle of the inner upper lip contour
2.3   M  middle of the inner lower lip contour
2.4   L  left corner of the inner lip contour
2.5   R  right corner of the inner lip contour
2.6   L  inner upper lip contour, midway between 2.2 and 2.4
2.7   R  inner upper lip contour, midway between 2.2 and 2.5
2.8   L  inner lower lip contour, midway between 2.3 and 2.4
2.9   R  inner lower lip contour, midway between 2.3 and 2.5
2.10  M  chin boss
2.11  L  left corner of the chin
2.12  R  right corner of the chin
2.13  L  left corner of the jaw bone
2.14  R  right corner of the jaw bone
3.1   L  middle of the upper inner left eyelid
3.2   R  middle of the upper inner right eyelid
3.3   L  middle of the lower inner left eyelid
3.4   R  middle of the lower inner right eyelid
3.5   L  centre of the left pupil
3.6   R  centre of the right pupil
3.7   L  outer corner of the left eye
3.8   R  inner corner of the right eye
3.9   L  middle of the lower outer left eyelid
3.10  R  middle of the lower outer right eyelid
3.11  L  inner corner of the left eye
3.12  R  outer corner of the right eye
3.13  L  middle of the upper outer left eyelid
3.14  R  middle of the upper outer right eyelid
4.1   L  inner end of the left eyebrow
4.2   R  inner end of the right eyebrow
4.3   L  highest point of the left eyebrow
4.4   R  highest point of the right eyebrow
4.5   L  outer end of the left eyebrow
4.6   R  outer end of the right eyebrow
5.1   L  middle of the left cheek
5.2   R  middle of the right cheek
5.3   L  left cheek bone
5.4   R  right cheek bone
6.1   M  tip of the tongue
6.2   M  middle of the tongue body
6.3   L  left border of the tongue
6.4   R  right border of the tongue
7.1   M  top of the spine (centre of head rotation)
8.1   M  middle of the outer upper lip contour
8.2   M  middle of the outer lower lip contour
8.3   L  left corner of the outer lip contour
8.4   R  right corner of the outer lip contour
8.5   L  outer upper lip contour, midway between 8.3 and 8.1
8.6   R  outer upper lip contour, midway between 8.4 and 8.1
8.7   L  outer lower lip contour, midway between 8.3 and 8.2
8.8   R  outer lower lip contour, midway between 8.4 and 8.2
8.9   R  right peak of the Cupid's bow
8.10  L  left peak of the Cupid's bow
9.1   L  left nostril border
9.2   R  right nostril border
9.3   M  tip of the nose
9.4   R  bottom right edge of the nose
9.5   L  bottom left edge of the nose
9.6   R  right upper edge of the nose bone
9.7   L  left upper edge of the nose bone
9.8   M  top of the upper teeth
9.9   M  bottom of the lower teeth
9.10  M  bottom of the upper teeth
9.11  M  top of the lower teeth
9.12  M  middle lower edge of the nose bone (nose bump)
9.13  L  left lower edge of the nose bone
9.14  R  right lower edge of the nose bone
9.15  M  bottom middle edge of the nose
10.1  L  top of the left ear
10.2  R  top of the right ear
10.3  L  back of the left ear
10.4  R  back of the right ear
10.5  L  bottom of the left ear lobe
10.6  R  bottom of the right ear lobe
10.7  L  lower contact point of the left lobe and the face
10.8  R  lower contact point of the right lobe and the face
10.9  L  upper contact point of the left ear and the face
10.10 R  upper contact point of the right ear and the face
11.1  M  middle of the hairline on the forehead
11.2  R  right end of the hairline on the forehead
11.3  L  left end of the hairline on the forehead
11.4  M  top of the skull
11.5  M  hair thickness over 11.4
11.6  M  back of the skull
"""


@dataclass(frozen=True)
class FeaturePoint:
    """One FDP feature point."""

    id: str  # "group.index", e.g. "9.3"
    group: int
    index: int
    side: str  # "L" (face's left, +x), "R" (face's right, -x) or "M" (midline)
    description: str


def _parse() -> tuple[FeaturePoint, ...]:
    out = []
    for line in _POINTS.strip().splitlines():
        pid, side, desc = line.split(None, 2)
        g, i = pid.split(".")
        out.append(FeaturePoint(pid, int(g), int(i), side, desc.strip()))
    return tuple(out)


FEATURE_POINTS: tuple[FeaturePoint, ...] = _parse()
FP_IDS: tuple[str, ...] = tuple(p.id for p in FEATURE_POINTS)
_BY_ID = {p.id: p for p in FEATURE_POINTS}

# Points that lie on the visible face surface (groups 2, 3, 4, 5, 8, 9 without the teeth): the set a
# face model is expected to carry. The Zhu & Lee paper's face carried 56 of these.
SURFACE_FPS: tuple[str, ...] = tuple(
    p.id for p in FEATURE_POINTS if p.group in (2, 3, 4, 5, 8, 9) and p.id not in ("9.8", "9.9", "9.10", "9.11")
)


def feature_point(pid: str | float) -> FeaturePoint:
    """Look a feature point up by its ``group.index`` id."""
    key = normalise_id(pid)
    try:
        return _BY_ID[key]
    except KeyError:
        raise KeyError(f"unknown FDP feature point {pid!r} (expected group.index of groups 2-11)") from None


def normalise_id(pid: str | float) -> str:
    """Canonical text of a feature point id; refuses floats, which cannot tell 2.1 from 2.10."""
    if isinstance(pid, float):
        raise KeyError(f"feature point id {pid!r} is a number; "
                       "write it as text ('2.10', not 2.10) so it is not rounded")
    return str(pid).strip()


def mirror(pid: str) -> str:
    """The id of the point on the other side of the face (midline points map to themselves)."""
    p = feature_point(pid)
    if p.side == "M":
        return p.id
    if p.id in _MIDPOINT_PAIRS:
        return _MIDPOINT_PAIRS[p.id]
    for q in FEATURE_POINTS:
        if q.group == p.group and q.side != p.side and q.side != "M" and _pair_key(q) == _pair_key(p):
            return q.id
    raise KeyError(f"no mirror point for {pid}")


# lip mid-points are described by their neighbours' ids, not by a side word
_MIDPOINT_PAIRS = {"2.6": "2.7", "2.7": "2.6", "2.8": "2.9", "2.9": "2.8",
                   "8.5": "8.6", "8.6": "8.5", "8.7": "8.8", "8.8": "8.7"}


def _pair_key(p: FeaturePoint) -> str:
    return p.description.replace("left", "SIDE").replace("right", "SIDE")
