"""Coarticulation: timed phones -> jaw and lip FAP values over time, by dominance-function blending.

**The model** is Cohen & Massaro's (M. M. Cohen and D. W. Massaro, "Modeling coarticulation in
synthetic visual speech", in N. Magnenat Thalmann and D. Thalmann (eds.), *Models and Techniques in
Computer Animation*, Springer, 1993, pp. 139-156). Each segment s (a phone, the glide of a diphthong,
or a pause) has, for every articulatory parameter p, a target ``T[s, p]`` and a dominance

    D[s, p](t) = alpha[s, p] * exp(-theta[s, p] * |tau| ** c),    tau = t - centre(s)

with ``theta_before`` for t before the centre (how early the gesture is anticipated) and
``theta_after`` after it (how long it is carried over). A parameter's value is the dominance-weighted
mean of the targets, ``F[p](t) = sum_s D[s, p](t) T[s, p] / sum_s D[s, p](t)``: a segment of high
dominance reaches its target whatever its neighbours do, one of low dominance takes its neighbours'
shape (the lips are rounded during the /t/ of "two"). c = 1 throughout (the paper's exponential
case), time in seconds, so theta is in 1/s; alpha is relative. Four small additions:

- **Long segments hold** (``HOLD_EDGE``): tau is measured from the segment's core, ``|t - centre|``
  minus ``max(0, duration / 2 - HOLD_EDGE)``, so a phone longer than 160 ms keeps its full dominance
  over its middle instead of fading inside itself. Phones up to 160 ms (nearly all of running speech)
  follow the paper exactly.
- **Finite reach** (``REACH``): every dominance is multiplied by a raised-cosine window, 1 up to 0.25 s
  outside the segment and 0 from 0.45 s. The exponentials are small there (even the broadest, a
  vowel's rounding, is under 10 % of its peak at 0.25 s and 2 % at 0.45 s) and nearer segments
  outweigh them, so the blend hardly changes; but in the middle of a long pause nothing but the pause
  is left, and the face is *exactly* neutral there, not a fraction of a FAPU off.
- **Pauses are segments** whose target is the neutral face, with a plateau of full dominance from
  ``PAUSE_LAG`` (0.1 s) after the pause starts to its end and exponential flanks: after the last phone
  the face holds the sound for a moment, then eases to rest along the smooth, logistic-like curve the
  two dominances make (no snap); before speech it leaves rest only as the first phone nears. A pause
  shorter than ``PAUSE_FULL`` (0.12 s) pulls less (alpha scaled by its duration / 0.12 s), so a short
  gap between words does not shut the mouth.

**Dominance** (``DOMINANCE``; alpha, theta_before, theta_after):

- vowels: lip shape (spreading, rounding, protrusion) 1, 10, 14 (anticipation reaches further than
  carry-over, as in the paper's lip-rounding example); their jaw and lip opening is more local, 1, 15, 15.
  Rounded vowels (Q, U) spread their rounding further: 1.2, 8, 11. The glide of a diphthong: 0.7.
- consonants in general: 0.5, 18, 18 (the lips are free for t d k n s ...: they take the vowels'
  shape), the jaw 0.8; sibilants and postalveolars hold the jaw up (teeth close together) at 2.5, 25, 25,
  and postalveolars round like U (1.5, 8, 11), as do w and r.
- **bilabials p b m**: 220, 110, 110 on the closure parameters (jaw, every vertical lip parameter, the
  corners' height, the lower lip's depth) - high and narrow. At 20 ms from the centre of a 60 ms /p/
  between two vowels the /p/ still holds over 95 % of them (the frame nearest it has closed lips in
  fast speech at 25 fps), and 60 ms away, at the vowels' centres, each /p/ holds under 20 %: fast
  speech still opens the vowels, to about half their target. Their lip shape stays at 0.5, so
  rounding spreads over the /m/ of "moo".
- f v: 25, 70, 70 on both lips' vertical parameters and the lower lip's depth (lower lip up to the
  upper teeth), jaw 2, 30, 30.
- These two narrow *contact* dominances are set for a 60 ms consonant; a longer one (slower speech) gets
  proportionally smaller thetas, down to half from 120 ms (``CONTACT_DURATION``, the fourth addition),
  so its lips close and open over more time instead of within one frame.
- h and the glottal stop: 0.03 everywhere - they take the shape of the vowel they sit next to.
- pauses: 4, 30 (into the speech before), 40 (into the speech after): rest holds firmly inside a
  pause (a vowel 150 ms ahead shows through by under 5 %) and lets go quickly once speech starts (its
  pull drops below a vowel's within 35 ms, to a sixth of it by 80 ms).

These values are this project's, set so that the cases the tests check hold (closures at fast
rates, exact rest in long pauses, frame-to-frame continuity) and checked by eye on the built-in head;
the paper gives the form and worked examples, not a table for English.

**Targets** (``TARGETS``, FAPU at intensity 1, clear conversational speech). Jaw opening (open_jaw,
MNS at the chin, FP 2.1) from 560 (0.55 MNS) for A: down to 80-200 for the close consonants; the lower
lip goes down 1.6-2x as far as the chin (on a face the lip depressors lower it as the lips part, and FP
2.3 / 8.2 sit on it), the upper lip lifts a little for open vowels and the corners go down as the
jaw opens; rounded visemes (Q, U, tS dZ S, r) pull the corners in and push both lips forward; spread
ones (e, I, s z) stretch the corners; p b m press the lips together a little past their rest contact
(each lip moves 30-45 FAPU toward the other, jaw closed); f v lift the upper lip off the teeth and
tuck the lower lip up and back under them. The off-middle lip points (FAPs 8-11, 55-58) move 0.8 of
the midpoints. Signs follow the FAP table (:mod:`fapstream.mpeg4.faps`): open_jaw, lower_t_* + is
down; raise_b_*, raise_*_cornerlip + is up; stretch_* + is outward (toward the face's own left for the
left corner); push_* + is forward. Left and right move together. Reduced vowels
(:data:`~fapstream.speech.phonemes.REDUCED`) reach ``REDUCED_SCALE`` (60 %) of their target.
``intensity`` (0..2, 1 default) scales every target: 0 is a still face, 2 exaggerated articulation;
closures stay closures at every intensity, their target being the rest contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Iterable, Mapping, Sequence

import numpy as np

from . import phonemes
from .timing import Phone

# articulatory parameters: name -> the FAPs it drives (left and right move together: speech is symmetric)
PARAMETERS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("open_jaw", (3,)),
    ("lower_t_midlip", (4,)),
    ("raise_b_midlip", (5,)),
    ("stretch_cornerlip", (6, 7)),
    ("lower_t_lip_m", (8, 9)),
    ("raise_b_lip_m", (10, 11)),
    ("raise_cornerlip", (12, 13)),
    ("push_b_lip", (16,)),
    ("push_t_lip", (17,)),
    ("lower_t_midlip_o", (51,)),
    ("raise_b_midlip_o", (52,)),
    ("stretch_cornerlip_o", (53, 54)),
    ("lower_t_lip_m_o", (55, 56)),
    ("raise_b_lip_m_o", (57, 58)),
    ("raise_cornerlip_o", (59, 60)),
)
PARAM_NAMES: tuple[str, ...] = tuple(n for n, _ in PARAMETERS)
N_PARAMS = len(PARAMETERS)
# every FAP the model drives, in number order, and the parameter (column) each one reads
FAP_NUMBERS: tuple[int, ...] = tuple(sorted(f for _, fs in PARAMETERS for f in fs))
FAP_PARAM: tuple[int, ...] = tuple(next(i for i, (_, fs) in enumerate(PARAMETERS) if f in fs) for f in FAP_NUMBERS)
PARAM_INDEX: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(PARAM_NAMES)})

# the parameters that open and close the mouth vertically (what a bilabial closure must win)
CLOSURE = ("open_jaw", "lower_t_midlip", "raise_b_midlip", "lower_t_lip_m", "raise_b_lip_m", "raise_cornerlip",
           "lower_t_midlip_o", "raise_b_midlip_o", "lower_t_lip_m_o", "raise_b_lip_m_o", "raise_cornerlip_o")
# what a bilabial holds: the closure and the lower lip's depth (an open vowel's lower lip goes back with the
# jaw; carried into the /p/ it would part the lips)
BILABIAL = CLOSURE + ("push_b_lip",)
# the lips of f v: the lower lip against the upper teeth, the upper lip lifted off them
LABIODENTAL = ("raise_b_midlip", "raise_b_lip_m", "raise_b_midlip_o", "raise_b_lip_m_o", "push_b_lip",
               "lower_t_midlip", "lower_t_lip_m", "lower_t_midlip_o", "lower_t_lip_m_o")
# lip shape: spreading, rounding, protrusion
SHAPE = ("stretch_cornerlip", "raise_cornerlip", "push_b_lip", "push_t_lip", "stretch_cornerlip_o",
         "raise_cornerlip_o")


def _target(jaw=0.0, t_mid=0.0, b_mid=0.0, stretch=0.0, corner=0.0, push_b=0.0, push_t=0.0,
            t_mid_o=None, b_mid_o=None, side=0.8) -> np.ndarray:
    """(N_PARAMS,) read-only target, FAPU; off-middle lip points move ``side`` x the midpoints, outer as inner."""
    t_mid_o = t_mid if t_mid_o is None else t_mid_o
    b_mid_o = b_mid if b_mid_o is None else b_mid_o
    v = {
        "open_jaw": jaw, "lower_t_midlip": t_mid, "raise_b_midlip": b_mid, "stretch_cornerlip": stretch,
        "lower_t_lip_m": side * t_mid, "raise_b_lip_m": side * b_mid, "raise_cornerlip": corner,
        "push_b_lip": push_b, "push_t_lip": push_t, "lower_t_midlip_o": t_mid_o, "raise_b_midlip_o": b_mid_o,
        "stretch_cornerlip_o": stretch, "lower_t_lip_m_o": side * t_mid_o, "raise_b_lip_m_o": side * b_mid_o,
        "raise_cornerlip_o": corner,
    }
    out = np.array([float(v[n]) for n in PARAM_NAMES])
    out.setflags(write=False)
    return out


# viseme_select -> (N_PARAMS,) articulatory target, FAPU at intensity 1 (see the module doc)
TARGETS: Mapping[int, np.ndarray] = MappingProxyType({
    0: _target(),  # neutral: the rest face
    1: _target(t_mid=30, b_mid=35, t_mid_o=40, b_mid_o=45),  # p b m: lips pressed together, jaw closed
    # f v: upper lip up off the teeth, lower lip up and back under them
    2: _target(jaw=100, t_mid=-120, b_mid=-40, corner=-30, push_b=-250, push_t=-30, t_mid_o=-40, b_mid_o=40),
    3: _target(jaw=170, t_mid=-50, b_mid=-300, corner=-110, push_b=-90),  # T D: tongue tip between the teeth
    4: _target(jaw=150, t_mid=-40, b_mid=-250, stretch=20, corner=-90, push_b=-80),  # t d
    5: _target(jaw=200, t_mid=-40, b_mid=-330, corner=-120, push_b=-100),  # k g
    6: _target(jaw=110, t_mid=-140, b_mid=-320, stretch=-120, corner=-90, push_b=250, push_t=330),  # tS dZ S
    7: _target(jaw=80, t_mid=-60, b_mid=-190, stretch=60, corner=10, push_b=-60),  # s z: teeth together, spread
    8: _target(jaw=150, t_mid=-40, b_mid=-250, corner=-90, push_b=-80),  # n l
    9: _target(jaw=110, t_mid=-80, b_mid=-260, stretch=-130, corner=-80, push_b=200, push_t=270),  # r
    10: _target(jaw=560, t_mid=-70, b_mid=-900, stretch=-5, corner=-380, push_b=-250),  # A:
    11: _target(jaw=360, t_mid=-70, b_mid=-600, stretch=60, corner=-180, push_b=-170),  # e
    12: _target(jaw=200, t_mid=-70, b_mid=-360, stretch=80, corner=-40, push_b=-110),  # I
    13: _target(jaw=420, t_mid=-140, b_mid=-760, stretch=-110, corner=-300, push_b=20, push_t=300),  # Q
    14: _target(jaw=120, t_mid=-60, b_mid=-240, stretch=-220, corner=-90, push_b=380, push_t=450),  # U
})


@dataclass(frozen=True)
class Dominance:
    """A segment class's dominance per parameter: alpha, theta_before, theta_after, each (N_PARAMS,) (theta in 1/s)."""

    alpha: np.ndarray
    theta_before: np.ndarray
    theta_after: np.ndarray


