"""The 68 MPEG-4 Facial Animation Parameters (FAPs): units, directions, groups, feature points.

Axes are MPEG-4's: x toward the face's own left, y up, z out of the face (toward the viewer).
"Left" and "right" are always the face's own. Values of linear FAPs are in FAPU; the displacement of
the FAP's feature point in model units is ``value * fapu[unit] * direction``. Rotation FAPs are in AU
(1e-5 rad) and turn about ``axis`` (right-handed), so that a positive value moves the front of the
head or the gaze along ``direction``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_FAPS = 68

# kind of a FAP, which decides how a player uses its value
HIGH_LEVEL = "high_level"  # FAP 1 viseme, FAP 2 expression: structured records, not a number
LINEAR = "linear"  # moves one feature point along one axis, in a FAPU
ROTATION = "rotation"  # rotates the head or an eyeball, in AU
SCALE = "scale"  # pupil dilation (grows the pupil), in IRISD
TONGUE_ROLL = "tongue_roll"  # bends the tongue into a U, in AU

_DIRECTIONS = {
    "left": (1.0, 0.0, 0.0),
    "right": (-1.0, 0.0, 0.0),
    "up": (0.0, 1.0, 0.0),
    "down": (0.0, -1.0, 0.0),
    "forward": (0.0, 0.0, 1.0),
}

# num name unit U/B motion group fp quant kind description
# fp "-" = none; several points joined by "+".
_TABLE = """
1  viseme                na    - -              1  -        1   high_level   two visemes and their blend
2  expression            na    - -              1  -        1   high_level   two expressions and their intensities
3  open_jaw              MNS   U down           2  2.1      4   linear       jaw drop (does not by itself open the lips)
4  lower_t_midlip        MNS   B down           2  2.2      2   linear       top middle inner lip, vertical
5  raise_b_midlip        MNS   B up             2  2.3      2   linear       bottom middle inner lip, vertical
6  stretch_l_cornerlip   MW    B left           2  2.4      2   linear       left inner lip corner, horizontal
7  stretch_r_cornerlip   MW    B right          2  2.5      2   linear       right inner lip corner, horizontal
8  lower_t_lip_lm        MNS   B down           2  2.6      2   linear       top inner lip, left of middle, vertical
9  lower_t_lip_rm        MNS   B down           2  2.7      2   linear       top inner lip, right of middle, vertical
10 raise_b_lip_lm        MNS   B up             2  2.8      2   linear       bottom inner lip, left of middle, vertical
11 raise_b_lip_rm        MNS   B up             2  2.9      2   linear       bottom inner lip, right of middle, vertical
12 raise_l_cornerlip     MNS   B up             2  2.4      2   linear       left inner lip corner, vertical
13 raise_r_cornerlip     MNS   B up             2  2.5      2   linear       right inner lip corner, vertical
14 thrust_jaw            MNS   U forward        2  2.1      1   linear       jaw, depth
15 shift_jaw             MW    B right          2  2.1      1   linear       jaw, side to side
16 push_b_lip            MNS   B forward        2  2.3      1   linear       bottom middle lip, depth
17 push_t_lip            MNS   B forward        2  2.2      1   linear       top middle lip, depth
18 depress_chin          MNS   B up             2  2.10     1   linear       chin boss pushed up (as in sadness)
19 close_t_l_eyelid      IRISD B down           3  3.1      1   linear       top left eyelid, vertical
20 close_t_r_eyelid      IRISD B down           3  3.2      1   linear       top right eyelid, vertical
21 close_b_l_eyelid      IRISD B up             3  3.3      1   linear       bottom left eyelid, vertical
22 close_b_r_eyelid      IRISD B up             3  3.4      1   linear       bottom right eyelid, vertical
23 yaw_l_eyeball         AU    B left           3  3.5      128 rotation     left eyeball, horizontal gaze
24 yaw_r_eyeball         AU    B left           3  3.6      128 rotation     right eyeball, horizontal gaze
25 pitch_l_eyeball       AU    B down           3  3.5      128 rotation     left eyeball, vertical gaze
26 pitch_r_eyeball       AU    B down           3  3.6      128 rotation     right eyeball, vertical gaze
27 thrust_l_eyeball      ES    B forward        3  3.5      1   linear       left eyeball, depth
28 thrust_r_eyeball      ES    B forward        3  3.6      1   linear       right eyeball, depth
29 dilate_l_pupil        IRISD B growing        3  3.5      1   scale        left pupil dilation
30 dilate_r_pupil        IRISD B growing        3  3.6      1   scale        right pupil dilation
31 raise_l_i_eyebrow     ENS   B up             4  4.1      2   linear       left inner eyebrow, vertical
32 raise_r_i_eyebrow     ENS   B up             4  4.2      2   linear       right inner eyebrow, vertical
33 raise_l_m_eyebrow     ENS   B up             4  4.3      2   linear       left middle eyebrow, vertical
34 raise_r_m_eyebrow     ENS   B up             4  4.4      2   linear       right middle eyebrow, vertical
35 raise_l_o_eyebrow     ENS   B up             4  4.5      2   linear       left outer eyebrow, vertical
36 raise_r_o_eyebrow     ENS   B up             4  4.6      2   linear       right outer eyebrow, vertical
37 squeeze_l_eyebrow     ES    B right          4  4.1      1   linear       left eyebrow, horizontal
38 squeeze_r_eyebrow     ES    B left           4  4.2      1   linear       right eyebrow, horizontal
39 puff_l_cheek          ES    B left           5  5.1      2   linear       left cheek, horizontal
40 puff_r_cheek          ES    B right          5  5.2      2   linear       right cheek, horizontal
41 lift_l_cheek          ENS   U up             5  5.3      2   linear       left cheek bone, vertical
42 lift_r_cheek          ENS   U up             5  5.4      2   linear       right cheek bone, vertical
43 shift_tongue_tip      MW    B right          6  6.1      1   linear       tongue tip, horizontal
44 raise_tongue_tip      MNS   B up             6  6.1      1   linear       tongue tip, vertical
45 thrust_tongue_tip     MW    B forward        6  6.1      1   linear       tongue tip, depth
46 raise_tongue          MNS   B up             6  6.2      1   linear       tongue body, vertical
47 tongue_roll           AU    U concave_upward 6  6.3+6.4  512 tongue_roll  tongue rolled into a U
48 head_pitch            AU    B down           7  7.1      170 rotation     head pitch about the top of the spine
49 head_yaw              AU    B left           7  7.1      170 rotation     head yaw about the top of the spine
50 head_roll             AU    B right          7  7.1      170 rotation     head roll about the top of the spine
51 lower_t_midlip_o      MNS   B down           8  8.1      2   linear       top middle outer lip, vertical
52 raise_b_midlip_o      MNS   B up             8  8.2      2   linear       bottom middle outer lip, vertical
53 stretch_l_cornerlip_o MW    B left           8  8.3      2   linear       left outer lip corner, horizontal
54 stretch_r_cornerlip_o MW    B right          8  8.4      2   linear       right outer lip corner, horizontal
55 lower_t_lip_lm_o      MNS   B down           8  8.5      2   linear       top outer lip, left of middle, vertical
56 lower_t_lip_rm_o      MNS   B down           8  8.6      2   linear       top outer lip, right of middle, vertical
57 raise_b_lip_lm_o      MNS   B up             8  8.7      2   linear       bottom outer lip, left of middle, vertical
58 raise_b_lip_rm_o      MNS   B up             8  8.8      2   linear       bottom outer lip, right of middle, vertical
59 raise_l_cornerlip_o   MNS   B up             8  8.3      2   linear       left outer lip corner, vertical
60 raise_r_cornerlip_o   MNS   B up             8  8.4      2   linear       right outer lip corner, vertical
61 stretch_l_nose        ENS   B left           9  9.1      1   linear       left side of the nose, horizontal
62 stretch_r_nose        ENS   B right          9  9.2      1   linear       right side of the nose, horizontal
63 raise_nose            ENS   B up             9  9.3      1   linear       nose tip, vertical
64 bend_nose             ENS   B right          9  9.3      1   linear       nose tip, horizontal
65 raise_l_ear           ENS   B up             10 10.1     1   linear       left ear, vertical
66 raise_r_ear           ENS   B up             10 10.2     1   linear       right ear, vertical
67 pull_l_ear            ENS   B left           10 10.3     1   linear       left ear, horizontal
68 pull_r_ear            ENS   B right          10 10.4     1   linear       right ear, horizontal
"""

# rotation FAP -> right-handed rotation axis giving the table's positive motion (see module doc)
_ROTATION_AXES = {
    23: (0.0, 1.0, 0.0), 24: (0.0, 1.0, 0.0),  # yaw: gaze (+z) turns toward +x
    25: (1.0, 0.0, 0.0), 26: (1.0, 0.0, 0.0),  # pitch: gaze turns toward -y
    48: (1.0, 0.0, 0.0),  # head pitch: nose goes down
    49: (0.0, 1.0, 0.0),  # head yaw: nose goes toward the face's left (+x)
    50: (0.0, 0.0, 1.0),  # head roll: top of head goes toward the face's right (-x)
}

# spellings seen in other players' code and files, mapped to the canonical names
_ALIASES = {
    "fap1_viseme": "viseme",
    "fap2_expression": "expression",
    "stretch_l_corner": "stretch_l_cornerlip",
    "stretch_r_corner": "stretch_r_cornerlip",
    "thrust_r_eyebal": "thrust_r_eyeball",
    "pull_l_cheek": "puff_l_cheek",
    "sqeeze_r_eyebrow": "squeeze_r_eyebrow",
}


@dataclass(frozen=True)
class Fap:
    """One row of the FAP table."""

    number: int  # 1..68
    name: str
    unit: str | None  # "MNS", "MW", "ES", "ENS", "IRISD", "AU" or None for FAPs 1-2
    bidirectional: bool
    motion: str  # the table's word for positive motion: up, down, left, right, forward, ...
    direction: tuple[float, float, float] | None  # unit vector of positive motion, MPEG-4 axes
    group: int  # FAP group 1..10 (mask groups)
    fps: tuple[str, ...]  # feature point(s) the FAP moves or pivots about
    quant: int  # quantiser step of the bitstream coding
    kind: str  # HIGH_LEVEL, LINEAR, ROTATION, SCALE or TONGUE_ROLL
    description: str
    axis: tuple[float, float, float] | None = None  # rotation axis (ROTATION kind only)

    @property
    def fp(self) -> str | None:
        """The single feature point of the FAP (the first where there are several), or None."""
        return self.fps[0] if self.fps else None

    @property
    def index(self) -> int:
        """0-based position of the FAP in a 68-flag mask."""
        return self.number - 1


def _parse_table() -> tuple[Fap, ...]:
    rows = []
    for line in _TABLE.strip().splitlines():
        tok = line.split(None, 9)
        num, name, unit, ub, motion, group, fp, quant, kind, desc = tok
        num = int(num)
        rows.append(
            Fap(
                number=num,
                name=name,
                unit=None if unit == "na" else unit,
                bidirectional=ub == "B",
                motion="na" if motion == "-" else motion.replace("_", " "),
                direction=_DIRECTIONS.get(motion),
                group=int(group),
                fps=() if fp == "-" else tuple(fp.split("+")),
                quant=int(quant),
                kind=kind,
                description=desc.strip(),
                axis=_ROTATION_AXES.get(num),
            )
        )
    if len(rows) != N_FAPS or [r.number for r in rows] != list(range(1, N_FAPS + 1)):
        raise AssertionError("FAP table must list FAPs 1..68 in order")
    return tuple(rows)


FAPS: tuple[Fap, ...] = _parse_table()
_BY_NAME = {f.name: f for f in FAPS}


def fap(key: int | str) -> Fap:
    """Look a FAP up by number (1-68) or name (canonical, alias, any case)."""
    if isinstance(key, (int, np.integer)):
        if not 1 <= int(key) <= N_FAPS:
            raise KeyError(f"FAP number must be 1..{N_FAPS}, got {key}")
        return FAPS[int(key) - 1]
    name = str(key).strip().lower().replace(" ", "")
    name = _ALIASES.get(name, name)
    if name not in _BY_NAME:
        raise KeyError(f"unknown FAP name {key!r}")
    return _BY_NAME[name]


# FAP 1 viseme_select values (0 = none / silence) and FAP 2 expression_select values (0 = neutral)
VISEMES: tuple[str, ...] = (
    "sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou",
)
VISEME_PHONEMES: tuple[str, ...] = (
    "", "p b m", "f v", "T D", "t d", "k g", "tS dZ S", "s z", "n l", "r", "A:", "e", "I", "Q", "U",
)
EXPRESSIONS: tuple[str, ...] = ("neutral", "joy", "sadness", "anger", "fear", "disgust", "surprise")
