"""The MPEG-4 viseme table, and how espeak-ng's and ARPAbet's phonemes map onto it.

**The table** (ISO/IEC 14496-2, Annex C, ``viseme_select`` of FAP 1; the same 15 rows as
``fapstream.mpeg4.faps.VISEMES`` / ``VISEME_PHONEMES`` and ``../shared/mpeg4/README.md`` section 4.3,
checked there against visage|SDK's ``FBAPs.h`` and Xface's viseme aliases): 0 none (silence, the
neutral face), 1 ``p b m``, 2 ``f v``, 3 ``T D``, 4 ``t d``, 5 ``k g``, 6 ``tS dZ S``, 7 ``s z``,
8 ``n l``, 9 ``r``, 10 ``A:``, 11 ``e``, 12 ``I``, 13 ``Q``, 14 ``U`` (SAMPA symbols).

**The mappings.** The table has one viseme per *visible* articulation; every other phoneme goes to the
row whose mouth shape it shares (lips, jaw opening, tongue tip seen between the teeth), not to the row
of its place of articulation in the phonetic chart:

- *Vowels* by height and rounding: open vowels (``A: a aa``, ARPAbet ``AA AE``) -> 10; open-mid and mid
  unrounded (``E e 3: V``, ``EH ER AH``) -> 11; close front (``i: I i``, ``IY IH``) -> 12; back rounded
  mid/open (``0 O: O o``, ``AO``) -> 13; close rounded (``u: U``, ``UW UH``) -> 14. Strut (``V``) is
  open-mid like ``E``, unrounded, only further back, which the lips do not show: it shares ``e``'s row.
- *Schwa* (``@ @2 @5 a# 3``...) -> 11: a mid, unrounded, half-open mouth is what ``e`` shows; ``A:``
  would open the jaw far too wide for the most frequent, always unstressed vowel. The coarticulation
  model also gives reduced vowels a weaker target (:data:`REDUCED`). ARPAbet ``AH`` is strut *and*
  schwa (PocketSphinx drops the stress digit that told them apart): both are row 11, so ``AH`` maps
  there, with the weaker target. Measured (``scripts/eval_lipsync.py``): with strut and ``AH`` at 10,
  a quarter of the frames whose visemes disagreed between espeak-ng's truth and the alignment were
  exactly these vowels.
- *Diphthongs* -> their first element (``aI aU`` -> 10, ``eI e@`` -> 11, ``oU OI`` -> 13, ``i@`` -> 12,
  ``U@`` -> 14; ARPAbet ``AY AW`` -> 10, ``EY`` -> 11, ``OW OY`` -> 13): the first element is the longer
  and the one a viewer reads; the closing glide is given separately (:data:`GLIDES`) so the stream
  builder can end the phone on it.
- *Approximants*: ``w`` (and voiceless ``w#``) -> 14: lip rounding is all that shows of /w/, the shape
  of /u/. ``j`` (and espeak's linking ``;``) -> 12: /j/ is a very short /i/. ``r`` and its variants
  (``r- R r/ **``...; ``R``) -> 9, the table's own row.
- *h and the glottal stop* (``h``, ``?``; ``HH``) -> 0: they have no oral gesture of their own and
  take the shape of the vowel they sit next to. A context-free lookup cannot know that vowel, so the
  table says 0 and :data:`TRANSPARENT` lists them: the coarticulation model gives them almost no
  dominance, so the neighbouring (mostly the following) vowel shapes the mouth, as it does in speech.
- *Consonants outside the table* join the row of the same visible gesture: ``N`` (ng; ``NG``) and the
  velar/palatal/uvular stops and fricatives (``x c J q C X Q``) -> 5 (tongue back, mouth as for k g);
  ``Z`` (``ZH``, measure) -> 6 (postalveolar, lips slightly rounded as for ``S``); syllabic consonants
  (``n- l- @L m- N-``) -> the row of the consonant; dental/flapped/reduced ``t`` (``t# t2 t[ d# d[ *``)
  -> 4; the bilabial fricative ``B`` -> 1 (lips close to touching).
- *Silence*: espeak's pauses (``_ _: _! _| _:: _;_ _^_ _X1 ||``), ARPAbet ``SIL SP sil`` and
  PocketSphinx's noise phones ``+NSN+ +SPN+`` -> 0 (:data:`SILENCE`).

espeak-ng symbols are the mnemonics of its phoneme tables as its phoneme events and ``espeak-ng -x``
print them (case matters: ``S`` is /sh/, ``s`` is /s/; espeak's ``0`` is the standard's SAMPA ``Q``,
the lot vowel, while espeak's ``Q`` is the velar fricative). They were read from espeak-ng's compiled
``phontab`` (tables ``base``, ``base1``, ``en`` and every English variant that inherits from ``en``:
``en-us``, ``en-rp``, ``en-sc``, ``en-n``, ``en-wm``, ``en-wi``, ``en-us-nyc``) and checked against the
library's output for sample sentences (voices ``en``, ``en-us``, ``en-gb-x-rp``, ``en-gb-scotland``):
e.g. "hello world" -> ``h @ l 'oU w '3: l d _:``. Events prefix stressed vowels with ``'`` or ``,``;
:func:`viseme` strips such marks, a trailing length mark ``:`` where the long form is not a phoneme
of its own, and ARPAbet stress digits (``AH0`` -> ``AH``). Control entries of the tables (stress
phonemes, ``:`` lengthen, ``-`` syllable, ``#@``-style virtual phonemes) are not phones and raise.

**Every other voice** (espeak-ng ships 130-odd phoneme tables: ``fr``, ``cmn``, ``vi``, ...). A symbol the
English table above does not list is mapped by its articulation class (:func:`articulation_class`), read
from the mnemonic as espeak-ng spells it (Kirshenbaum-style ASCII IPA: the first sound of the symbol says
where it is articulated; ``#;.^~:`` and digits after it mark length, palatalisation, retroflexion,
nasalisation, tone, which do not change the viseme): bilabial -> 1, labiodental -> 2, dental -> 3,
alveolar stop/flap -> 4, velar/palatal/uvular -> 5, postalveolar (``tS S Z``, retroflex affricates) -> 6,
alveolar sibilants and affricates (``s z ts dz``) -> 7, nasals and laterals -> 8, rhotics -> 9, ``h``
and the glottal stop -> 0 (transparent), pauses (``_...``, ``||``, ``!``) -> 0 (silence); vowels by
height and rounding as above, with the front rounded vowels (``y`` -> 14; ``Y W 2 9 8`` -> 13) on the
rounded rows, since the lips show rounding and not backness. Language switches (``(en)``), tones and
virtual phonemes (``:0``, ``~``) are control entries, not phones (:func:`is_control`); espeak-ng emits
them as phoneme events and :mod:`.espeak` drops them. ``tests/test_speech_phonemes.py`` reads every
table of the installed ``phontab`` and checks that each phoneme maps.
"""