C_EXPONENT = 1.0  # Cohen & Massaro's c: 1 is their exponential case
HOLD_EDGE = 0.08  # s: a segment longer than 2x this holds its full dominance over its middle
REACH = (0.25, 0.45)  # s outside a segment: its dominance is cut to 0 by a raised cosine between these
PAUSE_FULL = 0.12  # s: a pause at least this long pulls to rest with its full alpha
PAUSE_LAG = 0.1  # s: a pause's plateau starts this long after the speech before it ends (carry-over)
# s: the narrow contact dominances (p b m, f v) are set for a consonant this long; a longer one (slower speech)
# is proportionally wider, up to twice as wide from 2x this duration: its closing and opening then take more
# time instead of one frame
CONTACT_DURATION = 0.06
CONTACT_KINDS = frozenset({"bilabial", "labiodental"})
REDUCED_SCALE = 0.6  # fraction of the target a reduced vowel reaches
DIPHTHONG_SPLIT = 0.6  # a closing diphthong's first element takes this share of it, the glide the rest
INTENSITY_RANGE = (0.0, 2.0)


def _dominance(base: tuple[float, float, float],
               **groups: tuple[Sequence[str], tuple[float, float, float]]) -> Dominance:
    """A Dominance: ``base`` (alpha, theta_before, theta_after) for every parameter, then per-group overrides."""
    arrays = [np.full(N_PARAMS, float(x)) for x in base]
    for names, values in groups.values():
        idx = [PARAM_INDEX[n] for n in names]
        for arr, x in zip(arrays, values, strict=True):
            arr[idx] = x
    for arr in arrays:
        arr.setflags(write=False)
    return Dominance(*arrays)


_VOWEL_OPENING = (CLOSURE, (1.0, 15.0, 15.0))  # a vowel's jaw and lip opening is more local than its lip shape
_ROUNDING = (SHAPE, (1.5, 8.0, 11.0))
_JAW_UP = (("open_jaw",), (2.5, 25.0, 25.0))  # sibilants: the teeth close together
# segment classes -> dominance (see the module doc for the reasons)
DOMINANCE: Mapping[str, Dominance] = MappingProxyType({
    "vowel": _dominance((1.0, 10.0, 14.0), opening=_VOWEL_OPENING),
    "rounded_vowel": _dominance((1.0, 10.0, 14.0), shape=(SHAPE, (1.2, 8.0, 11.0)), opening=_VOWEL_OPENING),
    "glide": _dominance((0.7, 12.0, 14.0), opening=(CLOSURE, (0.7, 15.0, 15.0))),
    "consonant": _dominance((0.5, 18.0, 18.0), jaw=(("open_jaw",), (0.8, 18.0, 18.0))),
    "bilabial": _dominance((0.5, 18.0, 18.0), closure=(BILABIAL, (220.0, 110.0, 110.0))),
    "labiodental": _dominance((0.5, 18.0, 18.0), lips=(LABIODENTAL, (25.0, 70.0, 70.0)),
                              jaw=(("open_jaw",), (2.0, 30.0, 30.0))),
    "sibilant": _dominance((0.5, 18.0, 18.0), jaw=_JAW_UP, shape=(SHAPE, (1.0, 16.0, 16.0))),
    "postalveolar": _dominance((0.5, 18.0, 18.0), jaw=_JAW_UP, shape=_ROUNDING),
    "rounded_consonant": _dominance((0.6, 16.0, 16.0), shape=_ROUNDING),
    "transparent": _dominance((0.03, 18.0, 18.0)),
    "pause": _dominance((4.0, 30.0, 40.0)),
})
_VOWELS = frozenset(range(10, 15))
_CLASS_OF_VISEME = {1: "bilabial", 2: "labiodental", 6: "postalveolar", 7: "sibilant", 9: "rounded_consonant"}