from __future__ import annotations

import functools
from types import MappingProxyType
from typing import Mapping

from ..mpeg4.faps import VISEME_PHONEMES, VISEMES

N_VISEMES = 15
SILENCE_VISEME = 0

# viseme_select -> (VS/Xface name, the standard's SAMPA phonemes); the row order is the standard's
VISEME_TABLE: Mapping[int, tuple[str, str]] = MappingProxyType(
    {i: (VISEMES[i], VISEME_PHONEMES[i]) for i in range(N_VISEMES)})

_ESPEAK_GROUPS: dict[int, str] = {
    0: "_ _: _! _| _:: _;_ _^_ _X1 || h ? #X1",
    1: "p b m m- B",
    2: "f v v#",
    3: "T D",
    4: "t d t# t2 t[ d# d[ *",
    5: "k g c J q x C X Q Q^ Q\" N N-",
    6: "tS dZ S Z tS; dZ; S; Z; J^",
    7: "s z z# z/2 s. z. s; z;",
    8: "n l n- l- @L n. n^ l. l/ l/2 l/3 l^ L L/ l#",
    9: "r r- r/ r. r\" R R2 R3 **",
    10: "A: a aa a2 a/ A@ A# A~ aI aI@ aI3 aI2 aU aU@",
    11: "E E# E2 e e: e# e@ eI 3: 3 @ @2 @5 @# @- a# a#2 V VR",
    12: "I I# I2 I2# IR i i: i@ i@3 j ;",
    13: "0 0# 02 O O: O2 O@ o@ o o: O~ OI oU oU#",
    14: "U u u: U@ w w#",
}
_ARPABET_GROUPS: dict[int, str] = {
    0: "SIL SP +NSN+ +SPN+ HH",
    1: "P B M", 2: "F V", 3: "TH DH", 4: "T D", 5: "K G NG", 6: "CH JH SH ZH", 7: "S Z", 8: "N L", 9: "R",
    10: "AA AE AY AW", 11: "AH EH ER EY", 12: "IH IY Y", 13: "AO OW OY", 14: "UH UW W",
}