@dataclass(frozen=True)
class Segment:
    """One unit of the model: a viseme from ``start`` to ``end`` (s), its dominance class and target scale."""

    viseme: int
    start: float
    end: float
    kind: str  # a key of DOMINANCE
    scale: float = 1.0  # fraction of the viseme's target it reaches (reduced vowels)
    symbol: str = ""  # the phone it comes from, for reports

    @property
    def centre(self) -> float:
        """Middle of the segment, s."""
        return 0.5 * (self.start + self.end)


def segment_kind(phone: Phone) -> str:
    """The dominance class (a key of DOMINANCE) of a phone."""
    sym, alph = phone.symbol, phone.alphabet
    vis = phonemes.viseme(sym, alph)  # raises on an unknown symbol
    if phonemes.is_silence(sym, alph):
        return "pause"
    if phonemes.is_transparent(sym, alph):
        return "transparent"
    key = phonemes.normalise(sym, alph)
    # ARPAbet's W and Y are the glides; espeak-ng's W and Y are front rounded vowels
    if key in ("w", "w#") or (alph == "arpabet" and key == "W"):
        return "rounded_consonant"
    if key in ("j", ";") or (alph == "arpabet" and key == "Y"):
        return "glide"
    if vis in _VOWELS:
        return "rounded_vowel" if vis in (13, 14) else "vowel"
    return _CLASS_OF_VISEME.get(vis, "consonant")


def segments(phones: Iterable[Phone], end_time: float | None = None) -> list[Segment]:
    """The model's segments in time order: diphthongs split in two, every gap (from 0 to ``end_time``) a pause."""
    out: list[Segment] = []
    t = 0.0
    for p in sorted(phones, key=lambda p: (p.start, p.end)):
        vis = phonemes.viseme(p.symbol, p.alphabet)
        kind = segment_kind(p)
        if p.start > t + 1e-9:
            out.append(Segment(0, t, p.start, "pause", symbol="(gap)"))
        scale = REDUCED_SCALE if phonemes.is_reduced(p.symbol, p.alphabet) else 1.0
        second = phonemes.glide(p.symbol, p.alphabet)
        if second is not None and p.duration > 0:
            mid = p.start + DIPHTHONG_SPLIT * p.duration
            out.append(Segment(vis, p.start, mid, kind, scale, p.symbol))
            out.append(Segment(second, mid, p.end, "glide", scale, p.symbol))
        else:
            out.append(Segment(vis, p.start, p.end, kind, scale, p.symbol))
        t = max(t, p.end)
    if end_time is not None and end_time > t + 1e-9:
        out.append(Segment(0, t, end_time, "pause", symbol="(end)"))
    return out


def _window(dist: np.ndarray) -> np.ndarray:
    """(T,) raised-cosine reach window of the distance (s) outside a segment: 1 up to REACH[0], 0 from REACH[1]."""
    lo, hi = REACH
    x = np.clip((dist - lo) / (hi - lo), 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * x)


def dominance(seg: Segment, t: np.ndarray) -> np.ndarray:
    """(T, N_PARAMS) dominance of one segment at times ``t`` (T,) s."""
    dom = DOMINANCE[seg.kind]
    half = 0.5 * (seg.end - seg.start)
    rel = t - seg.centre
    dist = np.maximum(np.abs(rel) - half, 0.0)  # (T,) s outside the segment
    alpha = dom.alpha
    if seg.kind == "pause":
        # a short gap pulls less; the plateau runs from PAUSE_LAG after the pause starts to its end (an
        # utterance's leading silence has no speech before it to carry over)
        alpha = alpha * min(1.0, (seg.end - seg.start) / PAUSE_FULL)
        a = min(seg.start + PAUSE_LAG, seg.end) if seg.start > 0 else seg.start
        tau = np.maximum(np.maximum(a - t, t - seg.end), 0.0)
        before = t < a
    else:
        tau = np.maximum(np.abs(rel) - max(0.0, half - HOLD_EDGE), 0.0)  # (T,) s from the segment's core
        before = rel < 0
    theta = np.where(before[:, None], dom.theta_before[None, :], dom.theta_after[None, :])
    if seg.kind in CONTACT_KINDS:
        theta = theta * (CONTACT_DURATION / min(max(seg.end - seg.start, CONTACT_DURATION), 2 * CONTACT_DURATION))
    return alpha[None, :] * np.exp(-theta * tau[:, None] ** C_EXPONENT) * _window(dist)[:, None]