def _invert(groups: dict[int, str]) -> Mapping[str, int]:
    """symbol -> viseme from viseme -> space-separated symbols (each symbol once)."""
    out: dict[str, int] = {}
    for vis, symbols in groups.items():
        for s in symbols.split():
            if s in out:
                raise AssertionError(f"phoneme {s!r} mapped twice")
            out[s] = vis
    return MappingProxyType(out)


# symbol -> viseme_select, per alphabet (symbols without stress marks)
ESPEAK: Mapping[str, int] = _invert(_ESPEAK_GROUPS)
ARPABET: Mapping[str, int] = _invert(_ARPABET_GROUPS)
MAPPINGS: Mapping[str, Mapping[str, int]] = MappingProxyType({"espeak": ESPEAK, "arpabet": ARPABET})

# silence: the face goes to rest (the coarticulation model pulls these toward neutral)
SILENCE: Mapping[str, frozenset[str]] = MappingProxyType({
    "espeak": frozenset("_ _: _! _| _:: _;_ _^_ _X1 ||".split()),
    "arpabet": frozenset("SIL SP +NSN+ +SPN+".split()),
})
# no oral gesture of their own: they take their neighbours' shape (almost no dominance)
TRANSPARENT: Mapping[str, frozenset[str]] = MappingProxyType({
    "espeak": frozenset("h ? #X1".split()),
    "arpabet": frozenset({"HH"}),
})
# vowels articulated with a weaker target: espeak's schwas and unstressed reduced vowels; ARPAbet AH,
# which holds both strut and schwa (PocketSphinx reports no stress), so it opens between e and A:
REDUCED: Mapping[str, frozenset[str]] = MappingProxyType({
    "espeak": frozenset("@ @2 @5 @# @- a# a#2 3 I2 I2# I# i".split()),
    "arpabet": frozenset({"AH"}),
})
# closing diphthongs -> the viseme of their second element (the glide the phone ends on)
GLIDES: Mapping[str, Mapping[str, int]] = MappingProxyType({
    "espeak": MappingProxyType({"aI": 12, "aI3": 12, "aI2": 12, "aI@": 12, "eI": 12, "OI": 12,
                                "aU": 14, "aU@": 14, "oU": 14, "oU#": 14}),
    "arpabet": MappingProxyType({"AY": 12, "EY": 12, "OY": 12, "AW": 14, "OW": 14}),
})

_STRESS = "',%=!"  # espeak's stress marks, which its phoneme events put before a stressed vowel

# -- by articulation class: symbols of the other voices' tables (see the module docstring) ----------------------
# multi-character onsets first: affricates show their fricative release; 'sx' (Swedish sj) is rounded like S
_ONSETS = (("t_s\\", 6), ("d_z\\", 6), ("ts.", 6), ("dz.", 6), ("tS", 6), ("dZ", 6), ("TS", 6), ("sx", 6),
           ("p\\", 1), ("ng", 5), ("t_s", 7), ("ts", 7), ("dz", 7), ("tz", 7))
_FIRST: Mapping[str, int] = _invert({
    1: "p b m B P", 2: "f v F M", 3: "T D", 4: "t d *", 5: "k g c J q x X G Q N C", 6: "S Z", 7: "s z",
    8: "n l L K", 9: "r R", 10: "a A &", 11: "e E @ 3 V 4 5", 12: "i I j", 13: "o O 0 Y W 2 8 9",
    14: "u U y w",
})
_VOWEL_START = frozenset("aA&eE@3V45iIoO0YW289uUy")
_CONSONANT_START = frozenset("pbmBPfvFMTDtd*kgcJqxXGQNCSZsznlLKrRjw")
# tone letters, stress and tone numbers: never a phone on their own
_PROSODY = frozenset("',%=!+0123456789\u02e5\u02e6\u02e7\u02e8\u02e9")
_DIGIT_VOWELS = frozenset("0 2 3 4 5 8 9".split())  # the vowels spelt with one digit (0 lot, 3 nurse, 2 9 8 rounded)
_VIRTUAL_START = frozenset(":~#->=<\\")


@functools.lru_cache(maxsize=4096)
def articulation_class(core: str) -> tuple[int, str] | None:
    """(viseme, kind) of an espeak-ng symbol (stress marks already off) by its articulation class, kind one
    of ``pause``, ``transparent``, ``phone``; None for a control entry (switch, tone, virtual phoneme)."""
    if core == "_j":
        return 12, "phone"  # a liquid of one table, not a pause: a short j
    if core.startswith("_") or core in ("||", "!"):
        return 0, "pause"
    if core in ("#", "<h>") or core.startswith("#X"):
        return 0, "transparent"  # glottal fricatives and the language-specific aspirations (#X1, #X2)
    if not core or core.startswith("(") or (all(c in _PROSODY for c in core) and core not in _DIGIT_VOWELS):
        return None
    if core[0] in _VIRTUAL_START:
        return None
    rest = core
    if rest[0] == "?" and len(rest) > 1 and rest[1] in _VOWEL_START:
        rest = rest[1:]  # glottalised vowel (Danish stød): the vowel shows
    elif rest[0] == "h" and len(rest) > 1 and rest[1] in _CONSONANT_START:
        rest = rest[1:]  # pre-aspirated consonant: the consonant shows
    if rest[0] in "?hH":
        return 0, "transparent"  # glottal and pharyngeal: no oral gesture of their own
    for onset, vis in _ONSETS:
        if rest.startswith(onset):
            return vis, "phone"
    vis = _FIRST.get(rest[0])
    return None if vis is None else (vis, "phone")



def normalise(symbol: str, alphabet: str = "espeak") -> str:
    """The table key of a phone symbol: stress (and ARPAbet stress digits) and spare length marks removed."""
    if alphabet not in MAPPINGS:
        raise ValueError(f"phone alphabet {alphabet!r}: expected one of {', '.join(MAPPINGS)}")
    s = str(symbol).strip()
    table = MAPPINGS[alphabet]
    if alphabet == "arpabet":
        if s in ("sil", "sp"):
            return s.upper()
        return s.upper().rstrip("012")
    core = s.lstrip(_STRESS) or s
    if core not in table and core.endswith(":") and core.rstrip(":") in table:
        core = core.rstrip(":")  # a length mark on a phoneme whose long form is not its own entry
    return core


def viseme(symbol: str, alphabet: str = "espeak") -> int:
    """The MPEG-4 viseme_select (0..14) of one phone symbol; ValueError naming an unknown symbol."""
    return _lookup(symbol, alphabet)[0]


def _lookup(symbol: str, alphabet: str) -> tuple[int, str]:
    """(viseme, kind) from the table, else (espeak-ng) by articulation class; ValueError for the rest."""
    key = normalise(symbol, alphabet)
    table = MAPPINGS[alphabet]
    if key in table:
        kind = "pause" if key in SILENCE[alphabet] else "transparent" if key in TRANSPARENT[alphabet] else "phone"
        return table[key], kind
    found = articulation_class(key) if alphabet == "espeak" else None
    if found is None:
        raise ValueError(f"unknown {alphabet} phoneme {symbol!r}: not in the viseme mapping "
                         f"(fapstream.speech.phonemes.{alphabet.upper()}) and not a phone by its articulation class")
    return found


def is_control(symbol: str, alphabet: str = "espeak") -> bool:
    """True for an espeak-ng event that is not a phone: a language switch ``(en)``, a tone, a virtual phoneme."""
    if alphabet != "espeak":
        return False
    key = normalise(symbol, alphabet)
    return key not in ESPEAK and articulation_class(key) is None


def is_silence(symbol: str, alphabet: str = "espeak") -> bool:
    """True when the symbol is a pause or silence (the face goes to rest)."""
    try:
        return _lookup(symbol, alphabet)[1] == "pause"
    except ValueError:
        return False


def is_transparent(symbol: str, alphabet: str = "espeak") -> bool:
    """True for phones without an oral gesture (h, glottal stop): they take their neighbours' shape."""
    try:
        return _lookup(symbol, alphabet)[1] == "transparent"
    except ValueError:
        return False


def is_reduced(symbol: str, alphabet: str = "espeak") -> bool:
    """True for vowels articulated with a weaker target (schwas, unstressed reduced vowels, ARPAbet AH)."""
    return normalise(symbol, alphabet) in REDUCED[alphabet]


def glide(symbol: str, alphabet: str = "espeak") -> int | None:
    """The viseme a closing diphthong glides to (its second element), or None for other phones."""
    return GLIDES[alphabet].get(normalise(symbol, alphabet))