@dataclass
class Articulation:
    """The model at T times: parameter values and the two most dominant segments at each time."""

    times: np.ndarray  # (T,) s
    params: np.ndarray  # (T, N_PARAMS) FAPU, columns in PARAM_NAMES order
    first: np.ndarray  # (T,) intp: index into ``segments`` of the most dominant segment (-1: none)
    second: np.ndarray  # (T,) intp: the runner-up (-1: none)
    share: np.ndarray  # (T, 2) float: their dominance shares, mean over the CLOSURE parameters
    segments: list[Segment]

    def fap_values(self) -> np.ndarray:
        """(T, len(FAP_NUMBERS)) values of the FAPs in FAP_NUMBERS order, FAPU."""
        return self.params[:, list(FAP_PARAM)]


def check_intensity(intensity) -> float:
    """The intensity as a float; ValueError unless it is a number in 0..2."""
    try:
        x = float(intensity)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(intensity, bool) or not (math.isfinite(x) and INTENSITY_RANGE[0] <= x <= INTENSITY_RANGE[1]):
        raise ValueError(f"intensity must be a number from {INTENSITY_RANGE[0]:g} to {INTENSITY_RANGE[1]:g}, "
                         f"got {intensity!r}")
    return x


def articulate(phones: Iterable[Phone], times: np.ndarray, intensity: float = 1.0,
               end_time: float | None = None) -> Articulation:
    """The model at sorted ``times`` (T,) s: (T, N_PARAMS) FAPU and the two most dominant segments at each."""
    intensity = check_intensity(intensity)
    times = np.asarray(times, np.float64).reshape(-1)
    if times.size > 1 and np.any(np.diff(times) < 0):
        raise ValueError("times must be sorted")
    last = float(times[-1]) if times.size else 0.0
    segs = segments(phones, max(end_time if end_time is not None else 0.0, last))
    T = times.size
    num = np.zeros((T, N_PARAMS))
    den = np.zeros((T, N_PARAMS))
    spans: list[tuple[int, int, np.ndarray]] = []  # per segment: its time window and (t, N_PARAMS) dominance
    for s in segs:
        # beyond REACH[1] outside the segment its dominance is exactly 0: only its window is evaluated
        lo = int(np.searchsorted(times, s.start - REACH[1], "left"))
        hi = int(np.searchsorted(times, s.end + REACH[1], "right"))
        d = dominance(s, times[lo:hi])
        num[lo:hi] += d * (TARGETS[s.viseme] * (s.scale * intensity))[None, :]
        den[lo:hi] += d
        spans.append((lo, hi, d))
    params = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    # the two segments with the largest mean share of dominance over the mouth-opening parameters: what a
    # viewer reads first, and where a closure is decided (rounding, broad and shared, would outvote it)
    cols = [PARAM_INDEX[n] for n in CLOSURE]
    safe = np.where(den > 0, den, 1.0)[:, cols]
    first = np.full(T, -1, np.intp)
    second = np.full(T, -1, np.intp)
    share = np.zeros((T, 2))
    for k, (lo, hi, d) in enumerate(spans):
        if hi <= lo:
            continue
        w = (d[:, cols] / safe[lo:hi]).mean(axis=1)
        f, s2, sh = first[lo:hi], second[lo:hi], share[lo:hi]  # views: updated in place
        top = w > sh[:, 0]
        mid = ~top & (w > sh[:, 1])
        s2[top], sh[top, 1] = f[top], sh[top, 0]
        f[top], sh[top, 0] = k, w[top]
        s2[mid], sh[mid, 1] = k, w[mid]
    return Articulation(times, params, first, second, share, segs)
